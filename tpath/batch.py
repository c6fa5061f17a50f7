"""The batch engine behind ``tpath run DIR``: discovery, part ids, resume, scheduling, faults.

A run plans every supported surface file below ``DIR`` into ``OUT``
(default ``DIR.tpath`` beside ``DIR``; SPEC 5 and 6)::

    OUT/.tpath.lock            flock held while a run is on (tpath.lock)
    OUT/run.log                appended, timestamped, one block per run
    OUT/parts/<part_id>.h5     one part file per part (temp name + rename)
    OUT/gcode/<part_id>.ngc    with gcode=True, for ok parts
    OUT/catalogue.h5           index rebuilt from the part files (tpath.catalogue)

Discovery
    Files whose lowercase suffix is in ``tpath.surface.SUPPORTED_SUFFIXES``,
    recursively, sorted by their POSIX path relative to ``DIR``. Hidden
    names (a leading ``.``) and ``OUT`` itself (if inside ``DIR``) are
    skipped; ``.json`` files are never parts (``<stem>.json`` beside a height
    map is its sidecar). A symbolic link is followed only when its target
    lies inside ``DIR``; a linked folder already walked under its real path
    is not walked twice, so link cycles end.

Part ids
    SPEC 6: the relative path with ``/`` replaced by ``__`` and every other
    character outside ``[A-Za-z0-9._-]`` by ``_``. When several sources map to
    one id, the one whose path needs the fewest changes keeps it (a path that
    *is* the id, then one that only had ``/`` replaced, then the first in
    sorted order), and the others get ``-`` and the first 8 hex digits of
    the SHA-256 of their relative path appended, so ids stay stable when
    another colliding file is added. Ids longer than 200 characters are cut
    and suffixed the same way (file names stay under 255 bytes).

Resume
    A part is skipped when its part file says ``status = "ok"`` with the
    current ``source_sha256``, ``config_sha256`` (and ``sidecar_sha256``
    for height maps with a sidecar) and, with ``gcode=True``, its G-code file
    exists. Failed parts are retried; ``force=True`` redoes all. The parent
    hashes a source only when an ok part file with the same byte count
    exists; otherwise the worker hashes the bytes it actually plans.

Execution
    Local: :class:`tpath.pool.ProcessPool` of ``workers`` processes (default:
    the usable cores; at most the cores; at most the parts to plan), each
    running ``tpath.runtime.init(arch, threads=cores // workers)`` once.
    Each worker reads the file's bytes, plans them with
    ``tpath.pipeline.plan_part`` (the same call a Dask worker makes, so the
    results are the same), serialises the result with
    ``tpath.io.part_to_bytes`` and writes it to ``OUT/parts`` under a temporary
    name, then renames it. ``workers=0`` plans in this process (debugging;
    no timeout, a crash ends the run).

    Dask (``scheduler="tcp://HOST:PORT"``, extra ``tpath[dask]``): the parent
    reads each file and submits :func:`plan_remote` with the bytes; the Dask
    worker returns the part file image (and G-code text), which the parent
    writes the same way. At most as many parts are in flight as the cluster
    has threads. The per-part timeout is counted from submission and a
    timed-out task is cancelled (Dask cannot stop a running task; its
    result is discarded). A Dask worker that dies is retried by the
    scheduler on another worker up to its ``allowed-failures`` and then
    recorded as failed.

Faults
    Bad input and non-projectable surfaces come back from ``plan_part`` as
    failed results. An exception outside it, a timeout or a worker that
    dies is turned into a failed part file here, with the reason in its
    ``error`` attribute, so the catalogue lists it and the next run retries it.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import functools
import hashlib
import importlib
import inspect
import logging
import math
import os
import platform
import queue as _queue
import re
import shlex
import socket
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from . import catalogue as cat
from .atomic import write_atomic
from .config import Config
from .runtime import tpath_version, utc_now
from .errors import TpathError
from .lock import RunLock

log = logging.getLogger(__name__)
#: one line per finished part (the CLI keeps these off its console log)
part_log = logging.getLogger(__name__ + ".parts")

DEFAULT_PLANNER = "tpath.pipeline:plan_part"
SIDECAR_SUFFIX = ".json"
HEIGHTMAP_WITH_SIDECAR = (".npy", ".tif", ".tiff", ".png")
MAX_PART_ID = 200
#: catalogue.h5 is rewritten during a run after this many new parts (or
#: 30 s), but it may take at most this share of the run's time (a rewrite
#: waits 1/share times as long as the last one took)
CATALOGUE_EVERY_PARTS = 10
CATALOGUE_EVERY_S = 30.0
CATALOGUE_MAX_SHARE = 0.05

_ID_BAD = re.compile(r"[^A-Za-z0-9._-]")
_SCHEDULER_RE = re.compile(r"^(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


class UsageError(TpathError, ValueError):
    """The run cannot start: bad DIR, OUT, scheduler address or options."""


# --------------------------------------------------------------------------- discovery


@dataclass(frozen=True)
class PartSource:
    """One part found by :func:`discover`."""

    part_id: str
    rel_path: str  #: POSIX path relative to the catalogue root
    path: Path  #: absolute path (through any links, as found)
    suffix: str  #: lowercase, with the dot
    size: int  #: bytes
    sidecar: Path | None = None  #: ``<stem>.json`` beside a height map


def supported_suffixes() -> tuple[str, ...]:
    """Suffixes that make a file a part: every loadable format (STEP/IGES/BREP included), and other CAD B-rep files too.

    A Parasolid or ACIS file in a catalogue is a part the user expects
    planned; it is recorded as failed with the loader's reason (export it to
    STEP) rather than silently left out.
    """
    from .surface import CAD_SUFFIXES, SUPPORTED_SUFFIXES

    out = [s.lower() for s in SUPPORTED_SUFFIXES if s.lower() != SIDECAR_SUFFIX]
    return tuple(out + [s.lower() for s in CAD_SUFFIXES if s.lower() not in out])


def part_id_for(rel_path: str) -> str:
    """SPEC 6 part id of a relative POSIX path (before collision handling)."""
    return _ID_BAD.sub("_", rel_path.replace("/", "__"))


def _short_hash(text: str, n: int = 8) -> str:
    return hashlib.sha256(text.encode("utf-8", "surrogateescape")).hexdigest()[:n]


def assign_part_ids(rel_paths: list[str]) -> dict[str, str]:
    """Unique part ids for relative paths (see the module docstring).

    Returns ``{rel_path: part_id}``; deterministic and independent of the
    order of ``rel_paths``.
    """
    groups: dict[str, list[str]] = {}
    for rel in rel_paths:
        pid = part_id_for(rel)
        if len(pid) > MAX_PART_ID:
            pid = pid[: MAX_PART_ID - 9] + "-" + _short_hash(rel)
        groups.setdefault(pid, []).append(rel)
    taken = set(groups)
    ids: dict[str, str] = {}

    def rank(rel: str) -> tuple[int, str]:
        if rel == part_id_for(rel):
            return (0, rel)
        if rel.replace("/", "__") == part_id_for(rel):
            return (1, rel)
        return (2, rel)

    for pid, members in sorted(groups.items()):
        members = sorted(members, key=rank)
        ids[members[0]] = pid
        for rel in members[1:]:
            n = 8
            new = f"{pid}-{_short_hash(rel, n)}"
            while new in taken:
                n += 4
                new = f"{pid}-{_short_hash(rel, n)}"
            taken.add(new)
            ids[rel] = new
            log.warning("part id collision: %s -> %s (%s keeps %s)", rel, new, members[0], pid)
    return ids


def discover(root: Path | str, *, exclude: tuple[Path, ...] = ()) -> list[PartSource]:
    """Every supported surface file below ``root``, in a stable order.

    Parameters
    ----------
    root : Path
        The catalogue root (a folder).
    exclude : tuple of Path
        Folders to skip (the run's OUT when it lies inside ``root``).
    """
    root = Path(root)
    real_root = root.resolve()
    suffixes = set(supported_suffixes())
    skip = {p.resolve() for p in exclude}
    found: list[tuple[str, Path, int]] = []
    visited: set[Path] = {real_root}

    def inside(real: Path) -> bool:
        return real == real_root or real_root in real.parents

    def walk(folder: Path, rel: PurePosixPath) -> None:
        try:
            entries = sorted(os.scandir(folder), key=lambda e: e.name)
        except OSError as exc:
            log.warning("%s: cannot list (%s); skipped", folder, exc.strerror or exc)
            return
        for e in entries:
            if e.name.startswith("."):
                continue
            path = Path(e.path)
            rel_e = rel / e.name
            try:
                is_link = e.is_symlink()
                if is_link:
                    real = path.resolve()
                    if not inside(real):
                        log.warning("%s: link to %s outside %s; not followed", rel_e, real, root)
                        continue
                else:
                    real = None
                if e.is_dir():
                    real = real or path.resolve()
                    if real in skip or real in visited:
                        continue
                    visited.add(real)
                    walk(path, rel_e)
                elif e.is_file():
                    if path.suffix.lower() in suffixes:
                        found.append((str(rel_e), path, e.stat().st_size))
            except OSError as exc:
                log.warning("%s: cannot stat (%s); skipped", rel_e, exc.strerror or exc)

    walk(root, PurePosixPath())
    found.sort(key=lambda t: t[0])
    ids = assign_part_ids([rel for rel, _, _ in found])
    parts = []
    for rel, path, size in found:
        suffix = path.suffix.lower()
        side = None
        if suffix in HEIGHTMAP_WITH_SIDECAR:
            cand = path.with_suffix(SIDECAR_SUFFIX)
            if cand.is_file() and inside(cand.resolve()):
                side = cand
        parts.append(PartSource(ids[rel], rel, path.absolute(), suffix, size, side))
    return parts


# --------------------------------------------------------------------------- records


@dataclass
class PartRecord:
    """One part's outcome in a run."""

    part_id: str
    source_path: str
    status: str  #: "ok" | "failed"
    error: str = ""
    #: "ok", "planner" (failed result), "exception", "timeout", "died"
    kind: str = "ok"
    skipped: bool = False
    elapsed_s: float = math.nan  #: planning time (wall, s) as the part file says
    file: str = ""  #: part file relative to OUT
    metrics: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)  #: worker-side seconds

    @property
    def ok(self) -> bool:
        return self.status == "ok"


