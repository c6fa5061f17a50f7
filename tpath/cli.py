"""Command line: a thin layer over the public API (SPEC 5).

Exit status: 0 success, 1 a part failed, 2 usage error. Errors are one line
on stderr; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path
from typing import Optional

import typer

from .config import Config
from .errors import ConfigError, TpathError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="tpath: region-based five-axis finishing tool paths from a Z-map image (Xu & Li 2019).",
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts hold literal [brackets] ("[default 2]", "[machine]")
)

_STATE = {"debug": False}


def _setup_logging(verbose: int, quiet: bool) -> None:
    level = logging.WARNING
    if verbose == 1:
        level = logging.INFO
    elif verbose >= 2:
        level = logging.DEBUG
    if quiet:
        level = logging.ERROR
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr, force=True)


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print a one-line error on stderr and return the Exit to raise."""
    typer.echo(f"tpath: error: {message}", err=True)
    return typer.Exit(code)


def load_config(config: Optional[Path], overrides: dict[str, object]) -> Config:
    cfg = Config.from_toml(config) if config is not None else Config()
    given = {k: v for k, v in overrides.items() if v is not None}
    return cfg.replace(**given) if given else cfg


# Common options ------------------------------------------------------------------
ConfigOpt = typer.Option(None, "--config", "-c", help="TOML config file (sections tool, image, planner, machine, gcode, evaluation).")
ArchOpt = typer.Option("auto", "--arch", envvar="TPATH_ARCH", help="Taichi backend: auto, cpu, cuda or vulkan.")
RadiusOpt = typer.Option(None, "--radius", help="Ball-end radius R, mm [default 2].")
ScallopOpt = typer.Option(None, "--scallop", help="Scallop height h, mm [default 0.25].")
EpsOpt = typer.Option(None, "--epsilon", help="Inclination range per region, rad [default 0.4].")
ResOpt = typer.Option(None, "--resolution", help="Image resolution, px/mm [default 10].")
MarginOpt = typer.Option(None, "--margin", help="Image margin, mm [default 1].")
FeedOpt = typer.Option(None, "--feed", help="Nominal feed, mm/min [default 1000].")
OverhangOpt = typer.Option(None, "--allow-overhang/--no-allow-overhang", help="Machine the visible top skin of a non-projectable surface.")
BenchOpt = typer.Option(None, "--benchmarks/--no-benchmarks", help="Plan the iso-planar X and Y benchmarks too [default on].")
VerifyOpt = typer.Option(None, "--verify/--no-verify", help="Scallop and gouge check by sweeping the ball [default on].")
VerboseOpt = typer.Option(0, "--verbose", "-v", count=True, help="More log output (-vv for debug).")
QuietOpt = typer.Option(False, "--quiet", "-q", help="Errors only.")
DebugOpt = typer.Option(False, "--debug", help="Show tracebacks.")


def config_from_options(config, radius, scallop, epsilon, resolution, margin, feed, allow_overhang, benchmarks, verify) -> Config:
    return load_config(
        config,
        {
            "tool.radius_mm": radius,
            "tool.scallop_mm": scallop,
            "planner.epsilon_rad": epsilon,
            "image.resolution_px_per_mm": resolution,
            "image.margin_mm": margin,
            "machine.feed_mm_min": feed,
            "planner.allow_overhang": allow_overhang,
            "evaluation.benchmarks": benchmarks,
            "evaluation.verify": verify,
        },
    )


def _fmt(v) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "-"
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


@app.command()
def plan(
    file: Path = typer.Argument(..., help="Surface file: STL, OBJ, PLY, OFF, GLB/GLTF, 3MF, or a .npy/.tif/.png height map with a JSON sidecar."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Part file to write [default FILE with suffix .h5]."),
    gcode: Optional[Path] = typer.Option(None, "--gcode", help="Also write G-code for the B-C table (LinuxCNC dialect) here."),
    config: Optional[Path] = ConfigOpt,
    arch: str = ArchOpt,
    radius: Optional[float] = RadiusOpt,
    scallop: Optional[float] = ScallopOpt,
    epsilon: Optional[float] = EpsOpt,
    resolution: Optional[float] = ResOpt,
    margin: Optional[float] = MarginOpt,
    feed: Optional[float] = FeedOpt,
    allow_overhang: Optional[bool] = OverhangOpt,
    benchmarks: Optional[bool] = BenchOpt,
    verify: Optional[bool] = VerifyOpt,
    verbose: int = VerboseOpt,
    quiet: bool = QuietOpt,
    debug: bool = DebugOpt,
) -> None:
    """Plan one part and write its part file (HDF5, schema 1: see the README's "Output" section)."""
    _setup_logging(verbose, quiet)
    try:
        from . import runtime
        from .io import write_part
        from .pipeline import plan_file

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
            from .gcode import write_gcode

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
    except typer.Exit:
        raise
    except TpathError as exc:
        if debug:
            raise
        raise fail(str(exc), 1 if not isinstance(exc, ConfigError) else 2)


@app.command()
def inspect(
    path: Path = typer.Argument(..., help="A part file (.h5) or a catalogue (catalogue.h5 or its folder)."),
    debug: bool = DebugOpt,
) -> None:
    """Print a readable summary of a part file or a catalogue.

    Exit status 2 when PATH does not exist (a usage error), 1 when it exists
    but is not a readable tpath file (as ``tpath gcode`` and ``tpath plan``).
    """
    from .report import inspect_text

    if not path.exists():
        raise fail(f"{path}: no such file", 2)
    try:
        typer.echo(inspect_text(path))
    except TpathError as exc:
        if debug:
            raise
        raise fail(str(exc), 1)


def _register_optional() -> None:
    """Commands that live in their own modules."""
    try:
        from .cli_run import run_command

        app.command("run", help="Plan every part below DIR into OUT (default DIR.tpath/).")(run_command)
    except ImportError:  # pragma: no cover - during development only
        pass
    try:
        from .cli_extra import register

        register(app)
    except ImportError:  # pragma: no cover
        pass


_register_optional()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
