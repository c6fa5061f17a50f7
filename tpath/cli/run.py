"""``tpath run DIR``: plan a catalogue of parts (the CLI face of :mod:`tpath.batch`).

Registered by :mod:`tpath.cli` as the ``run`` command. On a terminal it shows a rich progress
bar (done, failed, elapsed, remaining) on stderr, otherwise one plain line per
part; at the end a summary table on stdout. Exit status: 0 every part ok,
1 some failed, 2 usage errors (DIR missing, bad options or config, bad
scheduler address, OUT in use by another run), 130 interrupted.
"""

from __future__ import annotations

import logging
import math
import shlex
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from ..errors import TpathError
from .common import BenchOpt, ConfigOpt, DebugOpt, EpsOpt, RadiusOpt, ResOpt, ScallopOpt, VerboseOpt, config_from_options

_PART_LOGGER = "tpath.batch.parts"


class _NoPartLines(logging.Filter):
    """The progress display shows per-part lines; keep them off the console log."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.name != _PART_LOGGER


def _console_logging(verbose: int, quiet: bool, debug: bool, err: Console) -> tuple[logging.Handler, int, bool]:
    level = logging.WARNING
    if verbose == 1:
        level = logging.INFO
    elif verbose >= 2 or debug:
        level = logging.DEBUG
    if quiet:
        level = logging.ERROR
    if err.is_terminal:  # log records render above the live progress bar
        from rich.logging import RichHandler

        handler: logging.Handler = RichHandler(console=err, show_path=False, show_time=False)
    else:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    handler.setLevel(level)
    handler.addFilter(_NoPartLines())
    pkg = logging.getLogger("tpath")
    saved = (pkg.level, pkg.propagate)
    pkg.addHandler(handler)
    pkg.setLevel(min(level, logging.INFO))
    pkg.propagate = False
    return handler, *saved


def _fmt_s(s: float) -> str:
    if s is None or not math.isfinite(s):
        return "-"
    if s < 60:
        return f"{s:.2f} s"
    m, sec = divmod(s, 60)
    if m < 60:
        return f"{int(m)} min {sec:.0f} s"
    h, m = divmod(m, 60)
    return f"{int(h)} h {int(m)} min"


class _PlainProgress:
    """One line per part on stderr, for logs and pipes."""

    def __init__(self, err: Console):
        self.err = err

    def __call__(self, ev) -> None:
        if ev.kind == "start":
            self.err.print(f"tpath run: {ev.total} part(s) to plan, {ev.skipped} up to date", highlight=False)
        elif ev.kind == "part" and ev.record is not None:
            r = ev.record
            width = len(str(ev.total))
            tail = _fmt_s(r.timings.get("plan_s", r.elapsed_s)) if r.ok else r.error
            self.err.print(f"[{ev.done:>{width}}/{ev.total}] {r.status:<6} {r.source_path}  {tail}",
                           highlight=False, markup=False, soft_wrap=True)

    def close(self) -> None:
        pass


class _RichProgress:
    """A rich progress bar: done/total, failed, elapsed, remaining."""

    def __init__(self, err: Console):
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                   TimeRemainingColumn)

        self.progress = Progress(
            TextColumn("[bold]planning"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("[red]{task.fields[failed]} failed"),
            TextColumn("elapsed"),
            TimeElapsedColumn(),
            TextColumn("remaining"),
            TimeRemainingColumn(),
            TextColumn("{task.fields[last]}", style="dim"),
            console=err,
            transient=False,
        )
        self.task = None

    def __call__(self, ev) -> None:
        if ev.kind == "start":
            self.progress.start()
            if ev.skipped:
                self.progress.console.print(f"{ev.skipped} part(s) up to date, skipped", highlight=False)
            self.task = self.progress.add_task("plan", total=max(ev.total, 0), failed=0, last="")
        elif ev.kind == "part" and self.task is not None and ev.record is not None:
            r = ev.record
            if not r.ok:
                self.progress.console.print(f"[red]failed[/] {escape(r.source_path)}: {escape(r.error)}",
                                            highlight=False)
            self.progress.update(self.task, completed=ev.done, failed=ev.failed, last=r.source_path)
        elif ev.kind == "end":
            self.close()

    def close(self) -> None:
        self.progress.stop()


def summary_table(summary) -> list[Table]:
    """The end-of-run tables: totals and times, then one row per failure."""
    t = Table(title=f"tpath run: {summary.root} -> {summary.out}", show_header=True, title_justify="left")
    t.add_column("parts", justify="right")
    t.add_column("ok", justify="right", style="green")
    t.add_column("failed", justify="right", style="red")
    t.add_column("skipped", justify="right")
    t.add_column("planning (sum)", justify="right")
    t.add_column("wall", justify="right")
    t.add_column("parts/h", justify="right")
    t.add_column("slowest", justify="left")
    planned = [r for r in summary.records if not r.skipped]
    slow = sorted(planned, key=lambda r: -(r.elapsed_s if math.isfinite(r.elapsed_s) else -1.0))[:3]
    slowest = ", ".join(f"{r.source_path} {_fmt_s(r.elapsed_s)}" for r in slow) or "-"
    t.add_row(
        str(summary.n_parts), str(summary.n_ok), str(summary.n_failed), str(summary.n_skipped),
        _fmt_s(summary.timings.get("plan_s", 0.0)), _fmt_s(summary.elapsed_s),
        f"{summary.parts_per_hour:.0f}" if summary.n_planned else "-", slowest,
    )
    tables = [t]
    if summary.failures:
        f = Table(title="failed parts", title_justify="left", show_header=True)
        f.add_column("part")
        f.add_column("reason", overflow="fold")
        for r in summary.failures:
            f.add_row(r.source_path, r.error)
        tables.append(f)
    return tables


def run_command(
    dir: Annotated[Path, typer.Argument(help="Catalogue folder: every supported surface file below it is a part.",
                                        show_default=False, metavar="DIR")],
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Output folder (default: DIR.tpath beside DIR).")] = None,
    workers: Annotated[Optional[int], typer.Option("--workers", "-w", help="Local worker processes (default: the cores); 0 plans in this process.")] = None,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="Run on a Dask cluster instead: tcp://HOST:PORT (needs the dask extra: pip install tpath[dask]).")] = None,
    force: Annotated[bool, typer.Option("--force", help="Plan every part again, even up-to-date ones.")] = False,
    timeout: Annotated[Optional[float], typer.Option("--timeout", help="Per-part time limit, seconds; a part past it is recorded as failed.")] = None,
    gcode: Annotated[bool, typer.Option("--gcode", help="Also write OUT/gcode/<part_id>.ngc for every ok part.")] = False,
    config: ConfigOpt = None,
    arch: Annotated[str, typer.Option("--arch", envvar="TPATH_ARCH", help="Taichi backend of the workers: auto, cpu, cuda or vulkan.")] = "auto",
    radius: RadiusOpt = None,
    scallop: ScallopOpt = None,
    epsilon: EpsOpt = None,
    resolution: ResOpt = None,
    allow_overhang: Annotated[Optional[bool], typer.Option("--allow-overhang/--no-allow-overhang", help="Machine the visible top skin of non-projectable parts.")] = None,
    benchmarks: BenchOpt = None,
    verify: Annotated[Optional[bool], typer.Option("--verify/--no-verify", help="Scallop and gouge check [default on].")] = None,
    verbose: VerboseOpt = 0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress and no table; errors only.")] = False,
    debug: DebugOpt = False,
) -> None:
    """Plan every part below DIR into OUT: part files, catalogue.h5, run.log (and G-code)."""
    from ..batch import run_catalogue

    err = Console(stderr=True)
    outc = Console()
    handler, old_level, old_propagate = _console_logging(verbose, quiet, debug, err)
    reporter = None
    try:
        try:
            cfg = config_from_options(config, radius, scallop, epsilon, resolution, None, None, allow_overhang, benchmarks,
                                      verify)
            if quiet:
                reporter = None
            elif err.is_terminal:
                reporter = _RichProgress(err)
            else:
                reporter = _PlainProgress(err)
            summary = run_catalogue(
                dir, out, cfg, workers=workers, scheduler=scheduler, force=force, timeout_s=timeout,
                gcode=gcode, arch=arch, progress=reporter, command=_command_line(),
            )
        except TpathError as exc:
            if reporter is not None:
                reporter.close()
            if debug:
                raise
            typer.echo(f"tpath run: error: {' '.join(str(exc).split())}", err=True)
            raise typer.Exit(2) from None
        except OSError as exc:  # the output folder cannot be written (disk full, permissions)
            if reporter is not None:
                reporter.close()
            if debug:
                raise
            typer.echo(f"tpath run: error: {exc}", err=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            if reporter is not None:
                reporter.close()
            typer.echo("tpath run: interrupted; rerun to finish the remaining parts", err=True)
            raise typer.Exit(130) from None
        if summary.n_parts == 0:
            from ..surface import SUPPORTED_SUFFIXES

            typer.echo(f"tpath run: warning: {dir}: no surface files found (looked for {' '.join(SUPPORTED_SUFFIXES)})",
                       err=True)
        if quiet:
            for r in summary.failures:
                typer.echo(f"failed {r.source_path}: {r.error}", err=True)
        else:
            for table in summary_table(summary):
                outc.print(table)
        raise typer.Exit(summary.exit_code)
    finally:
        pkg = logging.getLogger("tpath")
        pkg.removeHandler(handler)
        pkg.setLevel(old_level)
        pkg.propagate = old_propagate


def _command_line() -> str:
    """The command as a person typed it, for provenance."""
    return shlex.join(["tpath", *sys.argv[1:]]) if sys.argv else "tpath run"