@dataclass
class RunSummary:
    """What a run did; ``exit_code`` is the CLI's (0 all ok, 1 some failed)."""

    root: Path
    out: Path
    records: list[PartRecord]
    elapsed_s: float
    workers: int
    threads: int
    scheduler: str | None
    #: seconds. In the parent: discovery_s, resume_s (reading old part files,
    #: hashing), read_s (reading sources for Dask), catalogue_s, startup_s
    #: (until the first local worker is ready), execute_s (first dispatch to
    #: last result). Summed over the workers: source_s (reading and hashing
    #: sources), serialise_s (HDF5 file images), write_s (part and G-code
    #: files), gcode_s (G-code text), plan_s (``plan_part``).
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def n_parts(self) -> int:
        return len(self.records)

    @property
    def n_ok(self) -> int:
        return sum(r.ok for r in self.records)

    @property
    def n_failed(self) -> int:
        return sum(not r.ok for r in self.records)

    @property
    def n_skipped(self) -> int:
        return sum(r.skipped for r in self.records)

    @property
    def n_planned(self) -> int:
        return sum(not r.skipped for r in self.records)

    @property
    def failures(self) -> list[PartRecord]:
        return [r for r in self.records if not r.ok]

    @property
    def parts_per_hour(self) -> float:
        """Parts planned in this run per hour of run wall time (skips excluded)."""
        return 3600.0 * self.n_planned / self.elapsed_s if self.elapsed_s > 0 and self.n_planned else 0.0

    @property
    def overhead_s(self) -> float:
        """Wall time of the run's own work: discovery, resume check, reads and
        catalogue in the parent, plus the workers' source reading/hashing,
        serialising and writing spread over the workers (G-code excluded:
        it is output that was asked for, not overhead)."""
        t = self.timings
        par = max(1, self.workers)
        parent = t.get("discovery_s", 0.0) + t.get("resume_s", 0.0) + t.get("read_s", 0.0) + t.get("catalogue_s", 0.0)
        workers = t.get("source_s", 0.0) + t.get("serialise_s", 0.0) + t.get("write_s", 0.0)
        return parent + workers / par

    @property
    def overhead_fraction(self) -> float:
        return self.overhead_s / self.elapsed_s if self.elapsed_s > 0 else 0.0

    @property
    def exit_code(self) -> int:
        return 0 if self.n_failed == 0 else 1


