"""``tpath datasets [OUT]``: write the example surfaces as STL (from :mod:`tpath.example_surfaces`,
so it works from an installed package as well as from a source checkout)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def datasets_command(
    out: Annotated[Path, typer.Argument(help="Folder to write the example STL files into.")] = Path("datasets"),
) -> None:
    """Write the example surfaces (the paper's four, a face relief and a closed solid) as STL."""
    from ..example_surfaces import write_datasets

    written = write_datasets(Path(out))
    for _, line in written:
        typer.echo(line)
    for path, _ in written:
        typer.echo(str(path))
