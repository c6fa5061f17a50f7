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

import numpy as np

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
    """The Z-map seen with rows across the passes and columns along the feed."""

    def __init__(self, zm: ZMap, diffs: Differentials, direction: str):
        z = np.asarray(zm.z, dtype=np.float64)
        m = np.asarray(zm.mask, dtype=bool)
        gx = np.asarray(diffs.gx, dtype=np.float64)
        gy = np.asarray(diffs.gy, dtype=np.float64)
        for name, a in (("diffs.gx", gx), ("diffs.gy", gy), ("zm.mask", m)):
            if a.shape != z.shape:
                raise PlanningError(f"isoplanar: {name} has shape {a.shape}, expected the Z-map's {z.shape}")
        self.direction = direction
        self.res = float(zm.resolution)
        if direction == "x":
            self.z, self.m, self.g_feed, self.g_cross = z, m, gx, gy
            self.o_feed, self.o_cross = float(zm.origin_mm[0]), float(zm.origin_mm[1])
        else:
            self.z, self.m, self.g_feed, self.g_cross = z.T, m.T, gy.T, gx.T
            self.o_feed, self.o_cross = float(zm.origin_mm[1]), float(zm.origin_mm[0])
        self.n_cross, self.n_feed = self.z.shape
        self.u = self.o_feed + (np.arange(self.n_feed) + 0.5) / self.res
        # a pixel can be sampled where it is in the mask with a finite height and slopes (once per frame)
        self.ok = self.m & np.isfinite(self.z) & np.isfinite(self.g_feed) & np.isfinite(self.g_cross)
        self.row_cos = np.ones(self.n_cross)  # smallest cos(atan |cross slope|) of each row's samples
        self.row_step = np.ones(self.n_cross)  # smallest scallop-limited step of each row, over ds

    def set_limits(self, ds: float, *, radius_mm: float | None = None, scallop_mm: float | None = None) -> None:
        """The per-row limits of the spacing (module doc): ``row_cos`` from the cross slope, and with
        ``radius_mm`` and ``scallop_mm`` ``row_step`` from the convex cross-feed curvature at the ball's scale."""
        gc = np.where(self.ok, self.g_cross, np.nan)
        with np.errstate(invalid="ignore"):
            c = 1.0 / np.sqrt(1.0 + gc * gc)
        has = self.ok.any(axis=1)
        self.row_cos = np.where(has, np.fmin.reduce(np.where(self.ok, c, np.inf), axis=1), 1.0)
        if radius_mm is None or scallop_mm is None:
            return
        from .eikonal import local_steps

        kappa = cross_curvature(gc, self.ok, resolution=self.res, scale_mm=radius_mm)
        k_row = np.where(self.ok, kappa, 0.0).max(axis=1) if self.ok.size else np.zeros(self.n_cross)
        w = local_steps(k_row, radius_mm=radius_mm, scallop_mm=scallop_mm).astype(np.float64)
        self.row_step = np.minimum(1.0, w / ds)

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

    def sample(self, v: float):
        """(valid (Wf,) bool, z, g_feed, g_cross (Wf,) float64) of the pass at cross position v (mm)."""
        rf = self._rows(v)
        nan = np.full(self.n_feed, np.nan)
        if rf is None:
            return np.zeros(self.n_feed, dtype=bool), nan, nan, nan
        i0, f = rf
        if f == 0.0:  # a NaN height or slope inside the mask is no sample either (``ok``)
            valid = self.ok[i0].copy()
            rows = [(self.z[i0], self.g_feed[i0], self.g_cross[i0])]
            weights = [1.0]
        else:
            valid = self.ok[i0] & self.ok[i0 + 1]
            rows = [
                (self.z[i0], self.g_feed[i0], self.g_cross[i0]),
                (self.z[i0 + 1], self.g_feed[i0 + 1], self.g_cross[i0 + 1]),
            ]
            weights = [1.0 - f, f]
        out = []
        for q in range(3):
            acc = np.zeros(self.n_feed)
            for w, row in zip(weights, rows):
                acc += w * np.where(valid, row[q], 0.0)
            out.append(np.where(valid, acc, np.nan))
        return valid, out[0], out[1], out[2]

    def to_xyz(self, a_feed: np.ndarray, a_cross: np.ndarray, a_z: np.ndarray) -> np.ndarray:
        """(N, 3) WCS vectors (or points, mm) from their feed, cross and z components."""
        if self.direction == "x":
            return np.stack([a_feed, a_cross, a_z], axis=-1)
        return np.stack([a_cross, a_feed, a_z], axis=-1)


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


