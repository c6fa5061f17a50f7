"""Build the static QA report of a ``tpath run`` output folder.

Layout under the report folder (default ``OUT/report``)::

    index.html                 the catalogue page: one row per part file
    assets/plotly.min.js       plotly's bundle, written once, for the 3D views
    parts/<part_id>/index.html one page per part; beside it its pictures (PNG),
                               thumb.png, view3d.js and stamp.json

A part's folder is redrawn only when its part file changed: ``stamp.json`` keeps the
part file's size, mtime and SHA-256, the renderer version and the catalogue row, so an
unchanged part is neither drawn nor opened again. Folders of parts no longer in
``OUT/parts`` are removed. Nothing refers to a network address: the pages, pictures
and scripts are all files of the report folder.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import TpathError

log = logging.getLogger(__name__)

#: bump when the pictures or pages change, so that every part is redrawn once
RENDER_VERSION = 1
BENCHMARKS = ("isoplanar_x", "isoplanar_y")
PICTURES = ("hillshade", "inclination", "regions", "scallop", "axes", "bars")


@dataclass
class ReportSummary:
    """What :func:`write_report` did."""

    index: Path
    n_parts: int = 0
    n_ok: int = 0
    n_failed: int = 0
    n_drawn: int = 0
    n_up_to_date: int = 0
    n_removed: int = 0
    elapsed_s: float = 0.0
    rows: list[dict[str, Any]] = field(default_factory=list)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _num(v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return math.nan
    return x


def _config_of(prov: dict[str, Any]):
    from ..config import Config

    try:
        return Config.from_json(prov.get("config_json", "{}") or "{}")
    except (TpathError, ValueError, TypeError):
        return None


def saving(region_s: float, bench_s: float) -> float:
    """Fraction of machining time the region path saves against a benchmark (negative: longer)."""
    if not (math.isfinite(region_s) and math.isfinite(bench_s)) or bench_s <= 0:
        return math.nan
    return 1.0 - region_s / bench_s


def _path_times(tp, machine) -> tuple[np.ndarray, dict[str, float]]:
    """Cumulative machining time per point (s) and the cut/link/rapid split, from the kinematic model."""
    from ..kinematics import estimate_time

    est = estimate_time(tp, machine)
    return np.cumsum(est.segment_s), {"cut_s": est.cut_s, "link_s": est.link_s, "rapid_s": est.rapid_s,
                                      "total_s": est.total_s}


def _row_base(part_path: Path, pid: str) -> dict[str, Any]:
    return {"part_id": pid, "file": part_path.name, "status": "unreadable", "error": "", "source_path": "",
            "warnings": [], "n_regions": -1, "path_length_mm": math.nan, "est_time_s": math.nan,
            "saving": {}, "bench_s": {}, "max_scallop_mm": math.nan, "max_gouge_mm": math.nan, "h_mm": math.nan,
            "page": "", "thumb": ""}


def render_part(part_path: Path, page_dir: Path, *, plotly_rel: str, index_rel: str) -> dict[str, Any]:
    """Draw one part's page and pictures into ``page_dir``; return its catalogue row.

    The row holds plain JSON values: ``part_id``, ``status`` (ok, failed or unreadable),
    ``error``, ``source_path``, ``warnings`` (list), ``n_regions``, ``path_length_mm``,
    ``est_time_s``, ``bench_s`` ({benchmark: est. time s}), ``saving`` ({benchmark: fraction}), ``max_scallop_mm``,
    ``max_gouge_mm``, ``h_mm``, ``page`` and ``thumb`` (paths relative to the report).
    """
    from ..io import read_part
    from . import figures, html, view3d

    pid = part_path.stem
    row = _row_base(part_path, pid)
    if page_dir.exists():
        shutil.rmtree(page_dir)
    page_dir.mkdir(parents=True)
    try:
        r = read_part(part_path)
    except (TpathError, OSError, KeyError, ValueError) as exc:
        row["error"] = " ".join(str(exc).split()) or type(exc).__name__
        log.warning("%s: unreadable part file (%s); listed without a page", part_path, row["error"])
        return row
    pid = r.part_id or pid
    prov = dict(r.provenance)
    cfg = _config_of(prov)
    h = cfg.tool.scallop_mm if cfg is not None else math.nan
    m = dict(r.metrics)
    row.update(part_id=pid, status=r.status if r.status in ("ok", "failed") else "failed", error=r.error,
               source_path=str(prov.get("source_path", "")), warnings=[str(w) for w in r.warnings], h_mm=h)
    for key in ("path_length_mm", "est_time_s", "max_scallop_mm", "max_gouge_mm"):
        row[key] = _num(m.get(key))
    row["n_regions"] = int(m["n_regions"]) if "n_regions" in m else (len(r.regions) if r.ok else -1)
    row["bench_s"] = {name: _num(b.metrics.get("est_time_s")) for name, b in r.benchmarks.items()} if r.ok else {}
    row["saving"] = {name: saving(row["est_time_s"], v) for name, v in row["bench_s"].items()}
    pics: dict[str, str] = {}
    im = r.image
    if im is not None:
        ori, res = im.origin_mm, im.resolution_px_per_mm
        pics["hillshade"] = figures.hillshade(page_dir / "hillshade.png", im.zmap, im.mask, ori, res).name
        pics["inclination"] = figures.inclination(page_dir / "inclination.png", im.inclination, im.mask, ori, res).name
    paths: list[dict[str, Any]] = []
    if r.ok and r.toolpath is not None and im is not None:
        tp = r.toolpath
        pics["regions"] = figures.regions(page_dir / "regions.png", im.labels, ori, res, tp.cc, tp.move, tp.curve_id,
                                          r.regions, thumb=page_dir / "thumb.png").name
        if r.scallop is not None:
            pics["scallop"] = figures.scallop(page_dir / "scallop.png", r.scallop, im.mask, ori, res, h).name
        machine = cfg.machine if cfg is not None else None
        series = []
        for name, path_tp, pm in [("region", tp, m)] + [(k, b.toolpath, b.metrics) for k, b in r.benchmarks.items()]:
            lengths = path_tp.lengths_mm()
            entry = {"name": name, "cut_mm": lengths[0], "link_mm": lengths[1], "rapid_mm": lengths[2],
                     "metrics": {k: _num(v) for k, v in pm.items() if isinstance(v, (int, float, np.number))}}
            if machine is not None and path_tp.n_points:
                t, split = _path_times(path_tp, machine)
                entry.update(split)
                series.append((name, t, path_tp.machine[:, 3], path_tp.machine[:, 4]))
            paths.append(entry)
        if series:
            pics["axes"] = figures.axes_over_time(page_dir / "axes.png", series).name
            pics["bars"] = figures.length_time_bars(page_dir / "bars.png", [p for p in paths if "cut_s" in p]).name
        traces = view3d.path_traces(tp.cc, tp.move, tp.curve_id, tp.region_id, tp.machine[:, 3])
        surf = view3d.surface_trace(im.zmap, im.mask, ori, res)
        view3d.write_view(page_dir / "view3d.js", ([surf] if surf else []) + traces)
    elif im is not None and im.mask.any():
        figures.zmap_thumb(page_dir / "thumb.png", im.zmap, im.mask)
    text = html.part_page(r, row=row, pictures=pics, paths=paths, config=cfg, plotly_rel=plotly_rel,
                          index_rel=index_rel, has_view=(page_dir / "view3d.js").exists())
    (page_dir / "index.html").write_text(text, encoding="utf-8")
    row["page"] = f"parts/{page_dir.name}/index.html"
    row["thumb"] = f"parts/{page_dir.name}/thumb.png" if (page_dir / "thumb.png").exists() else ""
    return row


def _stat_key(path: Path) -> tuple[int, int]:
    st = path.stat()
    return st.st_size, st.st_mtime_ns


def _load_stamp(page_dir: Path) -> dict[str, Any] | None:
    try:
        stamp = json.loads((page_dir / "stamp.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if stamp.get("renderer") != RENDER_VERSION or not (page_dir / "index.html").exists():
        return None
    return stamp


def _write_stamp(page_dir: Path, part_path: Path, sha: str, row: dict[str, Any]) -> None:
    size, mtime = _stat_key(part_path)
    stamp = {"renderer": RENDER_VERSION, "part_file": part_path.name, "size": size, "mtime_ns": mtime,
             "sha256": sha, "row": row}
    (page_dir / "stamp.json").write_text(json.dumps(stamp, allow_nan=True, indent=1), encoding="utf-8")


def _plotly_bundle(assets: Path) -> Path:
    """assets/plotly.min.js, written when missing or different from the installed plotly's bundle."""
    from plotly.offline import get_plotlyjs

    js = get_plotlyjs().encode("utf-8")
    dest = assets / "plotly.min.js"
    if not dest.exists() or dest.stat().st_size != len(js) or dest.read_bytes() != js:
        assets.mkdir(parents=True, exist_ok=True)
        tmp = dest.with_suffix(".tmp")
        tmp.write_bytes(js)
        os.replace(tmp, dest)
    return dest


