"""Linking CC curves into one tool path (SPEC 2.8).

Regions are machined in order of their B angle (ascending, so the B axis
moves monotonically and travels max(beta) - min(beta) in all). Inside a
region the curves go in nesting order (ascending level of the distance
field: outermost first); the coverage contours between two levels join the
lower level's band, and inside a band the curve nearest to the current end
comes next. Each closed curve starts at its point nearest to the
previous end, runs in the configured direction (counter-clockwise seen from
+Z by default) and is closed by repeating its first point. Open curves start
at their end nearest to the previous end.

A link shorter than ``max_link_mm`` (default two steps) whose straight line
stays inside the region is a feed move over the surface (points every pixel,
move flag 1); every other link retracts vertically to the clearance height,
traverses (rapid, flag 2) to above the next start, descends in rapid to
``approach_mm`` above it and plunges at feed the last ``approach_mm`` (flag
1). Retracts, descents and plunges are vertical: over a height field a ball
that touches the surface cannot collide on its way straight up or down.
"""

from __future__ import annotations

import numpy as np

from .config import Config
from .curves import CCCurves, bilinear
from .gouge import lift_gouges
from .inclination import Differentials, normals
from .machine import tool_axis
from .toolpath import CURVE_DTYPE, CUT, LINK, RAPID, Toolpath
from .zmap import ZMap


def _signed_area(x: np.ndarray, y: np.ndarray) -> float:
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _interp_angle(a: float, b: float, t: np.ndarray) -> np.ndarray:
    d = (b - a + np.pi) % (2 * np.pi) - np.pi
    return a + d * t


