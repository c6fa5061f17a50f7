"""Iso-planar zig-zag benchmark paths (SPEC 3, paper section 5).

Passes are the intersections of the Z-map surface with vertical planes:
``y = const`` for ``direction="x"`` (feed along X) or ``x = const`` for
``direction="y"`` (feed along Y).

Sampling. A pass is sampled at the pixel centres along the feed direction;
the pass position falls between two pixel rows (columns for Y passes), so
z, gx and gy are interpolated linearly across them, and a sample exists only
where both pixels it needs are in the mask. A pass is split where it leaves
the mask; runs of fewer than two samples are dropped. The finished path is
thinned as every tool path is (:mod:`tpath.thinning`: the planner's chordal
and tool-axis tolerances).

Pass spacing. The scallop height h holds when the 3D step across passes does
not exceed the scallop-limited step w: ds = ``config.tool.step_mm`` (h on a
plane) or, with ``tool.step_formula = "curvature"``, the exact circle-geometry
step of :func:`tpath.stepover.step_mm` for the largest convex cross-feed
curvature (at the ball's scale) if that is smaller. On a surface of cross
slope g (gy for X passes, gx for Y passes) a planar spacing s spans
s sqrt(1 + g^2) across the surface. Both are taken as their worst over the
whole strip between a pass and the next one, not only along the pass: with
c(rows) the smallest cos(atan |g|) and w(rows) the smallest step over the
pixel rows a strip touches, the spacing from pass v is the largest s with

    s <= w(rows from v to v + s) c(rows from v to v + s)

(never below 0.05 ds), so a crease or a bend between two passes counts. On a
tilted plane z = a x + b y this is exactly ds cos(atan |b|) for X passes. The
cross-feed curvature of a pixel is -z_vv / (1 + g^2)^(3/2), z_vv the
difference of the cross slope averaged over the ball's radius (as
``tpath.stepover.convex_curvature`` does over a square window), over the
same distance. The first pass lies half a step (computed the same way with
ds/2) in from the mask's
extent (the centre of its first row), the last one at most half a step from
the far end (the centre of its last row).

Zig-zag and links. Passes alternate direction (+feed, -feed, ...). The end of
one pass joins the start of the next by a LINK (feed) move when the two
contact points are at most ``config.planner.max_link_mm`` apart (default
2 ds); the link runs straight between the ball centres, lifted where needed
so that the ball stays on or above the Z-map (drop-cutter on the pixels, one
intermediate point per pixel of planar length). Longer connections, and the
hops between the segments of one split pass, retract: RAPID straight up to
the clearance height, RAPID across, RAPID down to ``planner.approach_mm``
above the start, LINK plunge the rest (as the region path does). At clearance height the
ball's lowest point is ``config.planner.clearance_mm`` above the highest
Z-map point (ball centre z = max z + clearance + R). The path starts with a
RAPID to clearance above the first point and ends with a RAPID retract.

Tool axis. Constant lead angle lambda = ``config.evaluation.lead_angle_deg``
along the feed: with n the unit normal and t the unit tangent of the pass in
the feed direction (the pass curve's tangent, s (1, 0, gx) for X passes and
s (0, 1, gy) for Y passes with s = +-1 the pass direction, re-projected
orthogonal to n and normalised),

    axis = cos(lambda) n + sin(lambda) t,

so a positive lead tilts the axis (contact -> spindle) towards the direction
of travel, and the axis lies in the plane of n and t. B and C come from the
inverse kinematics; where the axis is vertical (horizontal component below
``config.planner.pole_tolerance``) C holds the previous value (forward fill
along the path). ``region_id`` is -1 everywhere and ``curve_id`` is the pass
index (0, 1, ... over the passes that have samples; the segments of a split
pass share it); link, retract and rapid points have curve_id -1.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from .arrays import mask_u8
from .chords import thin_and_refine
from .config import Config
from .errors import ConfigError, PlanningError
from .inclination import Differentials, normals
from .machine import inverse_kinematics
from .toolpath import CURVE_DTYPE, CUT, LINK, RAPID, Toolpath
from .zmap import ZMap

log = logging.getLogger(__name__)

#: smallest pass spacing, as a fraction of ds
MIN_SPACING_FRACTION = 0.05
_SNAP = 1e-9  # fractional pixel positions this close to a pixel centre are on it
#: intermediate points per pixel of planar length on a feed link (drop-cutter samples)
LINK_SAMPLES_PER_PX = 4


class _Frame:
    """The Z-map seen with rows across the passes and columns along the feed.

    The images stay as they are (float32, the mask as uint8): for Y passes the frame is their transpose,
    which the kernels (``tpath.kernels.isoplanar``) read by swapping the indices.
    """

    def __init__(self, zm: ZMap, diffs: Differentials, direction: str):
        z = np.ascontiguousarray(zm.z, dtype=np.float32)
        m = mask_u8(np.asarray(zm.mask, dtype=bool))
        gx = np.ascontiguousarray(diffs.gx, dtype=np.float32)
        gy = np.ascontiguousarray(diffs.gy, dtype=np.float32)
        for name, a in (("diffs.gx", gx), ("diffs.gy", gy), ("zm.mask", m)):
            if a.shape != z.shape:
                raise PlanningError(f"isoplanar: {name} has shape {a.shape}, expected the Z-map's {z.shape}")
        self.direction = direction
        self.transposed = direction == "y"
        self.crease = diffs.crease  # (H, W) bool or None: the creases the cross-section's bends count at
        self.res = float(zm.resolution)
        if direction == "x":
            self.images = (z, m, gx, gy)  # height, mask, feed slope, cross slope
            self.o_feed, self.o_cross = float(zm.origin_mm[0]), float(zm.origin_mm[1])
            self.n_cross, self.n_feed = z.shape
        else:
            self.images = (z, m, gy, gx)
            self.o_feed, self.o_cross = float(zm.origin_mm[1]), float(zm.origin_mm[0])
            self.n_feed, self.n_cross = z.shape
        self.u = self.o_feed + (np.arange(self.n_feed) + 0.5) / self.res
        self.row_cos = np.ones(self.n_cross)  # smallest cos(atan |cross slope|) of each row's samples
        self.row_step = np.ones(self.n_cross)  # smallest scallop-limited step of each row, over ds
        self.rows_masked = np.zeros(self.n_cross, dtype=bool)  # rows holding a mask pixel
        self.z_max = math.nan  # the highest masked height (mm)

    def set_limits(self, ds: float, *, radius_mm: float | None = None, scallop_mm: float | None = None,
                   crease_angle_rad: float | None = None) -> None:
        """The per-row limits of the spacing (module doc): ``row_cos`` from the cross slope, and with
        ``radius_mm`` and ``scallop_mm`` ``row_step`` from the convex cross-feed curvature at the ball's scale
        (one kernel pass, :func:`row_limits`), and at most :func:`crease_row_factor` with ``crease_angle_rad``
        (the whole limit of a crease on planar flanks, which the curvature's step may already be below);
        also ``rows_masked`` and ``z_max``."""
        curv = radius_mm is not None and scallop_mm is not None
        lim = row_limits(*self.images, transposed=self.transposed, resolution=self.res,
                         scale_mm=radius_mm if curv else None)
        self.row_cos, self.rows_masked, self.z_max = lim.row_cos, lim.rows_masked, lim.z_max
        if not curv:
            return
        from .eikonal import local_steps

        w = local_steps(lim.k_row, radius_mm=radius_mm, scallop_mm=scallop_mm).astype(np.float64)
        self.row_step = np.minimum(1.0, w / ds)
        if crease_angle_rad is not None:
            self.row_step = np.minimum(self.row_step, crease_row_factor(self.images[0], transposed=self.transposed,
                                                              resolution=self.res, angle_rad=crease_angle_rad,
                                                              crease=self.crease))

    def _rows(self, v: float):
        """(i0, f) of cross position v: the row below and the weight of the row above (0 on a pixel centre),
        or None outside the image."""
        r = self.px(v)
        i0 = math.floor(r)
        f = r - i0
        if f < _SNAP:
            f = 0.0
        elif f > 1.0 - _SNAP:
            i0, f = i0 + 1, 0.0
        if i0 < 0 or i0 >= self.n_cross or (f > 0.0 and i0 + 1 >= self.n_cross):
            return None
        return i0, f

    def px(self, v: float) -> float:
        """Fractional row of cross position v (mm)."""
        return (v - self.o_cross) * self.res - 0.5

    def sample(self, positions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(valid (P, Wf) bool, z, g_feed, g_cross (P, Wf) float64, NaN where not valid) of the passes at the
        cross positions (mm): one kernel launch for all of them (:func:`sample_passes`)."""
        rf = [self._rows(v) for v in positions]
        i0 = np.array([-1 if r is None else r[0] for r in rf], dtype=np.int32)
        f = np.array([0.0 if r is None else r[1] for r in rf], dtype=np.float64)
        return sample_passes(*self.images, i0, f, transposed=self.transposed)

    def to_xyz(self, a_feed: np.ndarray, a_cross: np.ndarray, a_z: np.ndarray) -> np.ndarray:
        """(N, 3) WCS vectors (or points, mm) from their feed, cross and z components."""
        if self.direction == "x":
            return np.stack([a_feed, a_cross, a_z], axis=-1)
        return np.stack([a_cross, a_feed, a_z], axis=-1)


@dataclass
class RowLimits:
    """Per-row limits of the spacing on a frame of n_cross rows (:func:`row_limits`).

    row_cos : (n_cross,) float64, the smallest cos(atan |cross slope|) of the row's samples (1 where none);
    k_row : (n_cross,) float64 1/mm, the largest convex cross-feed curvature (:func:`cross_curvature`) of the
    row's samples (0 where none), None when not asked for; rows_masked, rows_sampled : (n_cross,) bool, the
    rows holding a mask pixel, a sample; z_max : the highest masked height (mm; NaN if one is NaN).
    """

    row_cos: np.ndarray
    k_row: np.ndarray | None
    rows_masked: np.ndarray
    rows_sampled: np.ndarray
    z_max: float


#: frame columns per strip of ``kernels.isoplanar.row_limits``
ROW_STRIP = 128


def row_limits(z: np.ndarray, mask: np.ndarray, g_feed: np.ndarray, g_cross: np.ndarray, *, transposed: bool,
               resolution: float, scale_mm: float | None = None) -> RowLimits:
    """The per-row limits of the frame in one kernel pass (``kernels.isoplanar.row_limits``), no image-sized
    temporary; numpy twin ``tpath._reference.isoplanar_row_limits_reference`` (the same bits).

    z, g_feed, g_cross : (H, W) float32 image height (mm), feed and cross slope (mm/mm); mask : (H, W) bool or
    uint8; transposed : the frame is the images' transpose (Y passes); resolution : px/mm; scale_mm : the
    ball radius over which the curvature is taken (None: no curvature).
    """
    from . import runtime
    from .kernels import isoplanar as ki

    runtime.ensure_init()
    z = np.ascontiguousarray(z, dtype=np.float32)
    n_cross, n_feed = z.shape[::-1] if transposed else z.shape
    n_strips = max(1, -(-n_feed // ROW_STRIP))
    curv = scale_mm is not None
    half = d = 0
    span = 0.0
    if curv:
        w = max(1, int(round(scale_mm * resolution)))
        half = w // 2
        d = max(1, half)
        span = resolution / (2.0 * d)
        ring_p = np.empty((2 * (d + half) + 2, n_feed), dtype=np.float64)
        ring_m = np.empty(ring_p.shape)
        ring_g = np.empty(ring_p.shape, dtype=np.float32)
        run = np.empty(n_feed, dtype=np.int32)
        bends = np.empty((2, n_feed))
        row_k = np.empty((n_strips, n_cross), dtype=np.float64)
    else:
        ring_p, ring_m, bends, row_k = (np.empty((1, 1)) for _ in range(4))
        ring_g, run = np.empty((1, 1), dtype=np.float32), np.empty(1, dtype=np.int32)
    row_g = np.empty((n_strips, n_cross))
    flags = np.empty((n_strips, n_cross), dtype=np.int32)
    z_max = np.full(n_strips, -np.inf)
    if n_feed and n_cross:
        with runtime.kernel_settings():
            ki.row_limits(z, mask_u8(mask), np.ascontiguousarray(g_feed, dtype=np.float32),
                          np.ascontiguousarray(g_cross, dtype=np.float32), int(half), int(d), float(span), ROW_STRIP,
                          runtime.loop_rep(), ring_p, ring_m, ring_g, run, bends, row_g, row_k, flags, z_max, bool(transposed), curv)
    else:
        row_g[:], flags[:], row_k[:] = 0.0, 0, 0.0
    sampled = (flags & 2).any(axis=0)
    k_row = None
    if curv:
        k_row = row_k.max(axis=0) if n_feed else np.zeros(n_cross)
    g = row_g.max(axis=0)  # the smallest cosine is that of the steepest sample (each rounded step is monotone)
    return RowLimits(row_cos=np.where(sampled, 1.0 / np.sqrt(1.0 + g * g), 1.0), k_row=k_row,
                     rows_masked=(flags & 1).any(axis=0), rows_sampled=sampled, z_max=float(np.max(z_max)))


def sample_passes(z: np.ndarray, mask: np.ndarray, g_feed: np.ndarray, g_cross: np.ndarray, i0: np.ndarray,
                  f: np.ndarray, *, transposed: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The samples of every pass in one kernel launch (``kernels.isoplanar.sample_passes``); numpy twin
    ``tpath._reference.isoplanar_sample_reference`` (the same bits).

    z, g_feed, g_cross : (H, W) float32 images; mask : (H, W) bool; transposed : as :func:`row_limits`;
    i0 : (P,) int the frame row below each pass (-1: outside, no samples); f : (P,) float64 the weight of
    the row above (0: on the row). Returns valid (P, Wf) bool, z, g_feed, g_cross (P, Wf) float64.
    """
    from . import runtime
    from .kernels import isoplanar as ki

    runtime.ensure_init()
    z = np.ascontiguousarray(z, dtype=np.float32)
    n_feed = z.shape[0] if transposed else z.shape[1]
    i0 = np.ascontiguousarray(i0, dtype=np.int32)
    f = np.ascontiguousarray(f, dtype=np.float64)
    p = i0.shape[0]
    valid = np.zeros((p, n_feed), dtype=np.uint8)
    out = [np.empty((p, n_feed)) for _ in range(3)]
    if p and n_feed:
        with runtime.kernel_settings():
            ki.sample_passes(z, mask_u8(mask), np.ascontiguousarray(g_feed, dtype=np.float32),
                             np.ascontiguousarray(g_cross, dtype=np.float32), i0, f, valid, *out, bool(transposed))
    return valid.view(bool), out[0], out[1], out[2]


#: a convex crease between two passes, bend (rad) -> the largest spacing over the flat one that holds h
#: wherever the crease falls between them (the ball's cross-section on two planar flanks of equal slope, the
#: scallop along the surface normal, the worst of 41 offsets; the flat step 2 sqrt(h (2R - h)) comes out exactly)
CREASE_BEND_RAD = np.array([0.0, 0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0, 1.2, 1.4, 1.57])
CREASE_STEP_FACTOR = np.array([1.0, 0.906, 0.831, 0.77, 0.703, 0.654, 0.607, 0.571, 0.541, 0.514, 0.5])


def crease_row_factor(z: np.ndarray, *, transposed: bool, resolution: float, angle_rad: float,
                      crease: np.ndarray | None = None) -> np.ndarray:
    """(n_cross,) float64 in (0, 1]: the step factor of each row across the passes for the sharpest convex
    crease in it.

    The cross-section across the passes (along image rows for X passes, columns for Y passes) bends across
    the boundary between rows j and j + 1 by atan(a) - atan(b), a the cross slope from row j - 1 to j and b
    from j + 1 to j + 2 (all four on the surface). Where that exceeds ``angle_rad`` (a C0 crease), the
    ball-scale curvature averages the kink away, and two passes straddling the crease leave more than h on
    the flank away from the nearer pass: rows j - 1 .. j + 2 take :data:`CREASE_STEP_FACTOR` for the bend
    (interpolated; the worst position of the crease between two passes, from the ball's cross-section on two
    planar flanks of equal slope). A concave bend (a valley) leaves less than a plane and counts 1.
    z : (H, W) float32 mm, NaN off the surface; crease : (H, W) bool, optional: only bends at these pixels
    count (the creases the ball sees, ``tpath.regions.ball_creases``: the facet edges of rough terrain, whose
    facets are narrower than the ball, do not make every pass dense). Vectorised numpy.
    """
    zz = np.asarray(z, dtype=np.float64)
    on = None if crease is None else np.asarray(crease, dtype=bool)
    if not transposed:
        zz = zz.T  # rows across the passes on axis 1
        on = None if on is None else on.T
    n = zz.shape[1]
    out = np.ones(n)
    if n < 4 or (on is not None and not on.any()):  # no crease the ball sees: no bend counts
        return out
    t = np.arctan(np.diff(zz, axis=1) * resolution)  # (., n - 1): slope angle between rows j and j + 1
    with np.errstate(invalid="ignore"):
        # the bend across the boundary between rows j and j + 1 (j = 1 .. n - 3), from the slopes one pixel
        # beyond each: the whole bend of a kink anywhere between rows j - 1 and j + 2, even one that falls
        # between two pixel centres and splits between them
        bend = np.where(np.isfinite(t[:, :-2]) & np.isfinite(t[:, 2:]), t[:, :-2] - t[:, 2:], 0.0)  # > 0: convex
    if on is not None:
        bend = np.where(on[:, 1:-2] | on[:, 2:-1], bend, 0.0)
    bend = np.where(bend > angle_rad, bend, 0.0).max(axis=0)  # (n - 3,) the sharpest crease at each boundary
    f = np.interp(bend, CREASE_BEND_RAD, CREASE_STEP_FACTOR)
    for lo in range(0, 4):  # rows j - 1 .. j + 2 of boundary j
        out[lo:lo + n - 3] = np.minimum(out[lo:lo + n - 3], f)
    return out


def cross_curvature(gc: np.ndarray, ok: np.ndarray, *, resolution: float, scale_mm: float) -> np.ndarray:
    """Convex curvature across the passes at the ball's scale, (Hc, Wf) float64 1/mm (>= 0; 0 where unknown).

    gc : (Hc, Wf) cross slope (rows across the passes), NaN off ``ok``; the slope is averaged over
    2 half + 1 rows (half = round(scale px) // 2, all of them ``ok``) and differenced over 2 d rows
    (d = max(1, half)): kappa = max(0, -z_vv) / (1 + gc^2)^(3/2). Vectorised numpy.
    """
    n = gc.shape[0]
    w = max(1, int(round(scale_mm * resolution)))
    half = w // 2
    d = max(1, half)
    g0 = np.where(ok, gc, 0.0)
    cs = np.concatenate([np.zeros((1, gc.shape[1])), np.cumsum(g0, axis=0)])
    cn = np.concatenate([np.zeros((1, gc.shape[1])), np.cumsum(ok, axis=0, dtype=np.int64)])
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + half + 1, 0, n)
    full = (cn[hi] - cn[lo]) == 2 * half + 1
    mean = np.where(full, (cs[hi] - cs[lo]) / (2 * half + 1), np.nan)
    out = np.zeros(gc.shape)
    if n > 2 * d:
        zvv = (mean[2 * d:] - mean[: n - 2 * d]) * (resolution / (2.0 * d))
        g = gc[d: n - d]
        with np.errstate(invalid="ignore"):
            k = np.where(ok[d: n - d] & np.isfinite(zvv), np.maximum(-zvv, 0.0) / (1.0 + g * g) ** 1.5, 0.0)
        out[d: n - d] = k
    return out


def _step(frame: _Frame, v: float, length: float) -> float:
    """Planar step of 3D length ``length`` (at most) from cross position v: the largest s within the
    slope and curvature limits of the rows between v and v + s (see module doc)."""
    p = frame.px(v)
    i_lo = min(max(int(math.floor(p)), 0), frame.n_cross - 1)
    i_hi = min(i_lo + int(math.ceil(length * frame.res)) + 2, frame.n_cross - 1)
    idx = np.arange(i_lo, i_hi + 1)
    rhs = length * np.minimum.accumulate(frame.row_cos[idx]) * np.minimum.accumulate(frame.row_step[idx])
    reach = (idx - p) / frame.res  # the largest s whose strip [v, v + s] stays within rows i_lo..idx
    if i_hi == frame.n_cross - 1:
        reach[-1] = np.inf  # beyond the last row there is nothing to limit the step
    s = float(np.max(np.minimum(rhs, reach)))
    return max(s, length * MIN_SPACING_FRACTION)


def set_spacing_limits(frame, config, ds: float) -> None:
    """The frame's per-row spacing limits for ``config.tool.step_formula`` (``frame.set_limits``): with
    ``"curvature"`` from the cross slope, the ball-scale curvature and the creases, else from the slope alone."""
    if config.tool.step_formula == "curvature":
        frame.set_limits(ds, radius_mm=float(config.tool.radius_mm), scallop_mm=config.tool.scallop_mm,
                         crease_angle_rad=config.planner.crease_angle_rad)
    else:
        frame.set_limits(ds)


def pass_positions(frame: _Frame, ds: float) -> list[float]:
    """Cross positions (mm) of the passes, ascending (the frame's limits set, :meth:`_Frame.set_limits`)."""
    rows = np.flatnonzero(frame.rows_masked)
    v_lo = frame.o_cross + (rows[0] + 0.5) / frame.res
    v_hi = frame.o_cross + (rows[-1] + 0.5) / frame.res
    v = v_lo + _step(frame, v_lo, 0.5 * ds)
    if v > v_hi:
        v = 0.5 * (v_lo + v_hi)
    out = [v]
    limit = 4 * int(math.ceil((v_hi - v_lo) / (MIN_SPACING_FRACTION * ds))) + 4
    for _ in range(limit):
        s = _step(frame, v, ds)
        if v + 0.5 * s >= v_hi - 1e-9:
            break  # the far end is within half a step
        v = v + s
        if v > v_hi:  # a full step leaves the extent: the last pass half a step in
            v = v_hi - 0.5 * s
        out.append(v)
        if v >= v_hi - 0.5 * s:
            break  # this was the last pass
    return out


def _runs(valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pass, start, stop) (K,) int64 of the True runs of every row of a (P, W) bool array, [start, stop)
    column ranges, ordered by row and then by column."""
    p, w = valid.shape
    pad = np.zeros((p, w + 2), dtype=np.int8)
    pad[:, 1:-1] = valid
    d = np.diff(pad, axis=1)
    rows, starts = np.nonzero(d == 1)
    _, stops = np.nonzero(d == -1)
    return rows, starts, stops


@dataclass
class _Runs:
    """The runs of all passes in path order (:func:`_pass_runs`).

    pass_no, level_px, v, sign : (K,) per run: the pass index (over the passes with samples), its frame
    row (px), cross position (mm) and direction (+-1); counts : (K,) int64 samples per run; row : (K,)
    the run's pass in ``samples``; first, last : (K,) its first and last frame column in its direction of
    travel; samples : (z, g_feed, g_cross) (P, Wf) float64 of every pass (NaN where not valid).
    """

    pass_no: np.ndarray
    level_px: np.ndarray
    v: np.ndarray
    sign: np.ndarray
    counts: np.ndarray
    row: np.ndarray
    first: np.ndarray
    last: np.ndarray
    samples: tuple

    @property
    def n_pass(self) -> int:
        return int(self.pass_no[-1]) + 1 if self.pass_no.size else 0


def _pass_runs(frame: _Frame, positions: list[float]) -> _Runs:
    """Every pass sampled and split into its runs of two samples or more, all passes at once: even passes
    (over those with samples) towards +feed with their runs in ascending order, odd ones towards -feed."""
    valid, z, gf, gc = frame.sample(positions)
    rows, a, b = _runs(valid)
    keep = b - a >= 2
    rows, a, b = rows[keep], a[keep], b[keep]
    _, pass_no = np.unique(rows, return_inverse=True)
    pass_no = pass_no.reshape(-1)
    sign = np.where(pass_no % 2 == 0, 1.0, -1.0)
    order = np.lexsort((np.where(sign > 0, a, -a), rows))
    rows, a, b, pass_no, sign = rows[order], a[order], b[order], pass_no[order], sign[order]
    pos = np.asarray(positions, dtype=np.float64)
    fwd = sign > 0
    return _Runs(pass_no=pass_no, level_px=np.array([frame.px(x) for x in pos[rows].tolist()], dtype=np.float64),
                 v=pos[rows], sign=sign, counts=b - a, row=rows, first=np.where(fwd, a, b - 1),
                 last=np.where(fwd, b - 1, a), samples=(z, gf, gc))


def _end_contacts(frame: _Frame, runs: _Runs, cols: np.ndarray, lam: float):
    """Contact points, normals and axes (K, 3) of one sample of each run (at frame columns ``cols``)."""
    z, gf, gc = (a[runs.row, cols] for a in runs.samples)
    return contacts(frame, frame.u[cols], runs.v, runs.sign, np.ones(cols.shape[0], dtype=np.int64), z, gf, gc, lam)


def _unit(a: np.ndarray) -> np.ndarray:
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def _forward_fill_c(axis: np.ndarray, pole_tol: float) -> tuple[np.ndarray, np.ndarray]:
    """B, C (rad) of the axes with C held at its previous value where the axis is vertical."""
    horiz = np.hypot(axis[:, 0], axis[:, 1])
    pole = horiz < max(pole_tol, 1e-12)
    c = np.arctan2(axis[:, 1], axis[:, 0])
    if pole.all():
        c_ff = np.zeros_like(c)
    else:
        idx = np.where(~pole, np.arange(c.size), -1)
        idx = np.maximum.accumulate(idx)
        idx[idx < 0] = int(np.flatnonzero(~pole)[0])  # leading poles: the first defined C
        c_ff = c[idx]
    b, c_ik = inverse_kinematics(axis, c_hint=c_ff)
    return b, np.where(pole, c_ff, c_ik)


def isoplanar(
    zm: ZMap, diffs: Differentials, config: Config, *, direction: str, step_mm: float | None = None
) -> Toolpath:
    """Iso-planar zig-zag benchmark path on the Z-map (see module doc).

    zm : the Z-map; diffs : its differentials (gx, gy used, (H, W) float32 mm/mm);
    direction : "x" (passes y = const, feed along X) or "y" (passes x = const).
    Returns a :class:`Toolpath` with ``region_id`` -1 and ``curve_id`` the pass index.

    The spacing limits come from one kernel pass over the image and the samples of all passes from one
    launch (``tpath.kernels.isoplanar``); runs, contact points, axes, links and the path are vectorised
    over all passes. Pass-by-pass twin: ``tpath._reference.isoplanar_reference`` (the same bits).
    """
    if direction not in ("x", "y"):
        raise ConfigError(f"isoplanar direction: expected 'x' or 'y', got {direction!r}")
    mask = np.asarray(zm.mask, dtype=bool)
    if not mask.any():
        raise PlanningError("isoplanar: the Z-map mask is empty; nothing to machine")
    frame = _Frame(zm, diffs, direction)
    radius = float(config.tool.radius_mm)
    ds = float(config.tool.step_mm if step_mm is None else step_mm)
    set_spacing_limits(frame, config, ds)
    lam = math.radians(config.evaluation.lead_angle_deg)
    max_link = 2.0 * ds if config.planner.max_link_mm is None else float(config.planner.max_link_mm)
    z_clear = frame.z_max + config.planner.clearance_mm + radius

    runs = _pass_runs(frame, pass_positions(frame, ds))
    if not runs.counts.size:
        raise PlanningError(
            f"isoplanar: no pass of direction {direction!r} has two samples inside the mask "
            f"(mask {int(mask.sum())} px, step {ds:.3f} mm)"
        )
    path = _assemble(zm, frame, runs, lam, radius=radius, z_clear=z_clear, max_link=max_link,
                     approach_mm=config.planner.approach_mm)
    return finish(zm, config, *path, z_clear=z_clear, n_pass=runs.n_pass, n_segments=int(runs.counts.size), ds=ds,
                  direction=direction)


def contacts(frame: _Frame, u, v, sign, counts, z, g_feed, g_cross, lam: float):
    """Contact points, unit normals and tool axes (each (N, 3) float64) of the samples of all runs at once.

    u, z, g_feed, g_cross : (N,) float64 the samples (feed position mm, height mm, slopes); v, sign, counts :
    per run its cross position (mm), direction (+-1) and number of samples; lam : lead angle (rad).
    Elementwise, so the same values run by run.
    """
    vv = np.repeat(np.asarray(v, dtype=np.float64), counts)
    sg = np.repeat(np.asarray(sign, dtype=np.float64), counts)
    ones = np.ones_like(u)
    cc_all = frame.to_xyz(u, vv * ones, z)
    gx, gy = (g_feed, g_cross) if frame.direction == "x" else (g_cross, g_feed)
    n_all = normals(gx, gy)
    t = frame.to_xyz(sg * ones, 0.0 * ones, sg * g_feed)
    t = t - np.sum(t * n_all, axis=1, keepdims=True) * n_all
    t = _unit(t)
    ax_all = _unit(math.cos(lam) * n_all + math.sin(lam) * t)
    return cc_all, n_all, ax_all


def _raised(cc: np.ndarray, n: np.ndarray, z_clear: float, radius: float) -> np.ndarray:
    """(K, 3) contact points moved straight up so that the ball centres are at z_clear."""
    off = np.zeros(cc.shape)
    off[:, 2] = z_clear - (cc[:, 2] + radius * n[:, 2])
    return cc + off


def _assemble(zm: ZMap, frame: _Frame, runs: _Runs, lam: float, *, radius: float, z_clear: float,
              max_link: float, approach_mm: float):
    """The whole path (module doc, "Zig-zag and links"), vectorised over the runs: the connections from the
    runs' end points, then every run's contact points, normals and axes written into its place by one kernel
    launch (``kernels.isoplanar.place_runs``). Returns (cc, normal, axis (N, 3), move (N,) uint8, curve_id
    (N,) int32, curves, approach_at (A,) int64)."""
    from . import runtime
    from .kernels import isoplanar as ki

    counts = runs.counts.astype(np.int64)
    n_seg = counts.size
    cc_f, n_f, ax_f = _end_contacts(frame, runs, runs.first, lam)  # each run's first and last point
    cc_l, n_l, ax_l = _end_contacts(frame, runs, runs.last, lam)
    # pass-to-pass connections: a feed link where short, else a retract (up, across, down, plunge)
    gap = cc_f[1:] - cc_l[:-1]
    dist = np.array([float(np.linalg.norm(g)) for g in gap], dtype=np.float64)
    link = (runs.pass_no[1:] != runs.pass_no[:-1]) & (dist <= max_link)
    li = np.flatnonzero(link)  # connection k joins run k to run k + 1
    lcc, ln, lax, m = links(zm, cc_l[li], n_l[li], ax_l[li], cc_f[li + 1], n_f[li + 1], ax_f[li + 1], radius)
    pre = np.empty(n_seg, dtype=np.int64)  # points before each run's first sample
    pre[0] = 2
    pre[1:] = 3
    pre[li + 1] = m
    base = np.cumsum(pre + counts) - (pre + counts)
    start = base + pre
    n_pts = int(base[-1] + pre[-1] + counts[-1]) + 1
    cc = np.empty((n_pts, 3))
    nrm = np.empty((n_pts, 3))
    axis = np.empty((n_pts, 3))
    move = np.full(n_pts, RAPID, dtype=np.uint8)
    curve_id = np.full(n_pts, -1, dtype=np.int32)
    # the runs
    i32 = lambda a: np.ascontiguousarray(a, dtype=np.int32)  # noqa: E731
    z, gf, gc = runs.samples
    with runtime.kernel_settings():
        ki.place_runs(z, gf, gc, np.ascontiguousarray(frame.u), i32(runs.row), i32(runs.first), i32(counts),
                      np.ascontiguousarray(runs.sign, dtype=np.float64), np.ascontiguousarray(runs.v), i32(runs.pass_no),
                      np.ascontiguousarray(start, dtype=np.int64), math.cos(lam), math.sin(lam), 0.0,
                      runtime.loop_rep(), cc, nrm, axis, move, curve_id, int(CUT), int(LINK), frame.transposed)
    # the feed links
    if lcc.shape[0]:
        at = np.repeat(base[li + 1] - (np.cumsum(m) - m), m) + np.arange(lcc.shape[0])
        cc[at], nrm[at], axis[at] = lcc, ln, lax
        move[at] = LINK
    # the retracts: up above the last point, across above the next start, down to approach_mm above it
    ri = np.flatnonzero(~link)
    up, over = base[ri + 1], base[ri + 1] + 1
    cc[up] = _raised(cc_l[ri], n_l[ri], z_clear, radius)
    nrm[up], axis[up] = n_l[ri], ax_l[ri]
    approach_at = np.concatenate([[1], over + 1]).astype(np.int64)
    to = np.concatenate([[0], ri + 1])  # the runs reached from above: the first one and those after a retract
    above = approach_at - 1
    cc[above] = _raised(cc_f[to], n_f[to], z_clear, radius)
    cc[approach_at] = cc_f[to] + np.array([0.0, 0.0, approach_mm])
    for i in (above, approach_at):
        nrm[i], axis[i] = n_f[to], ax_f[to]
    # the final retract
    cc[-1] = _raised(cc_l[-1:], n_l[-1:], z_clear, radius)[0]
    nrm[-1], axis[-1] = n_l[-1], ax_l[-1]
    curves = np.zeros(n_seg, dtype=CURVE_DTYPE)
    curves["curve_id"] = runs.pass_no
    curves["region_id"] = -1
    curves["start"] = start
    curves["count"] = counts
    curves["level_px"] = runs.level_px
    return cc, nrm, axis, move, curve_id, curves, approach_at


def finish(zm: ZMap, config: Config, cc, nrm, axis, move, curve_id, curves, approach_at, *, z_clear: float,
           n_pass: int, n_segments: int, ds: float, direction: str) -> Toolpath:
    """The assembled path's machine angles, gouge lift, approach fix-up, :class:`Toolpath` and thinning."""
    radius = float(config.tool.radius_mm)
    approach_mm = config.planner.approach_mm
    b, c = _forward_fill_c(axis, config.planner.pole_tolerance)
    # the same local gouge avoidance as the region path (drop-cutter on the Z-map)
    from .gouge import lift_gouges

    cc, nrm, n_lifted = lift_gouges(zm, cc, nrm, move != RAPID, radius_mm=radius)
    # the approach (and the traverse before it) go straight above the lifted start
    at = np.asarray(approach_at, dtype=np.int64)
    start = at + 1
    cc[at] = cc[start] + np.array([0.0, 0.0, approach_mm])
    nrm[at] = nrm[start]
    above = at - 1
    cc[above] = cc[start] + np.c_[np.zeros((at.size, 2)), z_clear - (cc[start, 2] + radius * nrm[start, 2])]
    nrm[above] = nrm[start]
    tp = Toolpath.build(
        cc=cc,
        normal=nrm,
        axis=axis,
        move=move,
        radius_mm=radius,
        machine=config.machine,
        b_rad=b,
        c_rad=c,
        region_id=np.full(cc.shape[0], -1, dtype=np.int32),
        curve_id=curve_id,
        curves=curves,
    )
    tp.n_lifted = int(n_lifted)
    tp = thin_and_refine(zm, tp, config)  # thinned as every path, then no move between two points cuts in
    log.info(
        "isoplanar %s: %d passes, %d segments, %d points, step %.3f mm",
        direction,
        n_pass,
        n_segments,
        tp.n_points,
        ds,
    )
    return tp


def links(zm: ZMap, cc_a, n_a, ax_a, cc_b, n_b, ax_b, radius: float):
    """Intermediate points of K feed links between contact points (excluding both ends), all at once.

    cc_a, n_a, ax_a, cc_b, n_b, ax_b : (K, 3) float64 the two ends' contact points (mm), normals and axes.
    The ball centre runs straight from one end to the other; normals and axes are interpolated
    (normalised lerp), cc = centre - R normal; ceil(4 px per planar px) - 1 points per link. Where the
    Z-map would be cut, the drop-cutter lifts the points with the rest of the path
    (``tpath.gouge.lift_gouges``). Returns cc, normal, axis (M, 3) float64, link by link, and m (K,) int64
    the points of each link.
    """
    ca, cb = cc_a + radius * n_a, cc_b + radius * n_b
    planar = np.hypot(cb[:, 0] - ca[:, 0], cb[:, 1] - ca[:, 1])
    m = np.maximum(np.ceil(planar * zm.resolution * LINK_SAMPLES_PER_PX).astype(np.int64) - 1, 0)
    total = int(m.sum())
    k = (np.arange(total) - np.repeat(np.cumsum(m) - m, m) + 1).astype(np.float64)
    t = (k / np.repeat(m + 1, m).astype(np.float64))[:, None]
    rep = lambda a: np.repeat(a, m, axis=0)  # noqa: E731
    centre = (1.0 - t) * rep(ca) + t * rep(cb)
    n = _unit((1.0 - t) * rep(n_a) + t * rep(n_b))
    ax = _unit((1.0 - t) * rep(ax_a) + t * rep(ax_b))
    return centre - radius * n, n, ax, m