def part_files(out: Path) -> list[Path]:
    """The part files of a run folder (``OUT/parts/*.h5``), sorted by name."""
    parts = out / "parts"
    return sorted(p for p in parts.glob("*.h5") if p.is_file()) if parts.is_dir() else []


def totals(rows: list[dict[str, Any]], bench_times: dict[str, float]) -> dict[str, Any]:
    """Catalogue totals: counts, and the region path's time summed over the ok parts against each
    benchmark's (as ``tpath compare``)."""
    ok = [r for r in rows if r["status"] == "ok"]
    t = {
        "n_parts": len(rows), "n_ok": len(ok), "n_failed": sum(r["status"] != "ok" for r in rows),
        "n_warned": sum(bool(r["warnings"]) for r in rows),
        "n_scallop_over": sum(r["max_scallop_mm"] > r["h_mm"] for r in ok
                              if math.isfinite(r["max_scallop_mm"]) and math.isfinite(r["h_mm"])),
        "cut_mm": float(sum(r["path_length_mm"] for r in ok if math.isfinite(r["path_length_mm"]))),
        "region_s": float(sum(r["est_time_s"] for r in ok if math.isfinite(r["est_time_s"]))),
        "bench_s": dict(bench_times),
    }
    t["gain"] = {k: saving(t["region_s"], v) for k, v in bench_times.items()}
    return t


