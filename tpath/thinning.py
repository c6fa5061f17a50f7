"""Thinning of finished tool paths: every path to the same chordal and tool-axis tolerances.

A tool path's feed runs (maximal stretches of consecutive CUT moves, or of
LINK moves, with the point each starts from) are polylines of contact points ``cc`` (mm) and
machine angles B, C (rad, C continuous). A point inside a run is dropped
when it lies within ``planner.chordal_tolerance_mm`` of the chord between
the kept points around it *and* its tool axis lies within
``planner.axis_tolerance_rad`` of the axis the controller passes through
there (it interpolates B and C linearly between the kept blocks); the
greedy walk is :mod:`tpath.kernels.thinning`. Points that are not inside a
run (rapids, the ends of every run and of every curve, where a link meets
a cut) are kept, so retracts and plunges stay as planned; a feed link's
drop-cutter samples are thinned as a cut is.

The iso-planar benchmarks sample every pixel of a pass, the region path's
curves are already thinned to the chordal tolerance; thinning both here
gives programs whose point count follows their geometry alone.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from . import runtime
from .errors import PlanningError
from .toolpath import RAPID, Toolpath

log = logging.getLogger(__name__)


def cut_runs(toolpath: Toolpath) -> tuple[np.ndarray, np.ndarray]:
    """(start, count) int64 arrays of the runs thinning may shorten.

    A point is inside a run when the moves into it and out of it are both
    CUT or both LINK (feed moves of one kind) and no curve of
    ``toolpath.curves`` starts or ends there; a run goes
    from one point that is not inside to the next, both included, and has
    at least one point inside.
    """
    n = toolpath.n_points
    move = np.asarray(toolpath.move)
    inside = np.zeros(n, dtype=bool)
    if n >= 3:
        inside[1:-1] = (move[1:-1] == move[2:]) & (move[1:-1] != RAPID)
    cv = np.asarray(toolpath.curves)
    if cv.size:
        s = cv["start"].astype(np.int64)
        e = s + cv["count"].astype(np.int64) - 1
        ends = np.concatenate((s, e))
        ends = ends[(ends >= 0) & (ends < n)]
        inside[ends] = False
    fixed = np.flatnonzero(~inside)
    if fixed.size < 2:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    gap = np.diff(fixed)
    sel = gap > 1
    return fixed[:-1][sel].astype(np.int64), (gap[sel] + 1).astype(np.int64)


def thin_mask(toolpath: Toolpath, *, chordal_tolerance_mm: float, axis_tolerance_rad: float) -> np.ndarray:
    """(N,) bool: the points :func:`thin_toolpath` keeps."""
    from .kernels import thinning

    if not (math.isfinite(chordal_tolerance_mm) and chordal_tolerance_mm >= 0):
        raise PlanningError(f"chordal_tolerance_mm: expected >= 0, got {chordal_tolerance_mm!r}")
    if not (math.isfinite(axis_tolerance_rad) and 0 <= axis_tolerance_rad < math.pi):
        raise PlanningError(f"axis_tolerance_rad: expected 0 <= value < pi, got {axis_tolerance_rad!r}")
    n = toolpath.n_points
    keep = np.ones(n, dtype=bool)
    start, count = cut_runs(toolpath)
    if start.size == 0:
        return keep
    in_run = np.zeros(n + 1, dtype=np.int64)
    np.add.at(in_run, start + 1, 1)
    np.add.at(in_run, start + count - 1, -1)
    interior = np.cumsum(in_run)[:n] > 0
    pts = np.ascontiguousarray(toolpath.cc, dtype=np.float64)
    bc = np.ascontiguousarray(np.radians(np.asarray(toolpath.machine, dtype=np.float64)[:, 3:5]))
    out = np.zeros(n, dtype=np.int32)
    runtime.ensure_init()
    thinning.thin_runs(pts, bc, start, count, float(chordal_tolerance_mm) ** 2, math.cos(axis_tolerance_rad), out)
    keep[interior] = out[interior] != 0
    return keep


def subset(toolpath: Toolpath, keep: np.ndarray) -> Toolpath:
    """The tool path of the points where ``keep`` (N,) bool; the curve table re-indexed.

    Every curve's first and last points must be kept.
    """
    keep = np.asarray(keep, dtype=bool)
    n = toolpath.n_points
    if keep.all():
        return toolpath
    fields = {}
    for f in dataclasses.fields(toolpath):
        v = getattr(toolpath, f.name)
        if f.name != "curves" and isinstance(v, np.ndarray) and v.shape[:1] == (n,):
            v = np.ascontiguousarray(v[keep])
        fields[f.name] = v
    cv = np.array(toolpath.curves, copy=True)
    if cv.size:
        new_index = np.cumsum(keep) - 1
        s = cv["start"].astype(np.int64)
        e = s + cv["count"].astype(np.int64) - 1
        if not (keep[s].all() and keep[e].all()):
            raise PlanningError("thinning dropped the end of a curve")
        cv["start"] = new_index[s]
        cv["count"] = new_index[e] - new_index[s] + 1
    fields["curves"] = cv
    return type(toolpath)(**fields)


def thin_toolpath(toolpath: Toolpath, *, chordal_tolerance_mm: float, axis_tolerance_rad: float) -> Toolpath:
    """``toolpath`` with the points inside its cutting runs thinned (see the module docstring)."""
    keep = thin_mask(toolpath, chordal_tolerance_mm=chordal_tolerance_mm, axis_tolerance_rad=axis_tolerance_rad)
    out = subset(toolpath, keep)
    log.debug("thinned %d -> %d points", toolpath.n_points, out.n_points)
    return out


def thin_for(toolpath: Toolpath, config) -> Toolpath:
    """:func:`thin_toolpath` with ``config.planner``'s tolerances."""
    p = config.planner
    return thin_toolpath(toolpath, chordal_tolerance_mm=p.chordal_tolerance_mm, axis_tolerance_rad=p.axis_tolerance_rad)
