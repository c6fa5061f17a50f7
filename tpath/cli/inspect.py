"""``tpath inspect PATH``: a readable summary of a part file or a catalogue."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import DebugOpt, fail, tpath_errors


def inspect_command(
    path: Annotated[Path, typer.Argument(help="A part file (.h5) or a catalogue (catalogue.h5 or its folder).")],
    debug: DebugOpt = False,
) -> None:
    """Print a readable summary of a part file or a catalogue.

    Exit status 2 when PATH does not exist (a usage error), 1 when it exists
    but is not a readable tpath file (as ``tpath gcode`` and ``tpath plan``).
    """
    from ..report import inspect_text

    if not path.exists():
        raise fail(f"{path}: no such file", 2)
    with tpath_errors(debug, config_code=1):
        typer.echo(inspect_text(path))
