"""``tpath compare PATH``: the region path against both iso-planar benchmarks (paper Table 1, Fig. 27)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..errors import TpathError
from .common import fail


def _scallop_target(config_json) -> float:
    """h (mm) of the config a part was planned with (NaN when unknown)."""
    try:
        text = config_json.decode() if isinstance(config_json, bytes) else str(config_json)
        return float(json.loads(text)["tool"]["scallop_mm"])
    except (ValueError, KeyError, TypeError):
        return math.nan


def _rows_from_part(path: Path, machine=None) -> list[dict] | None:
    """One row per path of a part file (None for a failed part); with ``machine`` the times are
    re-estimated from the stored paths. Each row carries the part's planned scallop ``h_mm``."""
    import h5py

    if machine is not None:
        from ..io import read_part
        from ..kinematics import estimate_time

        r = read_part(path)
        if not r.ok:
            return None
        h = _scallop_target(r.provenance.get("config_json"))
        out = []
        paths = [("region", r.toolpath, r.metrics)] + [(k, b.toolpath, b.metrics) for k, b in r.benchmarks.items()]
        for name, tp, m in paths:
            est = estimate_time(tp, machine)
            out.append({"part": r.part_id, "path": name, **m, "est_time_s": est.total_s, "h_mm": h})
        return out
    rows = []
    with h5py.File(path, "r") as f:
        pid = f.attrs.get("part_id", path.stem)
        pid = pid.decode() if isinstance(pid, bytes) else str(pid)
        if f.attrs.get("status", b"") not in ("ok", b"ok"):
            return None
        h = _scallop_target(f["provenance"].attrs.get("config_json")) if "provenance" in f else math.nan
        groups = [("region", f["metrics"])] + [(k, g) for k, g in f.get("benchmarks", {}).items()]
        for name, g in groups:
            a = {k: (v.item() if hasattr(v, "item") else v) for k, v in g.attrs.items()}
            rows.append({"part": pid, "path": name, **a, "h_mm": h})
    return rows


