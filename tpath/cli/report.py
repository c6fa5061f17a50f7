"""``tpath report OUT``: the static HTML QA report of a run folder (the CLI face of :mod:`tpath.qa_report`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import DebugOpt, VerboseOpt, fail, setup_logging, tpath_errors, write_report_for


def report_command(
    out: Annotated[Path, typer.Argument(help="Output folder of `tpath run` (holding parts/ and catalogue.h5).",
                                        show_default=False, metavar="OUT")],
    dest: Annotated[Optional[Path], typer.Option("--out", "-o", help="Report folder (default: OUT/report); open its index.html.")] = None,
    force: Annotated[bool, typer.Option("--force", help="Draw every part again, even unchanged ones.")] = False,
    arch: Annotated[str, typer.Option("--arch", envvar="TPATH_ARCH", help="Taichi backend of the time model: auto, cpu, cuda or vulkan.")] = "cpu",
    verbose: VerboseOpt = 0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Errors only.")] = False,
    debug: DebugOpt = False,
) -> None:
    """Write a static HTML QA report of a run folder: a catalogue page and one page per part.

    The pages open from file:// with no network. A part whose part file did not change
    since the last report is not drawn again. Exit status 0 written, 1 no part files
    in OUT, 2 OUT missing.
    """
    setup_logging(verbose, quiet)
    if not out.is_dir():
        raise fail(f"{out}: no such folder (expected the output folder of `tpath run`)")
    with tpath_errors(debug):
        write_report_for(out, dest, force=force, arch=arch, quiet=quiet)
