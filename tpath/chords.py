"""No gouge between path points: refine the chords of a tool path that cut into the Z-map.

The drop-cutter (``tpath.gouge.lift_gouges``) keeps every ball of the path on
or above the surface, but the straight move from one ball centre to the next
can still dip into it where the surface bends up between them (a valley
crossed, a ridge's far side, a chord over a convex bend). Every cutting or
linking move of a path is sampled every ``spacing_px`` pixels (3D distance;
a quarter pixel: beside a steep wall, where the wall meets the ball near its
equator, the ball's height there changes fast between samples, and half a
pixel missed gouges of 0.01 mm on a range scan's rims) and each sample's ball
is dropped onto the Z-map with the same kernel (``kernels.dropcutter.chord_drop``); where
the sample's ball centre lies more than ``tol_mm`` below its drop height the
move gouges (``refine_chords`` uses half of ``planner.gouge_tolerance_mm``, so
that the ball sweep's samples, which fall between these, stay within it). Each gouging move gets one new point, at its deepest sample,
lifted to that sample's drop height (it touches the surface there; its
contact point and normal are the touching pixel's, as the drop-cutter's), and
the two new moves are checked in the next round, until no move gouges or
``rounds`` are spent. All moves of a round at once.

Inserted points take their move kind, region and curve from the point they
precede; B and C are interpolated linearly along the move (C is unwrapped)
and their tool axis follows from them.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .config import Config
from .machine import tool_axis
from .toolpath import CUT, LINK, Toolpath
from .zmap import ZMap

log = logging.getLogger(__name__)


@dataclass
class ChordCheck:
    """The deepest sample of each checked move: seg (K,) int64 index of the move's end point,
    depth (K,) float64 mm (> tol_mm), t (K,) float64 fraction along the move, cc and normal (K, 3) of the
    lifted sample."""

    seg: np.ndarray
    depth: np.ndarray
    t: np.ndarray
    cc: np.ndarray
    normal: np.ndarray


def chord_gouges(zm: ZMap, center: np.ndarray, seg: np.ndarray, *, radius_mm: float, tol_mm: float,
                 spacing_px: float = 0.25, normal: np.ndarray | None = None) -> ChordCheck:
    """The moves among ``seg`` (indices of their end points, center[seg - 1] -> center[seg]) whose swept
    ball enters the Z-map by more than ``tol_mm``, each with its deepest sample.

    center : (N, 3) float64 mm ball centres. Samples lie strictly inside each
    move, at most ``spacing_px / zm.resolution`` mm apart (3D distance, as the
    ball sweep's: the drop height may jump at a cliff in the Z-map, and a
    steep move beside one must be sampled along its length, not its plan).
    normal : (N, 3) unit normals at the points (the balls' contact normals), or None; a sample's ball is
    dropped with the normal interpolated between its move's ends as the drop-cutter's hint (its
    tangent-plane test then skips the tiles far below; the result is the same with any hint).
    """
    from . import runtime
    from .gouge import centre_tables, drop_args
    from .kernels import dropcutter

    seg = np.asarray(seg, dtype=np.int64)
    a, b = center[seg - 1], center[seg]
    d = b - a
    length = np.linalg.norm(d, axis=1)  # 3D, as the ball sweep samples: a steep move past a cliff gets its samples
    n = np.maximum(np.ceil(length * zm.resolution / spacing_px).astype(np.int64) - 1, 0)
    empty = ChordCheck(np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
    if not n.any():
        return empty
    if normal is None:
        na = nb = np.ascontiguousarray(np.tile([0.0, 0.0, 1.0], (seg.size, 1)))
    else:
        na, nb = np.ascontiguousarray(normal[seg - 1], dtype=np.float64), np.ascontiguousarray(normal[seg], dtype=np.float64)
    runtime.ensure_init()
    grid, lanes = drop_args(zm)
    z, h, w, bmax, qmax, smax, qplane, bplane, splane, block = grid
    xs, ys = centre_tables(zm)
    out = np.empty((seg.size, 3))
    pix = np.empty((seg.size, 2), dtype=np.int32)
    args = (h, w, bmax, qmax, smax, qplane, bplane, splane, block, zm.origin_mm[0], zm.origin_mm[1], zm.resolution,
            float(radius_mm), out, pix, xs, ys)
    a, d = np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(d, dtype=np.float64)
    if lanes:
        with runtime.kernel_settings(lanes=True):
            dropcutter.chord_drop_lanes(a, d, na, nb, n, float(tol_mm), z, z, *args)
    else:
        with runtime.kernel_settings():
            dropcutter.chord_drop(a, d, na, nb, n, float(tol_mm), z, *args)
    hit = np.flatnonzero(out[:, 0] > tol_mm)
    if hit.size == 0:
        return empty
    # each hit move's deepest sample: its lifted ball's contact and normal as tpath.gouge.lift_gouges makes them
    t = out[hit, 1]
    c = a[hit] + t[:, None] * d[hit]
    new_c = c.copy()
    new_c[:, 2] = out[hit, 2]
    px, py = zm.xy_of(pix[hit, 0], pix[hit, 1])
    touch = np.stack([px, py, zm.z[pix[hit, 0], pix[hit, 1]].astype(np.float64)], 1)
    nrm = (new_c - touch) / radius_mm
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return ChordCheck(seg=seg[hit], depth=out[hit, 0], t=t, cc=new_c - radius_mm * nrm, normal=nrm)


def refine_chords(zm: ZMap, tp: Toolpath, config: Config, *, rounds: int = 12, spacing_px: float = 0.25) -> Toolpath:
    """``tp`` with points inserted where its moves gouge (see the module docstring); ``tp`` itself when none does.

    The result carries ``n_refined`` (points inserted) and ``chord_gouge_mm``
    (the deepest gouge left on the last round's moves, 0 when none exceeds
    half of ``config.planner.gouge_tolerance_mm``).
    """
    R = config.tool.radius_mm
    tol = 0.5 * config.planner.gouge_tolerance_mm
    tp.n_refined = 0
    tp.chord_gouge_mm = 0.0
    if tp.n_points < 2:
        return tp
    cc, nrm = tp.cc, tp.normal
    b, c = tp.b_rad, tp.c_rad
    move, region, curve = tp.move, tp.region_id, tp.curve_id
    axis = tp.axis
    pos = np.arange(tp.n_points, dtype=np.int64)  # where each original point is now
    swept = np.zeros(tp.n_points, dtype=bool)
    swept[1:] = (move[1:] == CUT) | (move[1:] == LINK)
    todo = np.flatnonzero(swept)
    inserted = 0
    left = 0.0
    for r in range(rounds):
        if todo.size == 0:
            break
        chk = chord_gouges(zm, cc + R * nrm, todo, radius_mm=R, tol_mm=tol, spacing_px=spacing_px, normal=nrm)
        if chk.seg.size == 0:
            left = 0.0
            break
        left = float(chk.depth.max())
        if r == rounds - 1:
            break
        at = chk.seg  # insert before these points
        t = chk.t
        nb = b[at - 1] + t * (b[at] - b[at - 1])
        nc = c[at - 1] + t * (c[at] - c[at - 1])
        cc = np.insert(cc, at, chk.cc, axis=0)
        nrm = np.insert(nrm, at, chk.normal, axis=0)
        axis = np.insert(axis, at, tool_axis(nb, nc), axis=0)
        b = np.insert(b, at, nb)
        c = np.insert(c, at, nc)
        move = np.insert(move, at, move[at])
        region = np.insert(region, at, region[at])
        curve = np.insert(curve, at, curve[at])
        shift = np.searchsorted(at, pos, side="right")
        pos = pos + shift
        new = at + np.arange(at.size)  # the inserted points' indices
        todo = np.unique(np.r_[new, new + 1])  # the two moves beside each new point
        inserted += int(at.size)
    tp.chord_gouge_mm = left
    if inserted == 0:
        return tp
    curves = tp.curves.copy()
    if curves.size:
        st = curves["start"].astype(np.int64)
        last = st + curves["count"].astype(np.int64) - 1
        curves["start"] = pos[st]
        curves["count"] = pos[last] - pos[st] + 1
    out = Toolpath.build(cc=cc, normal=nrm, axis=axis, move=move, radius_mm=R, machine=config.machine,
                         b_rad=b, c_rad=c, region_id=region, curve_id=curve, curves=curves)
    out.n_lifted = tp.n_lifted
    out.n_refined = inserted
    out.chord_gouge_mm = left
    log.info("chords: %d points inserted, deepest gouge left %.5f mm", inserted, left)
    return out


def thin_and_refine(zm: ZMap, tp: Toolpath, config: Config) -> Toolpath:
    """A linked path as it is written: thinned to the planner's chordal and tool-axis tolerances
    (:func:`tpath.thinning.thin_for`), then its chords refined so that no move between two kept
    points gouges (:func:`refine_chords`). Thinning after the refinement could drop the lifted
    points again, so the order is fixed here, for the region path and the benchmarks alike."""
    from .thinning import thin_for

    return refine_chords(zm, thin_for(tp, config), config)