@dataclass
class ProgressEvent:
    """Passed to the ``progress`` callback: ``kind`` is "start", "part" or "end".

    ``total`` counts the parts to plan in this run (skipped ones excluded),
    ``done`` those finished so far (``failed`` of them failed).
    """

    kind: str
    total: int
    done: int = 0
    failed: int = 0
    skipped: int = 0
    record: PartRecord | None = None
    elapsed_s: float = 0.0
    message: str = ""


# --------------------------------------------------------------------------- worker side

_worker_state: dict[str, Any] = {}
_worker_lock = threading.Lock()


def _load_planner(spec: str) -> Callable[..., Any]:
    mod, _, fn = spec.partition(":")
    if not mod or not fn:
        raise UsageError(f"planner: expected 'module:function', got {spec!r}")
    try:
        func = getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError) as exc:
        raise UsageError(f"planner: cannot import {spec!r} ({exc})") from None
    return func


@functools.lru_cache(maxsize=8)
def _takes_part_id(func: Callable[..., Any]) -> bool:
    try:
        return "part_id" in inspect.signature(func).parameters
    except (TypeError, ValueError):
        return False


def _init_local_worker(arch: str, threads: int, config_json: str, planner: str) -> None:
    """Pool initializer: Taichi once, with this worker's share of the cores."""
    from . import runtime

    os.environ["TPATH_THREADS"] = str(threads)
    runtime.init(arch, threads=threads, freeze_gc=True)  # a process of its own
    _worker_state.update(config=Config.from_json(config_json), planner=_load_planner(planner), arch=arch)


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _failed_result(part_id: str, error: str, provenance: dict[str, Any]):
    from .result import PartResult

    return PartResult(part_id=part_id, status="failed", error=error, provenance=dict(provenance))


def _base_provenance(meta: dict[str, Any], config: Config, data: bytes | None, sidecar: bytes | None) -> dict:
    prov: dict[str, Any] = {
        "source_path": meta["rel_path"],
        "config_json": config.to_json(),
        "config_sha256": config.sha256,
        "command": meta["command"],
        "host": socket.gethostname(),
    }
    if data is not None:
        prov["source_sha256"] = _sha256(data)
        prov["source_bytes"] = len(data)
    if sidecar is not None:
        prov["sidecar_sha256"] = _sha256(sidecar)
    return prov


