"""Command line: a thin layer over the public API (SPEC 5).

One module per command (``plan``, ``run``, ``inspect``, ``compare``, ``gcode``,
``bench``, ``datasets``, ``report``, ``machine-config``), each defining a plain ``*_command`` function; the shared
options, config building and error handling live in :mod:`tpath.cli.common`. This
module makes the Typer app and registers the commands, in the order ``tpath --help``
lists them. Imports run one way only: here -> command modules -> ``common``.

Exit status: 0 success, 1 a part failed, 2 usage error. Errors are one line
on stderr; ``--debug`` shows the traceback. ``python -m tpath.cli`` runs it too.
"""

from __future__ import annotations

import typer

from .bench import bench_command
from .compare import compare_command
from .datasets import datasets_command
from .gcode import gcode_command
from .inspect import inspect_command
from .machine_config import machine_config_command
from .plan import plan_command
from .report import report_command
from .run import run_command

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="tpath: region-based five-axis finishing tool paths from a Z-map image (Xu & Li 2019).",
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts hold literal [brackets] ("[default 2]", "[machine]")
)

app.command("plan")(plan_command)
app.command("inspect")(inspect_command)
app.command("run", help="Plan every part below DIR into OUT (default DIR.tpath/).")(run_command)
app.command("gcode")(gcode_command)
app.command("compare")(compare_command)
app.command("datasets")(datasets_command)
app.command("machine-config")(machine_config_command)
app.command("bench", help="Time every stage against its established peer in the same run.")(bench_command)
app.command("report")(report_command)


def main() -> None:
    app()


__all__ = ["app", "main"]
