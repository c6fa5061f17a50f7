"""No gouge between path points: refine the chords of a tool path that cut into the Z-map.

The drop-cutter (``tpath.gouge.lift_gouges``) keeps every ball of the path on
or above the surface, but the straight move from one ball centre to the next
can still dip into it where the surface bends up between them (a valley
crossed, a ridge's far side, a chord over a convex bend). Every cutting or
linking move of a path is sampled (3D distance) every half pixel, or every
eighth of a pixel where a surface steeper than 60 degrees or the mask's edge
lies within a ball of it (a wall meets the ball near its equator, where the
ball's height over a pixel changes fast between samples: half a pixel missed
gouges of 0.01 mm on a range scan's rims), and each sample's ball is dropped
onto the Z-map with the same kernel (``kernels.dropcutter.chord_drop``); where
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
import math
from dataclasses import dataclass

import numpy as np

from .arrays import run_offsets
from .config import Config
from .machine import tool_axis
from .toolpath import CUT, LINK, Toolpath
from .zmap import ZMap, kept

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


#: slope (rad) below which every surface pixel within a ball of a move must lie for its coarse samples
STEEP_RAD = math.radians(60.0)
STEEP_BLOCK = 8  # pixels per side of the blocks the steep test is kept on


def steep_blocks(zm: ZMap, radius_mm: float) -> np.ndarray:
    """(BH, BW) bool on STEEP_BLOCK-pixel blocks: True where a ball centred over the block may meet a pixel
    steeper than STEEP_RAD or the mask's or the image's edge (the central-difference slope; an edge's NaN counts),
    i.e. the steep blocks dilated by the ball's radius and a block. Made once per Z-map (``tpath.zmap.kept``)."""
    return kept(zm, "steep_blocks", lambda: _make_steep_blocks(zm, radius_mm), key=float(radius_mm))


def _make_steep_blocks(zm: ZMap, radius_mm: float) -> np.ndarray:
    from scipy import ndimage

    z = np.where(np.asarray(zm.mask, dtype=bool), np.asarray(zm.z, dtype=np.float64), np.nan)
    h, w = z.shape
    if h < 2 or w < 2:
        steep = np.ones((h, w), dtype=bool)
    else:
        gy, gx = np.gradient(z, 1.0 / float(zm.resolution))
        steep = ~(gx * gx + gy * gy <= math.tan(STEEP_RAD) ** 2)  # NaN (an edge, no surface) is steep
        steep[0, :] = steep[-1, :] = steep[:, 0] = steep[:, -1] = True  # the image's edge is the surface's too
    b = STEEP_BLOCK
    bh, bw = -(-h // b), -(-w // b)
    pad = np.ones((bh * b, bw * b), dtype=bool)
    pad[:h, :w] = steep
    blk = pad.reshape(bh, b, bw, b).any(axis=(1, 3))
    k = int(math.ceil(float(radius_mm) * float(zm.resolution) / b)) + 1
    return ndimage.binary_dilation(blk, structure=np.ones((2 * k + 1, 2 * k + 1), dtype=bool))


def move_spacing(zm: ZMap, a: np.ndarray, b: np.ndarray, radius_mm: float, coarse_px: float,
                 fine_px: float) -> np.ndarray:
    """(M,) sample spacing (px) of the moves a -> b ((M, 3) mm centres): ``coarse_px`` where every block the
    move passes over is clear of steep pixels within a ball (:func:`steep_blocks`), else ``fine_px``."""
    blk = steep_blocks(zm, radius_mm)
    res = float(zm.resolution)
    m = np.ceil(np.hypot(*(b - a)[:, :2].T) * res / STEEP_BLOCK).astype(np.int64) + 1  # probes <= a block apart
    owner = np.repeat(np.arange(a.shape[0]), m)
    t = run_offsets(m) / np.maximum(m[owner] - 1, 1)
    p = a[owner, :2] + t[:, None] * (b - a)[owner, :2]
    col = np.floor(((p[:, 0] - zm.origin_mm[0]) * res) / STEEP_BLOCK).astype(np.int64)
    row = np.floor(((p[:, 1] - zm.origin_mm[1]) * res) / STEEP_BLOCK).astype(np.int64)
    inside = (row >= 0) & (row < blk.shape[0]) & (col >= 0) & (col < blk.shape[1])
    hit = np.ones(p.shape[0], dtype=bool)
    hit[inside] = blk[row[inside], col[inside]]
    steep = np.zeros(a.shape[0], dtype=bool)
    np.logical_or.at(steep, owner, hit)
    return np.where(steep, fine_px, coarse_px)


class _ChordCache:
    """The chord kernel's result (depth, t, centre z; pixel) of every move checked on a Z-map, by the bits of
    its two end centres (the result depends on nothing else for one radius, tolerance and spacing): the
    scallop loop links the path again each round, and most of its moves come back unchanged. Kept on the
    ZMap, tied to its ``z`` and ``mask`` arrays."""

    def __init__(self) -> None:
        self.hash = np.zeros(0, dtype=np.uint64)
        self.key = np.zeros((0, 6), dtype=np.float64)
        self.out = np.zeros((0, 3))
        self.pix = np.zeros((0, 2), dtype=np.int32)

    @staticmethod
    def of(zm: ZMap, params: tuple) -> "_ChordCache":
        return kept(zm, "chord_cache", _ChordCache, key=params)

    @staticmethod
    def _keys(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = np.ascontiguousarray(np.concatenate([a, b], axis=1), dtype=np.float64)
        v = key.view(np.uint64)
        hsh = v[:, 0].copy()
        for k in range(1, 6):
            hsh = (hsh * np.uint64(0x100000001B3)) ^ v[:, k]
        return key, hsh

    def lookup(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(out (M, 3), pix (M, 2), todo): the known moves' results filled in, the indices of the others."""
        key, hsh = self._keys(a, b)
        m = a.shape[0]
        out = np.empty((m, 3))
        pix = np.empty((m, 2), dtype=np.int32)
        found = np.zeros(m, dtype=bool)
        if self.hash.size:
            at = np.minimum(np.searchsorted(self.hash, hsh), self.hash.size - 1)
            found = (self.hash[at] == hsh) & np.all(self.key[at].view(np.uint64) == key.view(np.uint64), axis=1)
            out[found], pix[found] = self.out[at[found]], self.pix[at[found]]
        return out, pix, np.flatnonzero(~found)

    def add(self, a: np.ndarray, b: np.ndarray, out: np.ndarray, pix: np.ndarray) -> None:
        key, hsh = self._keys(a, b)
        hsh = np.concatenate([self.hash, hsh])
        order = np.argsort(hsh, kind="stable")
        self.hash = hsh[order]
        self.key = np.concatenate([self.key, key])[order]
        self.out = np.concatenate([self.out, out])[order]
        self.pix = np.concatenate([self.pix, pix])[order]


def chord_gouges(zm: ZMap, center: np.ndarray, seg: np.ndarray, *, radius_mm: float, tol_mm: float,
                 spacing_px: float | None = None, normal: np.ndarray | None = None, coarse_px: float = 0.5,
                 fine_px: float = 0.125) -> ChordCheck:
    """The moves among ``seg`` (indices of their end points, center[seg - 1] -> center[seg]) whose swept
    ball enters the Z-map by more than ``tol_mm``, each with its deepest sample.

    center : (N, 3) float64 mm ball centres. Samples lie strictly inside each
    move, at most ``spacing_px / zm.resolution`` mm apart (3D distance, as the
    ball sweep's: the drop height may jump at a cliff in the Z-map, and a
    steep move beside one must be sampled along its length, not its plan).
    Without ``spacing_px`` each move takes its own (:func:`move_spacing`):
    ``coarse_px`` where no surface pixel within a ball of it is steeper than
    STEEP_RAD (the ball meets such a surface below 60 degrees from its
    bottom, where a pixel's depth changes slowly between samples: half a
    pixel leaves at most about 1e-3 mm between them), ``fine_px`` beside
    steeper slopes and the mask's edges (a wall meets the ball near its
    equator, where the depth changes fast between samples).
    normal : (N, 3) unit normals at the points (the balls' contact normals), or None; a sample's ball is
    dropped with the normal interpolated between its move's ends as the drop-cutter's hint (its
    tangent-plane test then skips the tiles far below; the result is the same with any hint).
    """
    from .gouge import launch_drop

    seg = np.asarray(seg, dtype=np.int64)
    a, b = center[seg - 1], center[seg]
    d = b - a
    length = np.linalg.norm(d, axis=1)  # 3D, as the ball sweep samples: a steep move past a cliff gets its samples
    sp = move_spacing(zm, a, b, radius_mm, coarse_px, fine_px) if spacing_px is None else float(spacing_px)
    n = np.maximum(np.ceil(length * zm.resolution / sp).astype(np.int64) - 1, 0)
    empty = ChordCheck(np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
    if not n.any():
        return empty
    if normal is None:
        na = nb = np.ascontiguousarray(np.tile([0.0, 0.0, 1.0], (seg.size, 1)))
    else:
        na, nb = np.ascontiguousarray(normal[seg - 1], dtype=np.float64), np.ascontiguousarray(normal[seg], dtype=np.float64)
    a, d = np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(d, dtype=np.float64)
    cache = _ChordCache.of(zm, (float(radius_mm), float(tol_mm), spacing_px, coarse_px, fine_px))
    out, pix, todo = cache.lookup(a, b)
    if todo.size:  # the moves not checked before on this Z-map (relinking keeps most of a path's moves)
        o = np.empty((todo.size, 3))
        p = np.empty((todo.size, 2), dtype=np.int32)
        lead = (np.ascontiguousarray(a[todo]), np.ascontiguousarray(d[todo]), np.ascontiguousarray(na[todo]),
                np.ascontiguousarray(nb[todo]), np.ascontiguousarray(n[todo]), float(tol_mm))
        launch_drop("chord_drop", zm, lead, radius_mm, (o, p))
        out[todo], pix[todo] = o, p
        cache.add(a[todo], b[todo], o, p)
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


def refine_chords(zm: ZMap, tp: Toolpath, config: Config, *, rounds: int = 12, spacing_px: float | None = None) -> Toolpath:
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