def _dist_version(dist: str) -> str:
    """A distribution's version without importing it (the parent never starts Taichi)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return "unknown"


def _failure_provenance(src: PartSource, config: Config, *, command: str, arch: str, elapsed_s: float) -> dict:
    """SPEC 6 provenance for a part the parent records as failed (no worker result)."""
    import numpy as np

    now = _dt.datetime.now(_dt.timezone.utc)
    finished = now.strftime("%Y-%m-%dT%H:%M:%S.%fZ")
    started = (now - _dt.timedelta(seconds=max(0.0, float(elapsed_s)))).strftime("%Y-%m-%dT%H:%M:%S.%fZ")
    prov = _base_provenance({"rel_path": src.rel_path, "command": command}, config, None, None)
    try:
        data = src.path.read_bytes()
        prov.update(source_sha256=_sha256(data), source_bytes=len(data))
    except OSError:
        prov.update(source_sha256="", source_bytes=src.size)
    prov.update(
        tpath_version=tpath_version(), taichi_version=_dist_version("taichi"), numpy_version=np.__version__,
        python_version=platform.python_version(), arch=arch, started_utc=started, finished_utc=finished,
        elapsed_s=float(elapsed_s), stage_seconds_json="{}",
    )
    return prov


def _plan_bytes(
    data: bytes, sidecar: bytes | None, meta: dict[str, Any], config: Config, planner: Callable[..., Any]
) -> tuple[bytes, str | None, str, dict[str, float], str]:
    """Plan one part's bytes and serialise it: the code path of every worker.

    Returns ``(part_file_image, gcode_text_or_None, gcode_error, timings, kind)``
    with ``kind`` "ok", "planner" (a failed result) or "exception" (the
    planner raised; turned into a failed result here).
    """
    from . import io as tio

    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    base = _base_provenance(meta, config, data, sidecar)
    timings["hash_s"] = time.perf_counter() - t0
    started = utc_now()
    t0 = time.perf_counter()
    try:
        extra = {"part_id": meta["part_id"]} if _takes_part_id(planner) else {}
        result = planner(
            data, suffix=meta["suffix"], name=meta["name"], config=config,
            source_path=meta["rel_path"], sidecar_bytes=sidecar, **extra,
        )
        kind = "ok" if result.status == "ok" else "planner"
    except Exception as exc:  # plan_part should not raise; a bug must not end the batch
        text = " ".join(str(exc).split())
        reason = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
        log.debug("%s: planner raised\n%s", meta["part_id"], traceback.format_exc())
        base.update(started_utc=started, finished_utc=utc_now(), elapsed_s=time.perf_counter() - t0,
                    traceback=traceback.format_exc())
        result = _failed_result(meta["part_id"], f"planner raised {reason}", base)
        kind = "exception"
    timings["plan_s"] = time.perf_counter() - t0
    result.part_id = meta["part_id"]
    prov = dict(result.provenance or {})
    for key in ("source_path", "source_sha256", "source_bytes", "command", "sidecar_sha256"):
        if key in base:
            prov[key] = base[key]
    for key in ("config_json", "config_sha256", "host"):
        prov.setdefault(key, base[key])
    prov.setdefault("started_utc", started)
    prov.setdefault("finished_utc", utc_now())
    prov.setdefault("elapsed_s", timings["plan_s"])
    result.provenance = prov
    if result.status != "ok" and not result.error:
        result.error = "failed without a reason"
    gcode_text = None
    gcode_error = ""
    if meta.get("gcode") and result.status == "ok" and getattr(result, "toolpath", None) is not None:
        t0 = time.perf_counter()
        try:
            from .gcode import gcode_text as _gcode_text
            from .setup import describe

            gcode_text = _gcode_text(result.toolpath, config, part_id=meta["part_id"],
                                     header_comment="\n".join(filter(None, (f"source {meta['rel_path']}",
                                                                            describe(result.mesh_info)))))
        except Exception as exc:
            gcode_error = f"G-code: {type(exc).__name__}: {' '.join(str(exc).split())}"
        timings["gcode_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    image = tio.part_to_bytes(result)
    timings["serialise_s"] = time.perf_counter() - t0
    return image, gcode_text, gcode_error, timings, kind


def _store(out: Path, part_id: str, image: bytes, gcode_text: str | None, gcode_wanted: bool) -> float:
    """Write a part file (and its G-code, or drop a stale one); return seconds spent."""
    t0 = time.perf_counter()
    gpath = out / "gcode" / f"{part_id}.ngc"
    if gcode_text is not None:
        gpath.parent.mkdir(exist_ok=True)
        write_atomic(gpath, gcode_text.encode("ascii"))
    elif gcode_wanted or gpath.exists():
        with contextlib.suppress(FileNotFoundError):
            gpath.unlink()  # a failed part keeps no stale program
    write_atomic(cat.part_file(out, part_id), image)
    return time.perf_counter() - t0


def _run_local_task(task: dict[str, Any]) -> dict[str, Any]:
    """Pool task: read, plan, write; return the part's summary row and timings."""
    t0 = time.perf_counter()
    data = Path(task["path"]).read_bytes()
    sidecar = Path(task["sidecar"]).read_bytes() if task.get("sidecar") else None
    read_s = time.perf_counter() - t0
    image, gtext, gerr, timings, kind = _plan_bytes(
        data, sidecar, task, _worker_state["config"], _worker_state["planner"]
    )
    timings["read_s"] = read_s
    out = Path(task["out"])
    timings["write_s"] = _store(out, task["part_id"], image, gtext, bool(task.get("gcode")))
    row = cat.read_part_summary(cat.part_file(out, task["part_id"]))
    return {"row": row, "kind": kind, "timings": timings, "gcode_error": gerr}


