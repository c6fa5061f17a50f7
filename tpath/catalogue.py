"""The catalogue file ``OUT/catalogue.h5``: an index over the part files.

Built only from what the part files say (their root attributes, ``/provenance``
and ``/metrics`` attributes; SPEC section 6), so it can always be rebuilt
from ``OUT/parts/`` alone. Layout (schema 1):

- root attributes ``tpath_format = "tpath.catalogue"``, ``schema_version``,
  ``created_utc``, ``updated_utc``, ``config_json``, ``tpath_version``,
  ``n_parts``, ``n_ok``, ``n_failed``, and ``n_pending`` (parts discovered
  but not yet planned when the file was written; 0 after a complete run);
- ``/summary``: compound table, one row per part in part-id order, of
  :data:`SUMMARY_FIELDS` (UTF-8 variable-length strings, float64 metrics
  with NaN where a part has none, int64 counts with -1);
- ``/parts/<part_id>``: external link to ``parts/<part_id>.h5`` (path
  relative to the catalogue, so the folder can be moved as a whole).

The file is written to a temporary name beside it and renamed over the old
one, so a reader sees either the previous catalogue or the new one.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .atomic import temp_beside
from .runtime import tpath_version, utc_now

log = logging.getLogger(__name__)

CATALOGUE_NAME = "catalogue.h5"
PARTS_DIR = "parts"
SCHEMA_VERSION = 1

#: metrics copied from each part's ``/metrics`` attributes into the summary
FLOAT_METRICS = (
    "path_length_mm",
    "link_length_mm",
    "rapid_length_mm",
    "est_time_s",
    "max_deviation_rad",
    "uncovered_area_mm2",
    "max_scallop_mm",
    "max_gouge_mm",
    "b_travel_deg",
    "c_travel_deg",
)
INT_METRICS = ("n_regions", "n_curves", "n_points")
STRING_FIELDS = ("part_id", "source_path", "source_sha256", "config_sha256", "status", "error", "file")

_STR = h5py.string_dtype("utf-8")
SUMMARY_DTYPE = np.dtype(
    [(name, _STR) for name in STRING_FIELDS]
    + [("source_bytes", "<i8"), ("elapsed_s", "<f8")]
    + [(name, "<i8") for name in INT_METRICS]
    + [(name, "<f8") for name in FLOAT_METRICS]
)
SUMMARY_FIELDS = SUMMARY_DTYPE.names


def _text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray) and value.shape == ():
        return _text(value[()])
    return str(value)


def _number(value: Any, default: float = math.nan) -> float:
    try:
        v = float(np.asarray(value).reshape(-1)[0]) if value is not None else default
    except (TypeError, ValueError, IndexError):
        return default
    return v


def part_file(out: Path | str, part_id: str) -> Path:
    """Where the part file of ``part_id`` lives under ``out``."""
    return Path(out) / PARTS_DIR / f"{part_id}.h5"


def read_part_summary(path: Path | str) -> dict[str, Any]:
    """One summary row from a part file, reading attributes only (cheap).

    Returns a dict with the keys of :data:`SUMMARY_FIELDS` (``file`` is
    ``parts/<name>``) plus ``provenance`` and ``metrics`` (the full attribute
    dicts). Raises ``OSError`` (unreadable, not HDF5) or ``ValueError``
    (not a tpath part file).
    """
    path = Path(path)
    with h5py.File(path, "r") as f:
        root = dict(f.attrs)
        if _text(root.get("tpath_format")) != "tpath.part":
            raise ValueError(f"{path}: not a tpath part file (tpath_format = {root.get('tpath_format')!r})")
        prov = {k: _plain(v) for k, v in f["provenance"].attrs.items()} if "provenance" in f else {}
        metrics = {k: _plain(v) for k, v in f["metrics"].attrs.items()} if "metrics" in f else {}
    row: dict[str, Any] = {
        "part_id": _text(root.get("part_id")),
        "status": _text(root.get("status")),
        "error": _text(root.get("error")),
        "source_path": _text(prov.get("source_path")),
        "source_sha256": _text(prov.get("source_sha256")),
        "config_sha256": _text(prov.get("config_sha256")),
        "file": f"{PARTS_DIR}/{path.name}",
        "source_bytes": int(_number(prov.get("source_bytes"), -1)),
        "elapsed_s": _number(prov.get("elapsed_s")),
    }
    for name in INT_METRICS:
        v = _number(metrics.get(name))
        row[name] = int(v) if math.isfinite(v) else -1
    for name in FLOAT_METRICS:
        row[name] = _number(metrics.get(name))
    row["provenance"] = prov
    row["metrics"] = metrics
    return row


def _plain(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def _table(rows: Sequence[dict[str, Any]]) -> np.ndarray:
    table = np.zeros(len(rows), dtype=SUMMARY_DTYPE)
    for i, row in enumerate(rows):
        for name in STRING_FIELDS:
            table[name][i] = _text(row.get(name))
        table["source_bytes"][i] = int(row.get("source_bytes", -1))
        table["elapsed_s"][i] = _number(row.get("elapsed_s"))
        for name in INT_METRICS:
            table[name][i] = int(row.get(name, -1))
        for name in FLOAT_METRICS:
            table[name][i] = _number(row.get(name))
    return table


def write_catalogue(
    out: Path | str,
    rows: Iterable[dict[str, Any]],
    *,
    config_json: str,
    n_pending: int = 0,
) -> Path:
    """Write ``out/catalogue.h5`` from summary rows, atomically.

    Parameters
    ----------
    out : Path
        The run's output folder (holds ``parts/``).
    rows : iterable of dict
        Rows as :func:`read_part_summary` returns them; sorted by part id
        here. Rows whose part file is missing get no external link.
    config_json : str
        The run's effective config (canonical JSON).
    n_pending : int
        Parts discovered but not planned yet.
    """
    out = Path(out)
    rows = sorted(rows, key=lambda r: r["part_id"])
    path = out / CATALOGUE_NAME
    created = None
    if path.exists():
        try:
            with h5py.File(path, "r") as f:
                created = _text(f.attrs.get("created_utc")) or None
        except OSError:
            created = None
    now = utc_now()
    tmp = temp_beside(path)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["tpath_format"] = "tpath.catalogue"
            f.attrs["schema_version"] = np.int64(SCHEMA_VERSION)
            f.attrs["created_utc"] = created or now
            f.attrs["updated_utc"] = now
            f.attrs["config_json"] = config_json
            f.attrs["tpath_version"] = tpath_version()
            f.attrs["n_parts"] = np.int64(len(rows))
            f.attrs["n_ok"] = np.int64(sum(r["status"] == "ok" for r in rows))
            f.attrs["n_failed"] = np.int64(sum(r["status"] != "ok" for r in rows))
            f.attrs["n_pending"] = np.int64(n_pending)
            f.create_dataset("summary", data=_table(rows))
            parts = f.create_group("parts")
            for row in rows:
                if (out / row["file"]).exists():
                    parts[row["part_id"]] = h5py.ExternalLink(row["file"], "/")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def build_catalogue(
    out: Path | str,
    part_ids: Iterable[str] | None = None,
    *,
    config_json: str,
    n_pending: int = 0,
) -> list[dict[str, Any]]:
    """Rebuild ``out/catalogue.h5`` from the part files and return its rows.

    ``part_ids`` limits the catalogue to those parts (the ones the run
    discovered); default: every ``parts/*.h5``. A part file that cannot be
    read is left out with a warning.
    """
    out = Path(out)
    if part_ids is None:
        files = sorted((out / PARTS_DIR).glob("*.h5"))
    else:
        files = [part_file(out, pid) for pid in part_ids]
    rows = []
    for p in files:
        if not p.exists():
            continue
        try:
            rows.append(read_part_summary(p))
        except (OSError, ValueError, KeyError) as exc:
            log.warning("%s: left out of the catalogue (%s)", p, exc)
    write_catalogue(out, rows, config_json=config_json, n_pending=n_pending)
    return rows


def read_catalogue(path: Path | str) -> dict[str, Any]:
    """Read a catalogue: ``{"attrs": dict, "summary": list of row dicts}``."""
    with h5py.File(path, "r") as f:
        if _text(f.attrs.get("tpath_format")) != "tpath.catalogue":
            raise ValueError(f"{path}: not a tpath catalogue (tpath_format = {f.attrs.get('tpath_format')!r})")
        attrs = {k: _plain(v) for k, v in f.attrs.items()}
        table = f["summary"][()]
    rows = []
    for rec in table:
        row = {}
        for name in SUMMARY_FIELDS:
            v = rec[name]
            row[name] = _text(v) if name in STRING_FIELDS else v.item()
        rows.append(row)
    return {"attrs": attrs, "summary": rows}