def write_report(out: Path | str, dest: Path | str | None = None, *, force: bool = False) -> ReportSummary:
    """Write the HTML report of the run folder ``out`` into ``dest`` (default ``out/report``).

    Returns a :class:`ReportSummary`. Raises :class:`TpathError` when ``out`` is not a
    folder or holds no part files. Parts whose stamp matches their part file are kept as
    drawn (``force`` redraws every part).
    """
    from . import html

    t0 = time.perf_counter()
    out = Path(out)
    if not out.is_dir():
        raise TpathError(f"{out}: no such folder (expected the output folder of `tpath run`)")
    files = part_files(out)
    if not files:
        raise TpathError(f"{out}: no part files found (looked for {out / 'parts' / '*.h5'})")
    dest = Path(dest) if dest is not None else out / "report"
    pages = dest / "parts"
    pages.mkdir(parents=True, exist_ok=True)
    plotly_js = _plotly_bundle(dest / "assets")
    summary = ReportSummary(index=dest / "index.html")
    rows = []
    keep = set()
    bench_times: dict[str, float] = {}
    for path in files:
        page_dir = pages / path.stem
        keep.add(page_dir.name)
        stamp = None if force else _load_stamp(page_dir)
        row = None
        if stamp is not None:
            if (stamp.get("size"), stamp.get("mtime_ns")) == _stat_key(path):
                row = stamp["row"]
            else:
                sha = _sha256(path)
                if sha == stamp.get("sha256"):
                    row = stamp["row"]
                    _write_stamp(page_dir, path, sha, row)  # same bytes, new mtime: no redraw
        if row is None:
            sha = _sha256(path)
            rel = os.path.relpath(plotly_js, page_dir)
            row = render_part(path, page_dir, plotly_rel=Path(rel).as_posix(),
                              index_rel=Path(os.path.relpath(summary.index, page_dir)).as_posix())
            _write_stamp(page_dir, path, sha, row)
            summary.n_drawn += 1
        else:
            summary.n_up_to_date += 1
        for k, v in row.get("bench_s", {}).items():
            if math.isfinite(v):
                bench_times[k] = bench_times.get(k, 0.0) + v
        rows.append(row)
    for stale in pages.iterdir():
        if stale.is_dir() and stale.name not in keep:
            shutil.rmtree(stale)
            summary.n_removed += 1
    tot = totals(rows, bench_times)
    text = html.catalogue_page(rows, tot, run_folder=out, n_pending=_pending(out))
    tmp = summary.index.with_suffix(".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, summary.index)
    summary.rows = rows
    summary.n_parts = len(rows)
    summary.n_ok = tot["n_ok"]
    summary.n_failed = tot["n_failed"]
    summary.elapsed_s = time.perf_counter() - t0
    log.info("report: %d parts (%d drawn, %d up to date) in %.1f s -> %s", summary.n_parts, summary.n_drawn,
             summary.n_up_to_date, summary.elapsed_s, summary.index)
    return summary


def _pending(out: Path) -> int:
    """Parts the catalogue lists as discovered but not planned (0 without a catalogue)."""
    import h5py

    from ..catalogue import CATALOGUE_NAME

    try:
        with h5py.File(out / CATALOGUE_NAME, "r") as f:
            return int(f.attrs.get("n_pending", 0))
    except (OSError, ValueError, TypeError):
        return 0
