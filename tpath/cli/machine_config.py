"""``tpath machine-config``: the LinuxCNC configuration of the configured machine."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import fail


def machine_config_command(
    out: Annotated[Path, typer.Argument(help="Folder to write tpath_machine.ini, .hal and .tbl into.")] = Path(
        "tpath-linuxcnc"),
    config: Annotated[Optional[Path], typer.Option(
        "--config", "-c", help="TOML whose [machine] section gives the axis limits (defaults without one).")] = None,
    display: Annotated[str, typer.Option("--display", help="The INI's [DISPLAY] DISPLAY program.")] = "axis",
) -> None:
    """Write a LinuxCNC INI (with its HAL file and tool table) for the machine tpath plans for.

    Axes X Y Z B C as joints 0..4 (identity kinematics, as tpath's G-code addresses them), each axis' velocity
    and acceleration from [machine], the traverse rate from rapid_mm_min, a 1 ms servo period and simulated
    joints; run it with `linuxcnc OUT/tpath_machine.ini`.
    """
    from ..config import Config
    from ..errors import TpathError
    from ..linuxcnc import machine_hal, machine_ini

    try:
        cfg = Config.from_toml(config) if config is not None else Config()
    except TpathError as exc:
        raise fail(str(exc))
    try:
        out.mkdir(parents=True, exist_ok=True)
        ini = out / "tpath_machine.ini"
        ini.write_text(machine_ini(cfg.machine, display=display))
        (out / "tpath_machine.hal").write_text(machine_hal())
        (out / "tpath_machine.tbl").write_text("T1 P1 Z0 D6 ;tpath ball end\n")
    except OSError as exc:
        raise fail(f"{out}: cannot write ({exc.strerror or exc})", 1)
    typer.echo(f"{ini}: LinuxCNC machine for tpath's G-code (run: linuxcnc {ini})")
