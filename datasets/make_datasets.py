"""Make tpath's example surfaces (binary STL) in this folder.

Run from the repository root::

    python datasets/make_datasets.py [DIR]

A thin wrapper over :mod:`tpath.example_surfaces` (where the builders live, so that
``tpath datasets`` works from an installed package too); it re-exports the builders
and height functions (``DATASETS``, ``convex_z``, ...).
"""

from __future__ import annotations

import sys
from pathlib import Path

from tpath.example_surfaces import *  # noqa: F401,F403 - the builders, for scripts that import this file
from tpath.example_surfaces import write_datasets

HERE = Path(__file__).resolve().parent


def main(out_dir: Path = HERE) -> list[Path]:
    """Write every dataset as ``<name>.stl`` into out_dir; print a line each."""
    written = write_datasets(Path(out_dir))
    for _, line in written:
        print(line)
    return [p for p, _ in written]


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE)
