"""``tpath plan FILE``: plan one part and write its part file (and G-code)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import (BenchOpt, ConfigOpt, DebugOpt, EpsOpt, RadiusOpt, ResOpt, ScallopOpt, VerboseOpt,
                     config_from_options, fail, setup_logging, tpath_errors)


def _fmt(v) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "-"
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def plan_command(
    file: Annotated[Path, typer.Argument(help="Surface file: STL, OBJ, PLY, OFF, GLB/GLTF, 3MF, or a .npy/.tif/.png height map with a JSON sidecar.")],
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Part file to write [default FILE with suffix .h5].")] = None,
    gcode: Annotated[Optional[Path], typer.Option("--gcode", help="Also write G-code for the B-C table (LinuxCNC dialect) here.")] = None,
    config: ConfigOpt = None,
    arch: Annotated[str, typer.Option("--arch", envvar="TPATH_ARCH", help="Taichi backend: auto, cpu, cuda or vulkan.")] = "auto",
    radius: RadiusOpt = None,
    scallop: ScallopOpt = None,
    epsilon: EpsOpt = None,
    resolution: ResOpt = None,
    margin: Annotated[Optional[float], typer.Option("--margin", help="Image margin, mm [default 1].")] = None,
    feed: Annotated[Optional[float], typer.Option("--feed", help="Nominal feed, mm/min [default 1000].")] = None,
    allow_overhang: Annotated[Optional[bool], typer.Option("--allow-overhang/--no-allow-overhang", help="Machine the visible top skin of a non-projectable surface.")] = None,
    benchmarks: BenchOpt = None,
    verify: Annotated[Optional[bool], typer.Option("--verify/--no-verify", help="Scallop and gouge check by sweeping the ball [default on].")] = None,
    verbose: VerboseOpt = 0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Errors only.")] = False,
    debug: DebugOpt = False,
) -> None:
    """Plan one part and write its part file (HDF5, schema 1: see the README's "Output" section)."""
    setup_logging(verbose, quiet)
    with tpath_errors(debug):
        from .. import runtime
        from ..io import write_part
        from ..pipeline import plan_file

        cfg = config_from_options(config, radius, scallop, epsilon, resolution, margin, feed, allow_overhang, benchmarks, verify)
        if not file.exists():
            raise fail(f"{file}: no such file")
        if file.is_dir():
            raise fail(f"{file}: is a directory; use `tpath run {file}` for a catalogue")
        runtime.init(arch, freeze_gc=True)
        result = plan_file(file, cfg, root=file.parent)
        dest = out if out is not None else file.with_suffix(".h5")
        write_part(dest, result)
        if not result.ok:
            raise fail(f"{result.error} (recorded in {dest})", 1)
        if gcode is not None:
            from ..gcode import write_gcode

            write_gcode(gcode, result.toolpath, cfg, part_id=result.part_id)
        if not quiet:
            m = result.metrics
            sc = m["max_scallop_mm"]
            h = cfg.tool.scallop_mm
            scallop = "scallop not checked" if math.isnan(sc) else (
                f"max scallop {_fmt(sc)} mm ({'above' if sc > h else 'within'} h = {_fmt(h)} mm)"
            )
            typer.echo(
                f"{file.name}: ok, {m['n_regions']} regions, {m['n_curves']} curves, {m['n_points']} points, "
                f"cut path {m['path_length_mm']:.1f} mm, est. {m['est_time_s']:.1f} s, {scallop} -> {dest}"
            )
            # the part's warnings were logged by the planner (stderr), once