def plan_remote(payload: dict[str, Any]) -> dict[str, Any]:
    """Dask task: plan one part from its bytes; return the part file image.

    ``payload`` holds ``data`` (bytes), ``sidecar`` (bytes or None),
    ``config_json``, ``arch``, ``threads_by_host`` and the part's metadata.
    Returns ``{"image": bytes, "gcode": str|None, "gcode_error", "kind",
    "timings", "host"}``. Planning is serialised within one worker process
    (Taichi is initialised once per process and not shared between threads).
    """
    from . import runtime

    with _worker_lock:
        if runtime.arch() is None:
            # this host's share of the cores: its Dask threads split them
            n = max(1, int(payload.get("threads_by_host", {}).get(socket.gethostname(), 1)))
            threads = max(1, _cores() // n)
            os.environ["TPATH_THREADS"] = str(threads)
            runtime.init(payload["arch"], threads=threads)
        key = (payload["config_json"], payload["planner"])
        if _worker_state.get("key") != key:
            _worker_state.update(key=key, config=Config.from_json(payload["config_json"]),
                                 planner=_load_planner(payload["planner"]))
        image, gtext, gerr, timings, kind = _plan_bytes(
            payload["data"], payload.get("sidecar"), payload, _worker_state["config"], _worker_state["planner"]
        )
    return {"image": image, "gcode": gtext, "gcode_error": gerr, "kind": kind, "timings": timings,
            "host": socket.gethostname()}


# --------------------------------------------------------------------------- the run


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def default_out(root: Path) -> Path:
    """``DIR.tpath`` beside ``DIR``."""
    root = Path(root).resolve()
    return root.parent / f"{root.name}.tpath"


def check_scheduler_address(address: str) -> str:
    """Validate ``tcp://HOST:PORT`` (or ``tls://``); return it stripped."""
    a = address.strip()
    m = _SCHEDULER_RE.match(a)
    if not m or not 0 < int(m.group(3)) < 65536:
        raise UsageError(f"--scheduler: expected tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786), got {address!r}")
    return a


def _cleanup_temporaries(out: Path) -> int:
    n = 0
    for folder in (out, out / cat.PARTS_DIR, out / "gcode"):
        if not folder.is_dir():
            continue
        for p in folder.glob(".*.tmp"):
            with contextlib.suppress(OSError):
                p.unlink()
                n += 1
    if n:
        log.info("removed %d temporary file(s) left by an interrupted run", n)
    return n


def _resume_state(
    parts: list[PartSource], out: Path, config: Config, *, force: bool, gcode: bool
) -> tuple[list[PartSource], dict[str, dict[str, Any]]]:
    """Split parts into (to plan, {part_id: summary row of an up-to-date ok part file})."""
    todo: list[PartSource] = []
    done: dict[str, dict[str, Any]] = {}
    want_cfg = config.sha256
    for src in parts:
        pfile = cat.part_file(out, src.part_id)
        if force or not pfile.exists():
            todo.append(src)
            continue
        try:
            row = cat.read_part_summary(pfile)
        except (OSError, ValueError, KeyError) as exc:
            log.warning("%s: unreadable part file, planning again (%s)", pfile.name, exc)
            todo.append(src)
            continue
        prov = row["provenance"]
        fresh = (
            row["status"] == "ok"
            and row["config_sha256"] == want_cfg
            and row["source_path"] == src.rel_path
            and int(prov.get("source_bytes", -1)) == src.size
            and (not gcode or (out / "gcode" / f"{src.part_id}.ngc").exists())
        )
        if fresh:
            try:
                fresh = row["source_sha256"] == _sha256(src.path.read_bytes())
                side_hash = _sha256(src.sidecar.read_bytes()) if src.sidecar else ""
                fresh = fresh and str(prov.get("sidecar_sha256", "")) == side_hash
            except OSError as exc:
                log.warning("%s: cannot read (%s)", src.rel_path, exc.strerror or exc)
                fresh = False
        if fresh:
            done[src.part_id] = row
        else:
            todo.append(src)
    return todo, done


def _task_meta(src: PartSource, out: Path, *, gcode: bool, command: str) -> dict[str, Any]:
    return {
        "part_id": src.part_id,
        "rel_path": src.rel_path,
        "path": str(src.path),
        "sidecar": str(src.sidecar) if src.sidecar else None,
        "suffix": src.suffix,
        "name": PurePosixPath(src.rel_path).stem,
        "out": str(out),
        "gcode": gcode,
        "command": command,
    }


def _record_from_row(row: dict[str, Any], *, kind: str, skipped: bool, timings=None) -> PartRecord:
    metrics = {k: row[k] for k in cat.INT_METRICS + cat.FLOAT_METRICS}
    return PartRecord(
        part_id=row["part_id"], source_path=row["source_path"], status=row["status"], error=row["error"],
        kind=kind if row["status"] != "ok" else "ok", skipped=skipped, elapsed_s=row["elapsed_s"],
        file=row["file"], metrics=metrics, timings=dict(timings or {}),
    )


class _Run:
    """State of one run (kept out of the public API)."""

    def __init__(self, root, out, config, *, gcode, command, progress, total, skipped, arch):
        self.root, self.out, self.config, self.arch = root, out, config, arch
        self.gcode, self.command, self.progress = gcode, command, progress
        self.rows: dict[str, dict[str, Any]] = {}
        self.records: list[PartRecord] = []
        self.total, self.skipped = total, skipped
        self.done = self.failed = 0
        self.t0 = time.monotonic()
        self.timings = {"write_s": 0.0, "serialise_s": 0.0, "gcode_s": 0.0, "source_s": 0.0, "catalogue_s": 0.0,
                        "read_s": 0.0, "plan_s": 0.0}
        self._cat_last = time.monotonic()
        self._cat_cost = 0.0
        self._cat_new = 0
        self.expected: set[str] = set()

    def emit(self, kind: str, record: PartRecord | None = None, message: str = "") -> None:
        if self.progress is not None:
            self.progress(ProgressEvent(kind, self.total, self.done, self.failed, self.skipped, record,
                                        time.monotonic() - self.t0, message))

    def finish_part(self, row: dict[str, Any], kind: str, timings: dict[str, float], gcode_error: str = "") -> None:
        rec = _record_from_row(row, kind=kind, skipped=False, timings=timings)
        self.rows[rec.part_id] = row
        self.records.append(rec)
        self.done += 1
        self.failed += not rec.ok
        for key in ("write_s", "plan_s", "serialise_s", "gcode_s"):
            self.timings[key] += timings.get(key, 0.0)
        # reading and hashing the source inside the workers
        self.timings["source_s"] += timings.get("read_s", 0.0) + timings.get("hash_s", 0.0)
        if rec.ok:
            part_log.info("ok      %s (%.2f s)", rec.source_path, timings.get("plan_s", rec.elapsed_s))
        else:
            part_log.warning("failed  %s: %s", rec.source_path, rec.error)
        if gcode_error:
            log.warning("%s: %s", rec.source_path, gcode_error)
        self.emit("part", rec)
        self._cat_new += 1
        self.maybe_catalogue()

    def fail_part(self, src: PartSource, error: str, kind: str, elapsed: float, tb: str | None = None) -> None:
        """Record a part whose worker gave no result (timeout, death, exception)."""
        if tb:
            log.debug("%s: traceback from the worker\n%s", src.rel_path, tb)
        t0 = time.perf_counter()
        prov = _failure_provenance(src, self.config, command=self.command, arch=self.arch, elapsed_s=elapsed)
        from . import io as tio

        image = tio.part_to_bytes(_failed_result(src.part_id, error, prov))
        write_s = _store(self.out, src.part_id, image, None, self.gcode) + time.perf_counter() - t0
        row = cat.read_part_summary(cat.part_file(self.out, src.part_id))
        self.finish_part(row, kind, {"write_s": write_s})

    def maybe_catalogue(self, *, force: bool = False) -> None:
        now = time.monotonic()
        due = self._cat_new > 0 and (self._cat_new >= CATALOGUE_EVERY_PARTS or now - self._cat_last >= CATALOGUE_EVERY_S)
        wait = self._cat_cost / CATALOGUE_MAX_SHARE if CATALOGUE_MAX_SHARE > 0 else 0.0
        if not force and not (due and now - self._cat_last >= wait):
            return
        t0 = time.perf_counter()
        pending = len(self.expected - set(self.rows))
        cat.write_catalogue(self.out, self.rows.values(), config_json=self.config.to_json(), n_pending=pending)
        self._cat_cost = time.perf_counter() - t0
        self.timings["catalogue_s"] += self._cat_cost
        self._cat_last, self._cat_new = time.monotonic(), 0


def run_catalogue(
    root: Path | str,
    out: Path | str | None = None,
    config: Config | None = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    timeout_s: float | None = None,
    gcode: bool = False,
    arch: str = "cpu",
    progress: Callable[[ProgressEvent], None] | None = None,
    run_log: bool = True,
    command: str | None = None,
    planner: str = DEFAULT_PLANNER,
) -> RunSummary:
    """Plan every part below ``root`` into ``out`` (see the module docstring).

    Parameters
    ----------
    root : Path
        Catalogue folder.
    out : Path, optional
        Output folder; default ``root.tpath`` beside ``root``.
    config : Config, optional
        Planner settings (default: the paper's); its hash decides resume.
    workers : int, optional
        Local worker processes; default the usable cores, capped at the
        cores and at the parts to plan; 0 plans in this process.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a Dask scheduler; ``workers`` is then ignored.
    force : bool
        Plan every part again, even up-to-date ones.
    timeout_s : float, optional
        Per-part wall-clock limit (s); a part past it is recorded as failed.
    gcode : bool
        Also write ``OUT/gcode/<part_id>.ngc`` for ok parts.
    arch : str
        Taichi arch for the workers ("cpu", "cuda", "vulkan", "auto").
    progress : callable, optional
        Called with a :class:`ProgressEvent` at the start, after each part,
        and at the end.
    run_log : bool
        Append this run's log records to ``OUT/run.log``.
    command : str, optional
        Command line stored in provenance; default ``sys.argv``.
    planner : str
        ``"module:function"`` with the signature of
        ``tpath.pipeline.plan_part`` (the default).

    Raises
    ------
    UsageError, LockError, ConfigError
        Before any part is planned (bad folders, address, options; OUT busy).
    """
    t_start = time.monotonic()
    config = config or Config()
    root = Path(root)
    if not root.exists():
        raise UsageError(f"{root}: no such folder")
    if not root.is_dir():
        raise UsageError(f"{root}: not a folder (expected a catalogue folder of surface files)")
    root = root.resolve()
    out = Path(out).absolute() if out is not None else default_out(root)
    if out.resolve() == root.resolve():
        raise UsageError(f"{out}: OUT must not be DIR itself")
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is not a folder")
    if scheduler is not None:
        scheduler = check_scheduler_address(scheduler)
    if workers is not None and workers < 0:
        raise UsageError(f"--workers: expected >= 0, got {workers}")
    if timeout_s is not None and not timeout_s > 0:
        raise UsageError(f"--timeout: expected > 0 seconds, got {timeout_s}")
    _load_planner(planner)  # fail early on a bad planner spec
    command = command or (shlex.join(sys.argv) if sys.argv and sys.argv[0] else f"run_catalogue({str(root)!r})")

    lock = RunLock(out).acquire()
    handler = None
    pkg_log = logging.getLogger("tpath")
    old_level = pkg_log.level
    try:
        if run_log:
            handler = logging.FileHandler(out / "run.log", encoding="utf-8")
            handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)-7s %(name)s: %(message)s"))
            handler.setLevel(logging.DEBUG)
            pkg_log.addHandler(handler)
            if pkg_log.getEffectiveLevel() > logging.DEBUG:
                pkg_log.setLevel(logging.DEBUG)
        log.info("run started: %s -> %s (%s)", root, out, command)
        (out / cat.PARTS_DIR).mkdir(parents=True, exist_ok=True)
        _cleanup_temporaries(out)

        supported_suffixes()  # imports the loaders outside the timing
        t0 = time.perf_counter()
        parts = discover(root, exclude=(out,))
        discovery_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        todo, done_rows = _resume_state(parts, out, config, force=force, gcode=gcode)
        resume_s = time.perf_counter() - t0
        log.info("%d part(s) found, %d up to date, %d to plan (discovery %.3f s, resume check %.3f s)",
                 len(parts), len(done_rows), len(todo), discovery_s, resume_s)
        others = sorted(p.stem for p in (out / cat.PARTS_DIR).glob("*.h5") if p.stem not in {s.part_id for s in parts})
        if others:
            log.info("%d part file(s) in %s have no source in %s any more (kept, not catalogued)",
                     len(others), out / cat.PARTS_DIR, root)

        run = _Run(root, out, config, gcode=gcode, command=command, progress=progress,
                   total=len(todo), skipped=len(done_rows), arch=arch)
        run.t0 = t_start
        run.expected = {p.part_id for p in parts}
        run.timings.update(discovery_s=discovery_s, resume_s=resume_s)
        for pid, row in done_rows.items():
            run.rows[pid] = row
            run.records.append(_record_from_row(row, kind="ok", skipped=True))
        run.emit("start")

        cores = _cores()
        n_workers = threads = 0
        interrupted = False
        try:
            if not todo:
                pass
            elif scheduler is not None:
                n_workers, threads = _execute_dask(run, todo, scheduler, timeout_s=timeout_s, arch=arch,
                                                   planner=planner)
            elif workers == 0:
                n_workers, threads = 0, cores
                if timeout_s is not None:
                    log.warning("--timeout is not enforced with --workers 0 (planning in this process)")
                _execute_inline(run, todo, arch=arch, planner=planner)
            else:
                want = cores if workers is None else workers
                if want > cores:
                    log.warning("--workers %d is above the %d usable cores; using %d", want, cores, cores)
                n_workers = max(1, min(want, cores, len(todo)))
                threads = max(1, cores // n_workers)
                _execute_local(run, todo, n_workers, threads, timeout_s=timeout_s, arch=arch, planner=planner)
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            t0 = time.perf_counter()
            ids = [p.part_id for p in parts]
            rows = cat.build_catalogue(out, ids, config_json=config.to_json(),
                                       n_pending=len([i for i in ids if i not in run.rows]))
            run.timings["catalogue_s"] += time.perf_counter() - t0
            if interrupted:
                log.warning("run interrupted: %d of %d part(s) planned", run.done, run.total)
        # the final catalogue was read back from the part files: trust it over memory
        by_id = {r["part_id"]: r for r in rows}
        records = sorted(run.records, key=lambda r: r.part_id)
        for rec in records:
            row = by_id.get(rec.part_id)
            if row is not None and (row["status"] != rec.status):
                log.warning("%s: part file says %s, run recorded %s", rec.part_id, row["status"], rec.status)
        elapsed = time.monotonic() - t_start
        summary = RunSummary(root=root, out=out, records=records, elapsed_s=elapsed, workers=n_workers,
                             threads=threads, scheduler=scheduler, timings=dict(run.timings))
        log.info(
            "run finished: %d part(s), %d ok, %d failed, %d skipped in %.1f s (%.0f parts/h, overhead %.1f %%)",
            summary.n_parts, summary.n_ok, summary.n_failed, summary.n_skipped, elapsed,
            summary.parts_per_hour, 100 * summary.overhead_fraction,
        )
        run.emit("end")
        return summary
    finally:
        if handler is not None:
            pkg_log.removeHandler(handler)
            handler.close()
            pkg_log.setLevel(old_level)
        lock.release()


def _worker_env(threads: int) -> dict[str, str]:
    env = {k: str(threads) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                      "NUMEXPR_NUM_THREADS", "TPATH_THREADS")}
    env["TI_SKIP_VERSION_CHECK"] = "ON"
    env["ENABLE_TAICHI_HEADER_PRINT"] = "False"
    return env


