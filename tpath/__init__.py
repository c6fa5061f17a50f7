"""tpath: region-based five-axis finishing tool paths from a Z-map image.

The method of Xu & Li (2019), "Region based five-axis tool path generation
for freeform surface machining via image representation", on Taichi kernels.

Public API::

    import tpath
    surface = tpath.load("part.stl")            # or tpath.Surface.from_function(...)
    result = tpath.plan(surface, tpath.Config())
    tpath.write_part("part.h5", result)
"""

from __future__ import annotations

import os as _os

# In a source tree (not installed, e.g. `python -m pytest` from the repo root)
# the kernels live in ../kernels; make them importable as tpath.kernels there
# too. An installed tpath has them at tpath/kernels (pyproject package-dir).
_root = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if not _os.path.isdir(_os.path.join(_os.path.dirname(__file__), "kernels")) and _os.path.isfile(
    _os.path.join(_root, "kernels", "raster.py")
):
    __path__.append(_root)  # type: ignore[name-defined]  # noqa: F821

from . import runtime as _runtime  # noqa: F401  (sets Taichi's environment first)
from .config import Config
from .errors import ConfigError, PlanningError, ProjectabilityError, SurfaceError, TpathError
from .result import PartResult
from .surface import Surface, load
from .toolpath import Toolpath
from .zmap import ZMap, zmap


def distance_field(seeds, *, method: str = "auto"):
    """Euclidean distance (px) from every pixel to the nearest True pixel of a boolean image.

    See :func:`tpath.distance.distance_field`.
    """
    from .distance import distance_field as _df

    return _df(seeds, method=method)


def plan(surface, config=None):
    """Plan one part (SPEC 2): see :func:`tpath.pipeline.plan`."""
    from .pipeline import plan as _plan

    return _plan(surface, config)


def write_part(path, result):
    """Write a part file (HDF5, SPEC 6) atomically."""
    from .io import write_part as _w

    return _w(path, result)


def read_part(path):
    """Read a part file back into a :class:`PartResult`."""
    from .io import read_part as _r

    return _r(path)


def init(arch: str | None = None, *, threads: int | None = None) -> str:
    """Initialise Taichi (once per process); returns the arch in use."""
    return _runtime.init(arch, threads=threads)


__all__ = [
    "Config",
    "ConfigError",
    "PartResult",
    "PlanningError",
    "ProjectabilityError",
    "Surface",
    "SurfaceError",
    "Toolpath",
    "TpathError",
    "ZMap",
    "distance_field",
    "init",
    "load",
    "plan",
    "read_part",
    "write_part",
    "zmap",
]