def compare_command(
    path: Annotated[Path, typer.Argument(help="A part file, a catalogue.h5, or a run folder.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the rows as JSON.")] = False,
    config: Annotated[Optional[Path], typer.Option(
        "--config", "-c", help="TOML whose [machine] section re-estimates the times from the stored paths."
    )] = None,
    controller: Annotated[str, typer.Option(
        "--controller", help="model (the time model only) or linuxcnc (also run each path's G-code on LinuxCNC's "
        "planner in its simulator and print its time beside the model's)."
    )] = "model",
) -> None:
    """The paper's comparison (Table 1, Fig. 27): region path against both iso-planar benchmarks."""
    import sys

    from rich.console import Console
    from rich.table import Table

    from ..config import Config

    if controller not in ("model", "linuxcnc"):
        raise fail(f"--controller: expected model or linuxcnc, got {controller!r}")
    machine = None
    if config is not None:
        try:
            machine = Config.from_toml(config).machine
        except TpathError as exc:
            raise fail(str(exc))

    p = path
    files: list[Path]
    if p.is_dir():
        parts = p / "parts"
        files = sorted(parts.glob("*.h5")) if parts.is_dir() else sorted(p.glob("*.h5"))
    elif p.name == "catalogue.h5":
        files = sorted((p.parent / "parts").glob("*.h5"))
    elif p.is_file():
        files = [p]
    else:
        raise fail(f"{p}: no such file or folder")
    rows: list[dict] = []
    n_failed = 0
    for f in files:
        try:
            got = _rows_from_part(f, machine)
        except OSError as exc:
            typer.echo(f"tpath: warning: {f}: unreadable ({exc})", err=True)
            continue
        if got is None:
            n_failed += 1
        else:
            rows.extend(got)
    if not rows:
        raise fail(f"{p}: no ok part files with metrics found", 1)
    lcnc = False
    if controller == "linuxcnc":
        from ..linuxcnc import unavailable_reason

        why = unavailable_reason()
        if why:
            typer.echo(f"tpath: LinuxCNC times skipped: {why}", err=True)
        else:
            lcnc = True
            _add_linuxcnc_times(files, rows, machine)
    if as_json:
        typer.echo(json.dumps(rows, indent=1, default=float))
        return
    times_for = f"the machine in {config}" if config is not None else "the machine each part was planned for"
    t = Table(title=f"Region path vs iso-planar benchmarks (paper Table 1 and Fig. 27); times for {times_for}")
    cols = ["part", "path", "cut length mm", "time s", "region saves", "B travel deg", "C travel deg", "scallop mm",
            "gouge mm"]
    if lcnc:
        cols[4:4] = ["LinuxCNC s", "LinuxCNC region saves"]
    for col in cols:
        t.add_column(col, justify="left" if col in ("part", "path") else "right")
    by_part: dict[str, dict[str, dict]] = {}
    for r in rows:
        by_part.setdefault(r["part"], {})[r["path"]] = r
    totals: dict[str, float] = {}
    n_over = 0

    def f(v, d=1):
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{d}f}"

    for part, paths in by_part.items():
        base = paths.get("region", {}).get("est_time_s")
        for name in ("region", "isoplanar_x", "isoplanar_y"):
            if name not in paths:
                continue
            r = paths[name]
            tm = r.get("est_time_s")
            totals[name] = totals.get(name, 0.0) + (tm or 0.0)
            rel = "" if name == "region" or not base or not tm else f"{100 * (1 - base / tm):+.0f} %"
            sc = r.get("max_scallop_mm")
            over = sc is not None and math.isfinite(sc) and sc > r.get("h_mm", math.nan)  # NaN h: no mark
            n_over += over
            sp = r.get("spacing")
            sp = sp.decode() if isinstance(sp, bytes) else sp
            label = f"{name} ({sp})" if name == "region" and sp else name
            cells = [part, label, f(r.get("path_length_mm")), f(tm), rel, f(r.get("b_travel_deg")),
                     f(r.get("c_travel_deg")), f(sc, 3) + (" *" if over else ""), f(r.get("max_gouge_mm"), 4)]
            if lcnc:
                lt, lbase = r.get("linuxcnc_time_s"), paths.get("region", {}).get("linuxcnc_time_s")
                totals["lcnc_" + name] = totals.get("lcnc_" + name, 0.0) + (lt or 0.0)
                lrel = "" if name == "region" or not lbase or not lt else f"{100 * (1 - lbase / lt):+.0f} %"
                cells[4:4] = [f(lt), lrel]
            t.add_row(*cells)
    console = Console(width=None if sys.stdout.isatty() else 140)
    console.print(t)
    console.print("cut length: cutting moves only; region saves: machining time the region path saves against that path "
                  "(negative: it takes longer)")
    if n_over:
        console.print(f"* {n_over} path(s) leave a scallop above the planned height h (tool.scallop_mm); scallop mm is "
                      "the largest interior scallop of the ball sweep")
    if n_failed:
        console.print(f"{n_failed} failed part file(s) not included (see `tpath inspect`)")
    if "region" in totals:
        for name in ("isoplanar_x", "isoplanar_y"):
            if totals.get(name):
                gain = 100 * (1 - totals["region"] / totals[name])
                verdict = f"{gain:.0f} % less machining time" if gain >= 0 else f"{-gain:.0f} % more machining time"
                console.print(
                    f"all parts: region path {totals['region']:.0f} s against {name} {totals[name]:.0f} s: {verdict}"
                )
            if lcnc and totals.get("lcnc_" + name) and totals.get("lcnc_region"):
                gain = 100 * (1 - totals["lcnc_region"] / totals["lcnc_" + name])
                console.print(f"all parts on LinuxCNC: region path {totals['lcnc_region']:.0f} s against {name} "
                              f"{totals['lcnc_' + name]:.0f} s: {gain:+.0f} % saved")


def _add_linuxcnc_times(files: list[Path], rows: list[dict], machine=None) -> None:
    """Run every stored path's G-code on LinuxCNC's planner (:mod:`tpath.linuxcnc`); adds ``linuxcnc_time_s``
    to each row (NaN where the run failed, with a one-line warning)."""
    from ..config import Config
    from ..gcode import gcode_text
    from ..io import read_part
    from ..linuxcnc import run_program

    by_key = {(r["part"], r["path"]): r for r in rows}
    for f in files:
        try:
            part = read_part(f)
        except (OSError, TpathError):
            continue
        if not part.ok:
            continue
        cfg = Config.from_json(part.provenance.get("config_json", "{}"))
        if machine is not None:
            cfg = dataclasses.replace(cfg, machine=machine)
        paths = [("region", part.toolpath)] + [(k, b.toolpath) for k, b in part.benchmarks.items()]
        for name, tp in paths:
            row = by_key.get((part.part_id, name))
            if row is None:
                continue
            try:
                got = run_program(gcode_text(tp, cfg, part_id=part.part_id, check_limits=False), cfg.machine)
                row["linuxcnc_time_s"] = got.motion_s
            except TpathError as exc:
                typer.echo(f"tpath: warning: {f} {name}: LinuxCNC run failed ({exc})", err=True)
                row["linuxcnc_time_s"] = math.nan
