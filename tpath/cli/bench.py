"""``tpath bench``: time every stage against its established peer in one run (the CLI face of :mod:`tpath.bench`).

Registered by :mod:`tpath.cli` as the ``bench`` command. Prints the
arch, thread count and versions, then one row per case with tpath's time,
its JIT compile time, the peer's time, the ratio, the target and whether it
is met, and the exactness of both. Exit status 0 when every target with a
verdict is met, 1 when one is missed, 2 on bad options.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Optional

import typer

from ..errors import TpathError
from .common import DebugOpt, fail


def bench_command(
    quick: bool = typer.Option(False, "--quick", help="Small sizes only (about a minute)."),
    full: bool = typer.Option(False, "--full", help="Every size, 2M triangles at 4096² included (minutes)."),
    stage: Optional[list[str]] = typer.Option(
        None, "--stage", help="zmap, distance, inclination, contours, plan or catalogue (repeatable; default: all)."
    ),
    arch: str = typer.Option("cpu", "--arch", envvar="TPATH_ARCH", help="Taichi backend: auto, cpu, cuda or vulkan."),
    json_path: Optional[Path] = typer.Option(None, "--json", help="Also write the rows (and the environment) as JSON here."),
    repeats: Optional[int] = typer.Option(None, "--repeats", min=1, help="Timed repeats per case (default: by mode)."),
    parts: Optional[int] = typer.Option(None, "--parts", min=1, help="Parts in the catalogue run (default: 60; 4 with --quick)."),
    markdown: bool = typer.Option(False, "--markdown", help="Print a Markdown table instead of the rich one."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log each case as it finishes."),
    debug: DebugOpt = False,
) -> None:
    """Time every stage against its established peer in the same run; print times, ratios and exactness."""
    from rich.console import Console

    from .. import bench

    if quick and full:
        raise fail("--quick and --full exclude each other")
    if verbose:
        logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    err = Console(stderr=True)
    try:
        rows = bench.run_bench(
            quick=quick,
            full=full,
            stages=stage or None,
            arch=arch,
            repeats=repeats,
            catalogue_parts=parts,
            progress=lambda st: err.print(f"[dim]tpath bench: {st} ...[/]", highlight=False),
        )
    except TpathError as exc:
        if debug:
            raise
        raise fail(str(exc)) from None
    env = bench.environment()
    if markdown or not sys.stdout.isatty():
        typer.echo(bench.format_table(rows, env=env, markdown=markdown))
    else:
        out = Console()
        out.print(bench.rich_table(rows, env=env))
        plain = bench.format_table(rows, env=env).split("\n")
        for line in plain:
            if line.startswith("plan stages"):
                out.print(line, highlight=False)
    if json_path is not None:
        bench.write_json(json_path, rows, env=env)
        err.print(f"rows written to {json_path}", highlight=False)
    if any(r.met is False for r in rows):
        raise typer.Exit(1)