def link_toolpath(
    curves: CCCurves,
    gamma: np.ndarray,
    beta_of_region: np.ndarray,
    step_px_of_region: np.ndarray,
    zm: ZMap,
    diffs: Differentials,
    labels: np.ndarray,
    config: Config,
) -> Toolpath:
    """One tool path through every curve; see the module docstring.

    gamma : (M,) per-point C angle of ``curves`` (rad, NaN where free);
    beta_of_region, step_px_of_region : (n_regions,) B angle (rad) and projected step ds' (px).
    """
    R = config.tool.radius_mm
    ds = config.tool.step_mm
    max_link = 2.0 * ds if config.planner.max_link_mm is None else config.planner.max_link_mm
    zmax = float(np.nanmax(zm.z)) if np.isfinite(zm.z).any() else 0.0
    z_clear = zmax + config.planner.clearance_mm
    res = zm.resolution

    K = curves.n_curves
    if K == 0:
        return Toolpath.empty()
    # nesting band of each curve: regular level i and the coverage contours between
    # levels i and i + 1 share band i; bands go outermost first
    step = np.asarray(step_px_of_region, dtype=np.float64)[curves.region]
    band = np.floor(curves.level_px / np.maximum(step, 1e-9) - 0.5 + 1e-9).astype(np.int64)
    order = np.lexsort((curves.level_px, band, curves.region, beta_of_region[curves.region]))
    key = np.stack([curves.region, band], 1)

    # output pieces: index into the curve points (>= 0) or into the extra-point list (encoded below)
    seg_idx: list[np.ndarray] = []  # indices of curve points (or -1 for synthetic points)
    seg_move: list[np.ndarray] = []
    seg_region: list[np.ndarray] = []
    seg_curve: list[np.ndarray] = []
    synth_cc: list[np.ndarray] = []  # (k, 3) synthetic cc
    synth_n: list[np.ndarray] = []
    synth_b: list[np.ndarray] = []
    synth_g: list[np.ndarray] = []
    synth_kind: list[np.ndarray] = []  # 0: on-surface link point, 1: clearance point (normal = axis)
    curve_rows = []
    n_out = 0
    n_synth = 0

    def add_synth(cc, nrm, b, g, kind, move, region):
        nonlocal n_out, n_synth
        k = cc.shape[0]
        synth_cc.append(cc)
        synth_n.append(nrm)
        synth_b.append(np.broadcast_to(b, (k,)).astype(np.float64))
        synth_g.append(np.broadcast_to(g, (k,)).astype(np.float64))
        synth_kind.append(np.full(k, kind, dtype=np.uint8))
        seg_idx.append(-1 - (n_synth + np.arange(k)))
        seg_move.append(np.full(k, move, dtype=np.uint8))
        seg_region.append(np.full(k, region, dtype=np.int32))
        seg_curve.append(np.full(k, -1, dtype=np.int32))
        n_synth += k
        n_out += k

    approach_mm = config.planner.approach_mm

    def approach_points(tip, axis):
        """Traverse above the start, then rapid down to approach_mm above it (placed again after lifting)."""
        return np.array([[tip[0], tip[1], z_clear], [tip[0], tip[1], tip[2] + approach_mm]])

    xyz = curves.xyz
    prev_pt = None  # (xyz, gamma, beta, region) of the last path point
    prev_pt_normal = None  # (normal,) of the last path point
    g_pts = np.asarray(gamma, dtype=np.float64)
    # fill fully free curves with a neighbour's value later; use 0 for now where NaN
    # visiting order: groups of (region, band) in nesting order; inside a group the
    # curve nearest to the current end comes next (vectorised over the group's points)
    kk = key[order]
    cut = np.nonzero(np.any(kk[1:] != kk[:-1], axis=1))[0] + 1
    groups_ = np.split(order, cut)
    out_curve_id = 0

    def visiting():
        for grp in groups_:
            left = list(grp)
            while left:
                if prev_pt is None or len(left) == 1:
                    yield left.pop(0)
                    continue
                starts = curves.start[left]
                counts = curves.count[left]
                pts = np.concatenate([np.arange(a, a + b) for a, b in zip(starts, counts)])
                d = np.hypot(xyz[pts, 0] - prev_pt[0][0], xyz[pts, 1] - prev_pt[0][1])
                best = np.minimum.reduceat(d, np.cumsum(counts) - counts)
                yield left.pop(int(np.argmin(best)))

    for c0 in visiting():
        s, n = int(curves.start[c0]), int(curves.count[c0])
        idx = np.arange(s, s + n)
        region = int(curves.region[c0])
        beta = float(beta_of_region[region])
        if curves.closed[c0]:
            area = _signed_area(xyz[idx, 0], xyz[idx, 1])
            if (area < 0) == (config.planner.direction == "ccw"):
                idx = idx[::-1]
            if prev_pt is not None:
                j = int(np.argmin(np.linalg.norm(xyz[idx, :2] - prev_pt[0][:2], axis=1)))
                idx = np.roll(idx, -j)
            idx = np.concatenate([idx, idx[:1]])
        elif prev_pt is not None:
            d_first = np.linalg.norm(xyz[idx[0], :2] - prev_pt[0][:2])
            d_last = np.linalg.norm(xyz[idx[-1], :2] - prev_pt[0][:2])
            if d_last < d_first:
                idx = idx[::-1]
        first = idx[0]
        g_first = g_pts[first] if np.isfinite(g_pts[first]) else (prev_pt[1] if prev_pt is not None else 0.0)
        # --- link from the previous end to this start
        if prev_pt is None:
            tip_axis = tool_axis(np.array([beta]), np.array([g_first]))[0]
            tip = xyz[first] + R * np.asarray(curves.normal[first]) - R * tip_axis
            add_synth(approach_points(tip, tip_axis), np.stack([tip_axis, tip_axis]), beta, g_first, 1, RAPID, -1)
        else:
            p_xyz, p_g, p_b, p_region = prev_pt
            dxy = np.linalg.norm(xyz[first, :2] - p_xyz[:2])
            feed_link = False
            if p_region == region and dxy <= max_link:
                k = max(2, int(np.ceil(dxy * res)) + 1)
                t = np.linspace(0.0, 1.0, k)[1:-1]
                lx = p_xyz[0] + (xyz[first, 0] - p_xyz[0]) * t
                ly = p_xyz[1] + (xyz[first, 1] - p_xyz[1]) * t
                lr, lc = zm.pixel_of(lx, ly)
                h, w = labels.shape
                ri = np.clip(np.rint(lr).astype(np.int64), 0, h - 1)
                ci = np.clip(np.rint(lc).astype(np.int64), 0, w - 1)
                r0 = np.clip(np.floor(lr).astype(np.int64), 0, h - 2)
                c0_ = np.clip(np.floor(lc).astype(np.int64), 0, w - 2)
                inside = np.all(
                    (labels[ri, ci] == region)
                    & (labels[r0, c0_] == region)
                    & (labels[r0 + 1, c0_] == region)
                    & (labels[r0, c0_ + 1] == region)
                    & (labels[r0 + 1, c0_ + 1] == region)
                )
                if inside:
                    feed_link = True
                    if t.size:  # heights and normals are looked up for all links at once below
                        lg = _interp_angle(p_g, g_first, t)
                        nan = np.full(t.size, np.nan)
                        add_synth(np.stack([lx, ly, nan], 1), np.stack([nan, nan, nan], 1), beta, lg, 0, LINK, region)
            if not feed_link:
                p_axis = tool_axis(np.array([p_b]), np.array([p_g]))[0]
                n_prev = prev_pt_normal[0]
                p_tip = p_xyz + R * n_prev - R * p_axis
                add_synth(np.array([[p_tip[0], p_tip[1], z_clear]]), p_axis[None], p_b, p_g, 1, RAPID, -1)
                q_axis = tool_axis(np.array([beta]), np.array([g_first]))[0]
                q_tip = xyz[first] + R * curves.normal[first] - R * q_axis
                add_synth(approach_points(q_tip, q_axis), np.stack([q_axis, q_axis]), beta, g_first, 1, RAPID, -1)
        # --- the curve itself: first point reached by the link (feed), the rest cut
        mv = np.full(idx.shape[0], CUT, dtype=np.uint8)
        mv[0] = LINK
        seg_idx.append(idx)
        seg_move.append(mv)
        seg_region.append(np.full(idx.shape[0], region, dtype=np.int32))
        seg_curve.append(np.full(idx.shape[0], out_curve_id, dtype=np.int32))
        row = (out_curve_id, region, n_out, idx.shape[0], float(curves.level_px[c0]), bool(curves.closed[c0]))
        curve_rows.append(row)
        n_out += idx.shape[0]
        out_curve_id += 1
        last = idx[-1]
        g_last = g_pts[last] if np.isfinite(g_pts[last]) else g_first
        prev_pt = (xyz[last], g_last, beta, region)
        prev_pt_normal = (curves.normal[last],)
    # final retract
    p_xyz, p_g, p_b, _ = prev_pt
    p_axis = tool_axis(np.array([p_b]), np.array([p_g]))[0]
    p_tip = p_xyz + R * prev_pt_normal[0] - R * p_axis
    add_synth(np.array([[p_tip[0], p_tip[1], z_clear]]), p_axis[None], p_b, p_g, 1, RAPID, -1)

    # ---- assemble
    # the first synthetic point (approach) was added before any curve: order pieces as appended
    idx_all = np.concatenate(seg_idx)
    move = np.concatenate(seg_move)
    region_id = np.concatenate(seg_region)
    curve_id = np.concatenate(seg_curve)
    s_cc = np.concatenate(synth_cc)
    s_n = np.concatenate(synth_n)
    s_b = np.concatenate(synth_b)
    s_g = np.concatenate(synth_g)
    s_kind = np.concatenate(synth_kind)
    on = s_kind == 0
    if on.any():
        lr, lc = zm.pixel_of(s_cc[on, 0], s_cc[on, 1])
        s_cc[on, 2] = bilinear(zm.z, lr, lc)
        s_n[on] = normals(bilinear(diffs.gx, lr, lc), bilinear(diffs.gy, lr, lc))
    is_curve = idx_all >= 0
    ci = np.where(is_curve, idx_all, 0)
    si = np.where(is_curve, 0, -1 - idx_all)
    cc = np.where(is_curve[:, None], xyz[ci], s_cc[si])
    b = np.where(is_curve, beta_of_region[np.maximum(region_id, 0)], s_b[si])
    g = np.where(is_curve, g_pts[ci], s_g[si])
    # C where the whole curve was free: hold the previous value along the path
    bad = ~np.isfinite(g)
    if bad.any():
        idx = np.where(~bad, np.arange(g.shape[0]), 0)
        idx = np.maximum.accumulate(idx)
        g = np.where(bad, g[idx], g)
        g = np.where(np.isfinite(g), g, 0.0)
    axis = tool_axis(b, g)
    nrm = np.where(is_curve[:, None], curves.normal[ci], s_n[si])
    clear = ~is_curve & (s_kind[si] == 1)
    nrm = np.where(clear[:, None], axis, nrm)
    on_surface = is_curve | (s_kind[si] == 0)
    cc, nrm, n_lifted = lift_gouges(zm, cc, nrm, on_surface, radius_mm=R)
    # approach points go approach_mm straight above the (lifted) plunge target: a
    # vertical move over a height field cannot collide
    plunge = np.nonzero((move[1:] == LINK) & (move[:-1] == RAPID))[0] + 1
    if plunge.size:
        tip_t = cc[plunge] + R * nrm[plunge] - R * axis[plunge]
        cc[plunge - 1] = tip_t + np.array([0.0, 0.0, approach_mm])
        above = plunge - 2
        ok = above >= 0
        cc[above[ok], 0] = tip_t[ok, 0]
        cc[above[ok], 1] = tip_t[ok, 1]
    table = np.array(curve_rows, dtype=CURVE_DTYPE)
    tp = Toolpath.build(
        cc=cc,
        normal=nrm,
        axis=axis,
        move=move,
        radius_mm=R,
        machine=config.machine,
        b_rad=b,
        c_rad=g,
        region_id=region_id,
        curve_id=curve_id,
        curves=table,
    )
    tp.n_lifted = n_lifted  # type: ignore[attr-defined]
    return tp
