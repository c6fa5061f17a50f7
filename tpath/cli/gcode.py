"""``tpath gcode PART``: post-process a part file's tool path into G-code."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import DebugOpt, fail, tpath_errors


def gcode_command(
    part: Annotated[Path, typer.Argument(help="A part file written by `tpath plan` or `tpath run`.")],
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="G-code file [default PART with suffix .ngc].")] = None,
    path: Annotated[str, typer.Option("--path", help="Which path: region, isoplanar_x or isoplanar_y.")] = "region",
    debug: DebugOpt = False,
) -> None:
    """Post-process a part file's tool path into G-code for the B-C table (LinuxCNC / ISO)."""
    from ..config import Config
    from ..gcode import write_gcode
    from ..io import read_part

    if not part.exists():
        raise fail(f"{part}: no such file")
    with tpath_errors(debug, config_code=1):
        r = read_part(part)
        if not r.ok:
            raise fail(f"{part}: the part failed ({r.error}); nothing to post-process", 1)
        cfg = Config.from_json(r.provenance.get("config_json", "{}"))
        if path == "region":
            tp = r.toolpath
        elif path in r.benchmarks:
            tp = r.benchmarks[path].toolpath
        else:
            raise fail(f"--path: expected region, {', '.join(r.benchmarks) or 'no benchmarks stored'}; got {path!r}")
        dest = out or part.with_suffix(".ngc" if path == "region" else f".{path}.ngc")
        write_gcode(dest, tp, cfg, part_id=r.part_id)
        typer.echo(f"{dest}: {tp.n_points} points")