def pass_positions(frame: _Frame, ds: float) -> list[float]:
    """Cross positions (mm) of the passes, ascending (the frame's limits set, :meth:`_Frame.set_limits`)."""
    rows = np.flatnonzero(frame.m.any(axis=1))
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


def _runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges of the True runs of a (W,) bool array."""
    d = np.diff(np.concatenate([[0], valid.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    return list(zip(starts.tolist(), stops.tolist()))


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
    c_out = np.where(pole, c_ff, c_ik)
    return b, c_out


def isoplanar(
    zm: ZMap, diffs: Differentials, config: Config, *, direction: str, step_mm: float | None = None
) -> Toolpath:
    """Iso-planar zig-zag benchmark path on the Z-map (see module doc).

    zm : the Z-map; diffs : its differentials (gx, gy used, (H, W) float32 mm/mm);
    direction : "x" (passes y = const, feed along X) or "y" (passes x = const).
    Returns a :class:`Toolpath` with ``region_id`` -1 and ``curve_id`` the pass index.
    """
    if direction not in ("x", "y"):
        raise ConfigError(f"isoplanar direction: expected 'x' or 'y', got {direction!r}")
    mask = np.asarray(zm.mask, dtype=bool)
    if not mask.any():
        raise PlanningError("isoplanar: the Z-map mask is empty; nothing to machine")
    frame = _Frame(zm, diffs, direction)
    radius = float(config.tool.radius_mm)
    ds = float(config.tool.step_mm if step_mm is None else step_mm)
    if config.tool.step_formula == "curvature":
        frame.set_limits(ds, radius_mm=radius, scallop_mm=config.tool.scallop_mm)
    else:
        frame.set_limits(ds)
    lam = math.radians(config.evaluation.lead_angle_deg)
    max_link = 2.0 * ds if config.planner.max_link_mm is None else float(config.planner.max_link_mm)
    z_clear = float(np.max(np.asarray(zm.z, dtype=np.float64)[mask])) + config.planner.clearance_mm + radius

    # -- segments: pass by pass ------------------------------------------------
    runs_of = []  # (pass index, level_px, v, sign, u, z, g_feed, g_cross) of every run, in path order
    n_pass = 0
    for v in pass_positions(frame, ds):
        valid, z, gf, gc = frame.sample(v)
        runs = [(a, b) for a, b in _runs(valid) if b - a >= 2]
        if not runs:
            continue
        sign = 1.0 if n_pass % 2 == 0 else -1.0
        if sign < 0:
            runs = runs[::-1]
        for a, b in runs:
            sl = slice(a, b) if sign > 0 else slice(b - 1, (a - 1) if a > 0 else None, -1)
            runs_of.append((n_pass, frame.px(v), v, sign, frame.u[sl], z[sl], gf[sl], gc[sl]))
        n_pass += 1
    segments = []  # (pass index, level_px, cc, normal, axis)
    if runs_of:
        # the contact points, normals and axes of all runs at once (elementwise: the same values run by run)
        counts = [r[4].shape[0] for r in runs_of]
        u = np.concatenate([r[4] for r in runs_of])
        zz, gfs, gcs = (np.concatenate([r[i] for r in runs_of]) for i in (5, 6, 7))
        vv = np.repeat([r[2] for r in runs_of], counts)
        sg = np.repeat([r[3] for r in runs_of], counts)
        ones = np.ones_like(u)
        cc_all = frame.to_xyz(u, vv * ones, zz)
        gx, gy = (gfs, gcs) if direction == "x" else (gcs, gfs)
        n_all = normals(gx, gy)
        t = frame.to_xyz(sg * ones, 0.0 * ones, sg * gfs)
        t = t - np.sum(t * n_all, axis=1, keepdims=True) * n_all
        t = _unit(t)
        ax_all = _unit(math.cos(lam) * n_all + math.sin(lam) * t)
        cuts = np.cumsum(counts)[:-1]
        for r, cc, n, ax in zip(runs_of, np.split(cc_all, cuts), np.split(n_all, cuts), np.split(ax_all, cuts)):
            segments.append((r[0], r[1], cc, n, ax))
    if not segments:
        raise PlanningError(
            f"isoplanar: no pass of direction {direction!r} has two samples inside the mask "
            f"(mask {int(mask.sum())} px, step {ds:.3f} mm)"
        )

    # -- assemble the path -----------------------------------------------------
    pieces_cc, pieces_n, pieces_ax, pieces_mv, pieces_id = [], [], [], [], []
    curves = []
    count = 0

    def emit(cc, n, ax, mv, cid):
        nonlocal count
        pieces_cc.append(cc)
        pieces_n.append(n)
        pieces_ax.append(ax)
        pieces_mv.append(np.full(cc.shape[0], mv, dtype=np.uint8) if np.isscalar(mv) else mv)
        pieces_id.append(np.full(cc.shape[0], cid, dtype=np.int32))
        count += cc.shape[0]

    def raised(cc, n):
        centre_z = cc[2] + radius * n[2]
        return cc + np.array([0.0, 0.0, z_clear - centre_z])

    approach_mm = config.planner.approach_mm
    approach_at: list[int] = []

    def approach(cc, n, ax):
        """Rapid down to approach_mm straight above the start; the plunge is the rest (as the region path)."""
        approach_at.append(count)
        emit((cc + np.array([0.0, 0.0, approach_mm]))[None], n[None], ax[None], RAPID, -1)

    prev = None  # (pass index, cc, n, ax) of the last point
    for pid, level, cc, n, ax in segments:
        if prev is None:
            emit(raised(cc[0], n[0])[None], n[:1], ax[:1], RAPID, -1)
            approach(cc[0], n[0], ax[0])
        else:
            ppid, pcc, pn, pax = prev
            if ppid != pid and float(np.linalg.norm(cc[0] - pcc)) <= max_link:
                lcc, ln, lax = _link(zm, pcc, pn, pax, cc[0], n[0], ax[0], radius)
                if lcc.shape[0]:
                    emit(lcc, ln, lax, LINK, -1)
            else:
                emit(raised(pcc, pn)[None], pn[None], pax[None], RAPID, -1)
                emit(raised(cc[0], n[0])[None], n[:1], ax[:1], RAPID, -1)
                approach(cc[0], n[0], ax[0])
        mv = np.full(cc.shape[0], CUT, dtype=np.uint8)
        mv[0] = LINK
        curves.append((pid, -1, count, cc.shape[0], level, 0))
        emit(cc, n, ax, mv, pid)
        prev = (pid, cc[-1], n[-1], ax[-1])
    emit(raised(prev[1], prev[2])[None], prev[2][None], prev[3][None], RAPID, -1)

    cc = np.concatenate(pieces_cc)
    nrm = np.concatenate(pieces_n)
    axis = np.concatenate(pieces_ax)
    move = np.concatenate(pieces_mv)
    curve_id = np.concatenate(pieces_id)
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
        curves=np.array(curves, dtype=CURVE_DTYPE),
    )
    tp.n_lifted = int(n_lifted)
    tp = thin_and_refine(zm, tp, config)  # thinned as every path, then no move between two points cuts in
    log.info(
        "isoplanar %s: %d passes, %d segments, %d points, step %.3f mm",
        direction,
        n_pass,
        len(segments),
        tp.n_points,
        ds,
    )
    return tp


def _link(zm: ZMap, cc_a, n_a, ax_a, cc_b, n_b, ax_b, radius: float):
    """Intermediate points of a feed link between two contact points (excluding both ends).

    The ball centre runs straight from one end to the other; normals and
    axes are interpolated (normalised lerp), cc = centre - R normal. Where
    the Z-map would be cut, the drop-cutter lifts the points with the rest of
    the path (``tpath.gouge.lift_gouges``).
    """
    ca, cb = cc_a + radius * n_a, cc_b + radius * n_b
    planar = float(np.hypot(*(cb[:2] - ca[:2])))
    m = int(math.ceil(planar * zm.resolution * LINK_SAMPLES_PER_PX)) - 1
    if m <= 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3))
    t = (np.arange(1, m + 1) / (m + 1))[:, None]
    centre = (1.0 - t) * ca + t * cb
    n = _unit((1.0 - t) * n_a + t * n_b)
    ax = _unit((1.0 - t) * ax_a + t * ax_b)
    return centre - radius * n, n, ax
