"""Exceptions raised by tpath.

Every input problem raises a subclass of :class:`TpathError` whose one-line
message names the file or parameter, what was expected and what came.
"""

from __future__ import annotations


class TpathError(Exception):
    """Base class of every error tpath raises on purpose."""


class SurfaceError(TpathError, ValueError):
    """A surface file or array cannot be used (unreadable, empty, degenerate...)."""


class ProjectabilityError(SurfaceError):
    """The surface is not projectable onto the +Z image plane (paper Eq. 1)."""

    def __init__(self, message: str, *, overhang_area_fraction: float = float("nan")):
        super().__init__(message)
        self.overhang_area_fraction = overhang_area_fraction


class ConfigError(TpathError, ValueError):
    """A configuration value is missing, of the wrong type or out of range."""


class PlanningError(TpathError):
    """The planner could not produce a tool path for a valid surface."""


class LockError(TpathError):
    """Another tpath run holds the output folder."""