def _execute_local(run: _Run, todo: list[PartSource], n_workers: int, threads: int, *, timeout_s, arch, planner):
    from .pool import ProcessPool

    log.info("planning %d part(s) on %d local worker(s) x %d thread(s)", len(todo), n_workers, threads)
    by_id = {s.part_id: s for s in todo}
    tasks = ((s.part_id, _task_meta(s, run.out, gcode=run.gcode, command=run.command)) for s in todo)
    t0 = time.monotonic()
    with ProcessPool(_run_local_task, n_workers, initializer=_init_local_worker,
                     initargs=(arch, threads, run.config.to_json(), planner),
                     timeout_s=timeout_s, env=_worker_env(threads)) as pool:
        for outcome in pool.imap_unordered(tasks):
            src = by_id[outcome.task_id]
            if outcome.ok:
                v = outcome.value
                run.finish_part(v["row"], v["kind"], v["timings"], v.get("gcode_error", ""))
            else:
                run.fail_part(src, outcome.error or "failed", outcome.kind, outcome.elapsed_s, outcome.traceback)
        run.timings["startup_s"] = pool.first_ready_s or 0.0
        run.timings["execute_s"] = time.monotonic() - t0
        run.timings["workers_replaced"] = float(pool.n_replaced)


def _execute_inline(run: _Run, todo: list[PartSource], *, arch, planner):
    log.info("planning %d part(s) in this process", len(todo))
    t0 = time.monotonic()
    _init_local_worker(arch, _cores(), run.config.to_json(), planner)
    run.timings["startup_s"] = time.monotonic() - t0
    for src in todo:
        meta = _task_meta(src, run.out, gcode=run.gcode, command=run.command)
        try:
            v = _run_local_task(meta)
        except Exception as exc:  # reading or writing failed
            run.fail_part(src, f"{type(exc).__name__}: {' '.join(str(exc).split())}", "exception", 0.0,
                          traceback.format_exc())
            continue
        run.finish_part(v["row"], v["kind"], v["timings"], v.get("gcode_error", ""))
    run.timings["execute_s"] = time.monotonic() - t0


