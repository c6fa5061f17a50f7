"""What every command shares: the one-line error, logging set-up, the config options and
building a :class:`~tpath.config.Config` from them.

Imports nothing from the command modules (they import this), so the CLI package has
no import circle: ``__init__`` -> command modules -> ``common``.

Exit status across the CLI: 0 success, 1 a part failed (or a file is not a readable
tpath file), 2 usage error. Errors are one line on stderr; ``--debug`` shows the
traceback.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from pathlib import Path
from typing import Annotated, Iterator, Optional

import typer

from ..config import Config
from ..errors import ConfigError, TpathError


def fail(message: str, code: int = 2, prog: str = "tpath") -> typer.Exit:
    """Print ``<prog>: error: <message>`` on stderr and return the Exit to raise."""
    typer.echo(f"{prog}: error: {message}", err=True)
    return typer.Exit(code)


@contextlib.contextmanager
def tpath_errors(debug: bool, code: int = 1, config_code: int = 2) -> Iterator[None]:
    """Turn a :class:`TpathError` into the one-line error and exit ``code``
    (``config_code`` for a :class:`ConfigError`); with ``debug`` let it propagate."""
    try:
        yield
    except typer.Exit:
        raise
    except TpathError as exc:
        if debug:
            raise
        raise fail(str(exc), config_code if isinstance(exc, ConfigError) else code) from None


def setup_logging(verbose: int, quiet: bool) -> None:
    """Root logging on stderr: WARNING, INFO with -v, DEBUG with -vv, ERROR with --quiet."""
    level = logging.WARNING
    if verbose == 1:
        level = logging.INFO
    elif verbose >= 2:
        level = logging.DEBUG
    if quiet:
        level = logging.ERROR
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr, force=True)


def load_config(config: Optional[Path], overrides: dict[str, object]) -> Config:
    """The TOML file's config (defaults without one) with the given dotted keys replaced;
    ``None`` values are left out."""
    cfg = Config.from_toml(config) if config is not None else Config()
    given = {k: v for k, v in overrides.items() if v is not None}
    return cfg.replace(**given) if given else cfg


def config_from_options(config, radius, scallop, epsilon, resolution, margin, feed, allow_overhang, benchmarks, verify) -> Config:
    """The config of ``plan`` and ``run``: the TOML file, then the command-line overrides."""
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


# Options shared by several commands (same flag, same help) -----------------------------
ConfigOpt = Annotated[Optional[Path], typer.Option("--config", "-c", help="TOML config file (sections tool, image, planner, machine, gcode, evaluation).")]
RadiusOpt = Annotated[Optional[float], typer.Option("--radius", help="Ball-end radius R, mm [default 2].")]
ScallopOpt = Annotated[Optional[float], typer.Option("--scallop", help="Scallop height h, mm [default 0.25].")]
EpsOpt = Annotated[Optional[float], typer.Option("--epsilon", help="Inclination range per region, rad [default 0.4].")]
ResOpt = Annotated[Optional[float], typer.Option("--resolution", help="Image resolution, px/mm [default 10].")]
BenchOpt = Annotated[Optional[bool], typer.Option("--benchmarks/--no-benchmarks", help="Plan the iso-planar X and Y benchmarks too [default on].")]
VerboseOpt = Annotated[int, typer.Option("--verbose", "-v", count=True, help="More log output (-vv for debug).")]
DebugOpt = Annotated[bool, typer.Option("--debug", help="Show tracebacks.")]
