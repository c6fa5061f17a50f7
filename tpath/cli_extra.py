"""Commands beside plan/run/inspect: gcode, compare, datasets, bench."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Optional

import typer

from .errors import TpathError


def _fail(message: str, code: int = 2) -> typer.Exit:
    typer.echo(f"tpath: error: {message}", err=True)
    return typer.Exit(code)


def gcode_command(
    part: Path = typer.Argument(..., help="A part file written by `tpath plan` or `tpath run`."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="G-code file [default PART with suffix .ngc]."),
    path: str = typer.Option("region", "--path", help="Which path: region, isoplanar_x or isoplanar_y."),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks."),
) -> None:
    """Post-process a part file's tool path into G-code for the B-C table (LinuxCNC / ISO)."""
    from .config import Config
    from .gcode import write_gcode
    from .io import read_part

    if not part.exists():
        raise _fail(f"{part}: no such file")
    try:
        r = read_part(part)
        if not r.ok:
            raise _fail(f"{part}: the part failed ({r.error}); nothing to post-process", 1)
        cfg = Config.from_json(r.provenance.get("config_json", "{}"))
        if path == "region":
            tp = r.toolpath
        elif path in r.benchmarks:
            tp = r.benchmarks[path].toolpath
        else:
            raise _fail(f"--path: expected region, {', '.join(r.benchmarks) or 'no benchmarks stored'}; got {path!r}")
        dest = out or part.with_suffix(".ngc" if path == "region" else f".{path}.ngc")
        write_gcode(dest, tp, cfg, part_id=r.part_id)
        typer.echo(f"{dest}: {tp.n_points} points")
    except typer.Exit:
        raise
    except TpathError as exc:
        if debug:
            raise
        raise _fail(str(exc), 1)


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
        from .io import read_part
        from .kinematics import estimate_time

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
    path: Path = typer.Argument(..., help="A part file, a catalogue.h5, or a run folder."),
    as_json: bool = typer.Option(False, "--json", help="Print the rows as JSON."),
    config: Optional[Path] = typer.Option(
        None, "--config", "-c", help="TOML whose [machine] section re-estimates the times from the stored paths."
    ),
) -> None:
    """The paper's comparison (Table 1, Fig. 27): region path against both iso-planar benchmarks."""
    import sys

    from rich.console import Console
    from rich.table import Table

    from .config import Config

    machine = None
    if config is not None:
        try:
            machine = Config.from_toml(config).machine
        except TpathError as exc:
            raise _fail(str(exc))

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
        raise _fail(f"{p}: no such file or folder")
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
        raise _fail(f"{p}: no ok part files with metrics found", 1)
    if as_json:
        typer.echo(json.dumps(rows, indent=1, default=float))
        return
    times_for = f"the machine in {config}" if config is not None else "the machine each part was planned for"
    t = Table(title=f"Region path vs iso-planar benchmarks (paper Table 1 and Fig. 27); times for {times_for}")
    for col in ("part", "path", "cut length mm", "time s", "region saves", "B travel deg", "C travel deg", "scallop mm", "gouge mm"):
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
            t.add_row(
                part, f"{name} ({sp})" if name == "region" and sp else name, f(r.get("path_length_mm")), f(tm), rel, f(r.get("b_travel_deg")), f(r.get("c_travel_deg")),
                f(sc, 3) + (" *" if over else ""), f(r.get("max_gouge_mm"), 4),
            )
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


def datasets_command(
    out: Path = typer.Argument(Path("datasets"), help="Folder to write the example STL files into."),
) -> None:
    """Write the example surfaces (the paper's four, a face relief and a closed solid) as STL."""
    import importlib.util
    import sys

    here = Path(__file__).resolve().parent.parent / "datasets" / "make_datasets.py"
    if not here.is_file():
        raise _fail("datasets/make_datasets.py is not available in this installation (run from a source checkout)")
    spec = importlib.util.spec_from_file_location("tpath_make_datasets", here)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["tpath_make_datasets"] = mod
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    written = mod.main(Path(out))
    if written:
        for w in written:
            typer.echo(str(w))


def register(app: typer.Typer) -> None:
    app.command("gcode")(gcode_command)
    app.command("compare")(compare_command)
    app.command("datasets")(datasets_command)
    try:
        from .cli_bench import bench_command

        app.command("bench", help="Time every stage against its established peer in the same run.")(bench_command)
    except ImportError:  # pragma: no cover
        pass