def _is_killed_worker(exc: BaseException) -> bool:
    return type(exc).__name__ == "KilledWorker"


def _execute_dask(run: _Run, todo: list[PartSource], address: str, *, timeout_s, arch, planner):
    try:
        import distributed
    except ImportError:
        raise UsageError("--scheduler needs Dask: pip install 'tpath[dask]'") from None
    try:
        client = distributed.Client(address, timeout="15s", set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise UsageError(f"--scheduler: cannot reach a Dask scheduler at {address} ({exc})") from None
    try:
        try:
            client.wait_for_workers(1, timeout=60)
        except TimeoutError:
            raise UsageError(f"--scheduler: no Dask worker connected to {address} within 60 s") from None
        nthreads = client.nthreads()
        slots = max(1, sum(nthreads.values()))
        by_host: dict[str, int] = {}
        for addr, n in nthreads.items():
            host = distributed.comm.get_address_host(addr)
            by_host[host] = by_host.get(host, 0) + int(n)
        # Dask reports addresses; workers compare their hostname: map both
        threads_by_host = dict(by_host)
        with contextlib.suppress(Exception):
            names = client.run(socket.gethostname)
            threads_by_host = {}
            for addr, name in names.items():
                threads_by_host[name] = threads_by_host.get(name, 0) + int(nthreads.get(addr, 1))
        log.info("planning %d part(s) on Dask at %s: %d worker(s), %d thread(s)",
                 len(todo), address, len(nthreads), slots)
        config_json = run.config.to_json()
        queue = list(reversed(todo))
        active: dict[Any, tuple[PartSource, float]] = {}
        finished: _queue.Queue = _queue.Queue()
        t_exec = time.monotonic()

        def submit(src: PartSource) -> None:
            t0 = time.perf_counter()
            try:
                data = src.path.read_bytes()
                side = src.sidecar.read_bytes() if src.sidecar else None
            except OSError as exc:
                run.timings["read_s"] += time.perf_counter() - t0
                run.fail_part(src, f"cannot read: {exc.strerror or exc}", "exception", 0.0)
                return
            run.timings["read_s"] += time.perf_counter() - t0
            payload = _task_meta(src, run.out, gcode=run.gcode, command=run.command)
            payload.update(data=data, sidecar=side, config_json=config_json, arch=arch, planner=planner,
                           threads_by_host=threads_by_host)
            if len(data) > 4 * 2**20:
                payload["data"] = client.scatter(data, direct=False)
            fut = client.submit(plan_remote, payload, key=f"tpath-plan-{src.part_id}-{os.urandom(4).hex()}",
                                pure=False, retries=0)
            active[fut] = (src, time.monotonic())
            fut.add_done_callback(finished.put)

        while queue or active:
            while queue and len(active) < slots:
                submit(queue.pop())
            if not active:
                continue
            wait_s = None
            if timeout_s is not None:
                wait_s = max(0.05, min(t + timeout_s for _, t in active.values()) - time.monotonic())
            done = []
            with contextlib.suppress(_queue.Empty):
                done.append(finished.get(timeout=wait_s))
                while True:
                    done.append(finished.get_nowait())
            for fut in done:
                if fut not in active:  # cancelled after a timeout
                    continue
                src, t_sub = active.pop(fut)
                try:
                    res = fut.result()
                except Exception as exc:
                    if _is_killed_worker(exc):
                        reason = "Dask worker process died while planning (KilledWorker)"
                        kind = "died"
                    else:
                        reason = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
                        kind = "exception"
                    run.fail_part(src, reason, kind, time.monotonic() - t_sub)
                    continue
                finally:
                    fut.release()
                write_s = _store(run.out, src.part_id, res["image"], res["gcode"], run.gcode)
                row = cat.read_part_summary(cat.part_file(run.out, src.part_id))
                timings = dict(res["timings"], write_s=write_s)
                run.finish_part(row, res["kind"], timings, res.get("gcode_error", ""))
            if timeout_s is not None:
                now = time.monotonic()
                for fut, (src, t_sub) in list(active.items()):
                    if now - t_sub >= timeout_s:
                        active.pop(fut)
                        fut.cancel()
                        run.fail_part(src, f"timed out after {timeout_s:g} s", "timeout", now - t_sub)
        run.timings["execute_s"] = time.monotonic() - t_exec
        return slots, 0
    finally:
        client.close()
