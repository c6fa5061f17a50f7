"""Linking CC curves into one tool path (SPEC 2.8).

Regions are machined in order of their B angle (ascending, so the B axis
moves monotonically and travels max(beta) - min(beta) in all). Inside a
region the curves go in nesting order (ascending level of the distance
field: outermost first); the coverage contours between two levels join the
lower level's band, and inside a band the curve nearest to the current end
comes next (``kernels/visit.py``; distances within ``TIE_MM`` are a tie,
which goes to the first in order). Each closed curve starts at its point nearest to the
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

from .arrays import concat_ranges, run_offsets
from .config import Config
from .curves import CCCurves, bilinear_many
from .gouge import lift_gouges, surface_top
from .inclination import Differentials, normals
from .machine import tool_axis
from .toolpath import CURVE_DTYPE, CUT, LINK, RAPID, Toolpath
from .zmap import ZMap


#: horizontal distances (mm) closer than this are a tie, which goes to the first in order
TIE_MM = 1e-9


def signed_areas(curves: CCCurves) -> np.ndarray:
    """Shoelace area of every curve's XY polygon (mm^2, > 0 counter-clockwise seen from +Z), (K,) float64."""
    n = np.asarray(curves.count, dtype=np.int64)
    out = np.zeros(n.shape[0])
    ok = n > 0
    if not ok.any():
        return out
    n, st = n[ok], np.asarray(curves.start, dtype=np.int64)[ok]
    cs = np.cumsum(n) - n
    idx = concat_ranges(st, n)  # every curve's points, curve after curve
    nxt = np.arange(1, idx.shape[0] + 1)
    nxt[cs + n - 1] = cs  # cyclic within each curve
    x, y = curves.xyz[idx, 0], curves.xyz[idx, 1]
    out[ok] = 0.5 * np.add.reduceat(x * y[nxt] - x[nxt] * y, cs)
    return out


def _interp_angle(a: float, b: float, t: np.ndarray) -> np.ndarray:
    d = (b - a + np.pi) % (2 * np.pi) - np.pi
    return a + d * t


def _visit(curves: CCCurves, order: np.ndarray, group_start: np.ndarray, ccw: bool):
    """Visiting order and each curve's point order.

    order : (K,) curves sorted into groups, group g = order[group_start[g]:
    group_start[g + 1]]. Returns visit (K,) int64, reverse (K,) bool and
    shift (K,) int64 (see ``kernels.visit.visit_order``). On the CPU the
    Taichi kernel walks the order in one thread; on a GPU, where one thread
    is slow, :func:`_visit_numpy` takes the same decisions.
    """
    from . import runtime
    from .kernels import visit as kv

    runtime.ensure_init()
    closed = np.asarray(curves.closed, dtype=bool)
    flip = closed & ((signed_areas(curves) < 0) == ccw)
    if runtime.is_gpu():
        return _visit_numpy(curves, order, group_start, flip)
    k = int(order.shape[0])
    visit = np.empty(k, dtype=np.int32)
    reverse = np.empty(k, dtype=np.uint8)
    shift = np.empty(k, dtype=np.int32)
    kv.visit_order(np.ascontiguousarray(curves.xyz, dtype=np.float64), np.ascontiguousarray(curves.start, dtype=np.int32),
                   np.ascontiguousarray(curves.count, dtype=np.int32), closed.astype(np.uint8), flip.astype(np.uint8),
                   np.ascontiguousarray(order, dtype=np.int32), np.ascontiguousarray(group_start, dtype=np.int32),
                   TIE_MM, np.empty(k), np.empty(k, dtype=np.uint8), visit, reverse, shift)
    return visit.astype(np.int64), reverse.view(bool), shift.astype(np.int64)


def _visit_numpy(curves: CCCurves, order: np.ndarray, group_start: np.ndarray, flip: np.ndarray):
    """:func:`_visit` in numpy, one curve at a time, vectorised over each group's points (flip: (K,) bool)."""
    xy = np.asarray(curves.xyz, dtype=np.float64)[:, :2]
    start = np.asarray(curves.start, dtype=np.int64)
    count = np.asarray(curves.count, dtype=np.int64)
    closed = np.asarray(curves.closed, dtype=bool)
    k_all = int(order.shape[0])
    visit = np.empty(k_all, dtype=np.int64)
    reverse = np.zeros(k_all, dtype=bool)
    shift = np.zeros(k_all, dtype=np.int64)
    pe = None  # the previous end, a point
    v = 0
    for g in range(group_start.shape[0] - 1):  # a loop over groups and curves: each start needs the last end
        grp = np.asarray(order[group_start[g]:group_start[g + 1]], dtype=np.int64)
        m = grp.shape[0]
        if m == 0:
            continue
        cnt = count[grp]
        pts = concat_ranges(start[grp], cnt)
        heads = np.cumsum(cnt) - cnt
        left = np.ones(m, dtype=bool)
        for n_left in range(m, 0, -1):
            if pe is None or n_left == 1:
                t = int(np.argmax(left))
            else:
                best = np.minimum.reduceat(np.hypot(xy[pts, 0] - pe[0], xy[pts, 1] - pe[1]), heads)
                best = np.where(left, best, np.inf)
                t = int(np.flatnonzero(best <= best.min() + TIE_MM)[0])
            left[t] = False
            c = int(grp[t])
            s, n = int(start[c]), int(count[c])
            j, rev = 0, False
            if closed[c]:
                rev = bool(flip[c])
                if pe is not None:
                    idx = np.arange(s, s + n)[::-1] if rev else np.arange(s, s + n)
                    d = np.hypot(xy[idx, 0] - pe[0], xy[idx, 1] - pe[1])
                    j = int(np.flatnonzero(d <= d.min() + TIE_MM)[0])
                q = j
            else:
                if pe is not None:
                    d_first = np.hypot(xy[s, 0] - pe[0], xy[s, 1] - pe[1])
                    d_last = np.hypot(xy[s + n - 1, 0] - pe[0], xy[s + n - 1, 1] - pe[1])
                    rev = bool(d_last < d_first - TIE_MM)
                q = n - 1
            visit[v], reverse[v], shift[v] = c, rev, j
            pe = xy[s + (n - 1 - q if rev else q)]
            v += 1
    return visit, reverse, shift


def point_orders(curves: CCCurves, visit: np.ndarray, reverse: np.ndarray, shift: np.ndarray):
    """Point indices of the visited curves in cutting order, flat, and each curve's length (K,) int64.

    Curve v runs through start + q, q = (p + shift) mod n for p = 0 .. n - 1,
    q -> n - 1 - q where ``reverse``; a closed curve repeats its first point.
    """
    s = np.asarray(curves.start, dtype=np.int64)[visit]
    n = np.asarray(curves.count, dtype=np.int64)[visit]
    length = n + np.asarray(curves.closed, dtype=bool)[visit]
    p = run_offsets(length)
    nn = np.repeat(n, length)
    q = (p + np.repeat(shift, length)) % nn
    q = np.where(np.repeat(reverse, length), nn - 1 - q, q)
    return np.repeat(s, length) + q, length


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

    The visiting order and each curve's start are found curve by curve (each
    depends on the previous end); the links between consecutive curves (feed
    or retract, their samples, heights and axes) are then built for all
    links at once. ``tpath._reference.link_toolpath_reference`` is the
    curve-by-curve twin the tests compare with.
    """
    R = config.tool.radius_mm
    ds = config.tool.step_mm
    max_link = 2.0 * ds if config.planner.max_link_mm is None else config.planner.max_link_mm
    zmax = surface_top(zm)  # the highest surface point
    z_clear = zmax + config.planner.clearance_mm
    res = zm.resolution
    approach_mm = config.planner.approach_mm

    K = curves.n_curves
    if K == 0:
        return Toolpath.empty()
    beta_of_region = np.asarray(beta_of_region, dtype=np.float64)
    # nesting band of each curve: regular level i and the coverage contours between
    # levels i and i + 1 share band i; bands go outermost first
    step = np.asarray(step_px_of_region, dtype=np.float64)[curves.region]
    band = np.floor(curves.level_px / np.maximum(step, 1e-9) - 0.5 + 1e-9).astype(np.int64)
    order = np.lexsort((curves.level_px, band, curves.region, beta_of_region[curves.region]))
    kk = np.stack([curves.region, band], 1)[order]
    group_start = np.concatenate([[0], np.nonzero(np.any(kk[1:] != kk[:-1], axis=1))[0] + 1, [K]])
    vc, reverse, shift = _visit(curves, order, group_start, config.planner.direction == "ccw")
    flat, length = point_orders(curves, vc, reverse, shift)
    flat_start = np.cumsum(length) - length

    xyz = curves.xyz
    cn = curves.normal
    g_pts = np.asarray(gamma, dtype=np.float64)
    first = flat[flat_start]
    last = flat[flat_start + length - 1]
    region = curves.region[vc].astype(np.int64)
    beta = beta_of_region[region]
    # C at each curve's ends: a free (NaN) value holds the previous one along the path
    gf_raw, gl_raw = g_pts[first].tolist(), g_pts[last].tolist()
    g_first, g_last = np.empty(K), np.empty(K)
    held = 0.0
    for i in range(K):
        gf = gf_raw[i] if gf_raw[i] == gf_raw[i] else held
        gl = gl_raw[i] if gl_raw[i] == gl_raw[i] else gf
        g_first[i], g_last[i], held = gf, gl, gl

    # ---- links i - 1 -> i, i = 1..K-1, all at once
    p, q = last[:-1], first[1:]
    dx, dy = xyz[q, 0] - xyz[p, 0], xyz[q, 1] - xyz[p, 1]
    dxy = np.sqrt(dx * dx + dy * dy)
    cand = (region[:-1] == region[1:]) & (dxy <= max_link)
    n_int = np.where(cand, np.maximum(2, np.ceil(dxy * res).astype(np.int64) + 1) - 2, 0)
    s_link = np.repeat(np.arange(K - 1), n_int)  # link of each interior sample
    s_j = run_offsets(n_int) + 1
    t = s_j * (1.0 / (n_int[s_link] + 1))  # np.linspace(0, 1, k)[1:-1], k = n_int + 2
    lx = xyz[p[s_link], 0] + dx[s_link] * t
    ly = xyz[p[s_link], 1] + dy[s_link] * t
    lr, lc = zm.pixel_of(lx, ly)
    h, w = labels.shape
    ri = np.clip(np.rint(lr).astype(np.int64), 0, h - 1)
    ci = np.clip(np.rint(lc).astype(np.int64), 0, w - 1)
    r0 = np.clip(np.floor(lr).astype(np.int64), 0, h - 2)
    c0 = np.clip(np.floor(lc).astype(np.int64), 0, w - 2)
    reg_s = region[1:][s_link]
    ok = (
        (labels[ri, ci] == reg_s)
        & (labels[r0, c0] == reg_s)
        & (labels[r0 + 1, c0] == reg_s)
        & (labels[r0, c0 + 1] == reg_s)
        & (labels[r0 + 1, c0 + 1] == reg_s)
    )
    n_bad = np.bincount(s_link[~ok], minlength=K - 1)
    feed = cand & (n_bad == 0)  # a feed link over the surface, else retract and approach

    # ---- synthetic points in path order: first approach (2), each link (its samples or 3), final retract (1)
    piece = np.where(feed, n_int, 3)
    off = 2 + np.cumsum(piece) - piece  # first synthetic row of link i - 1 -> i
    n_synth = 2 + int(piece.sum()) + 1
    s_cc = np.full((n_synth, 3), np.nan)
    s_n = np.full((n_synth, 3), np.nan)
    s_b = np.empty(n_synth)
    s_g = np.empty(n_synth)
    s_kind = np.ones(n_synth, dtype=np.uint8)  # 0: on-surface link point, 1: clearance point (normal = axis)
    s_move = np.full(n_synth, RAPID, dtype=np.uint8)
    s_region = np.full(n_synth, -1, dtype=np.int32)
    fs = feed[s_link]  # samples of feed links
    rows = off[s_link[fs]] + s_j[fs] - 1
    s_cc[rows, 0], s_cc[rows, 1] = lx[fs], ly[fs]
    s_b[rows] = beta[1:][s_link[fs]]
    a_g, b_g = g_last[:-1][s_link[fs]], g_first[1:][s_link[fs]]
    s_g[rows] = _interp_angle(a_g, b_g, t[fs])
    s_kind[rows] = 0
    s_move[rows] = LINK
    s_region[rows] = reg_s[fs]
    # retracts: from the end of curve i - 1 for every retracting link, and after the last curve
    ret = np.nonzero(~feed)[0]
    ret_from = np.concatenate([ret, [K - 1]])
    ret_row = np.concatenate([off[ret], [n_synth - 1]])
    p_axis = tool_axis(beta[ret_from], g_last[ret_from])
    p_tip = xyz[last[ret_from]] + R * cn[last[ret_from]] - R * p_axis
    s_cc[ret_row] = np.stack([p_tip[:, 0], p_tip[:, 1], np.full(ret_row.shape[0], z_clear)], 1)
    s_n[ret_row] = p_axis
    s_b[ret_row] = beta[ret_from]
    s_g[ret_row] = g_last[ret_from]
    # approaches: traverse above the start, then rapid to approach_mm above it, for the
    # first curve and after every retract (placed again after lifting, below)
    app_to = np.concatenate([[0], ret + 1])
    app_row = np.concatenate([[0], off[ret] + 1])
    q_axis = tool_axis(beta[app_to], g_first[app_to])
    q_tip = xyz[first[app_to]] + R * cn[first[app_to]] - R * q_axis
    for k_row, z_col in ((0, np.full(app_to.shape[0], z_clear)), (1, q_tip[:, 2] + approach_mm)):
        r_ = app_row + k_row
        s_cc[r_] = np.stack([q_tip[:, 0], q_tip[:, 1], z_col], 1)
        s_n[r_] = q_axis
        s_b[r_] = beta[app_to]
        s_g[r_] = g_first[app_to]

    # ---- assemble: before curve i its synthetic piece (negative ids), then its points
    pre_start = np.concatenate([[0], off])
    pre_len = np.concatenate([[2], piece])
    # pieces 2i: the synthetic points -1 - pre_start[i] - t; pieces 2i + 1: curve i's points; then the last
    lens = np.stack([pre_len, length], 1).ravel()
    piece_of = np.repeat(np.arange(2 * K), lens)  # the piece of every output row
    t_in = run_offsets(lens)
    i_of = piece_of // 2
    idx_all = np.concatenate([
        np.where(piece_of % 2 == 0, -1 - pre_start[i_of] - t_in,
                 flat[np.minimum(flat_start[i_of] + t_in, flat.shape[0] - 1)]),
        [-n_synth],
    ]).astype(np.int64)
    is_curve = idx_all >= 0
    n_pts = idx_all.shape[0]
    curve_start = np.cumsum(pre_len) + np.concatenate([[0], np.cumsum(length)[:-1]])  # path index of each curve's first point
    owner = np.full(n_pts, -1, dtype=np.int64)  # visiting number of the curve a point belongs to
    owner[is_curve] = np.repeat(np.arange(K), length)
    ci_ = np.where(is_curve, idx_all, 0)
    si = np.where(is_curve, 0, -1 - idx_all)
    move = np.where(is_curve, CUT, s_move[si]).astype(np.uint8)
    move[curve_start] = LINK  # the first point of a curve is reached by the link
    region_id = np.where(is_curve, region[np.maximum(owner, 0)], s_region[si]).astype(np.int32)
    curve_id = owner.astype(np.int32)
    table = np.zeros(K, dtype=CURVE_DTYPE)
    table["curve_id"] = np.arange(K)
    table["region_id"] = region
    table["start"] = curve_start
    table["count"] = length
    table["level_px"] = curves.level_px[vc]
    table["closed"] = curves.closed[vc]

    on = s_kind == 0
    if on.any():
        lr, lc = zm.pixel_of(s_cc[on, 0], s_cc[on, 1])
        zg = bilinear_many((zm.z, diffs.gx, diffs.gy), lr, lc)
        s_cc[on, 2] = zg[0]
        s_n[on] = normals(zg[1], zg[2])
    cc = np.where(is_curve[:, None], xyz[ci_], s_cc[si])
    b = np.where(is_curve, beta_of_region[np.maximum(region_id, 0)], s_b[si])
    g = np.where(is_curve, g_pts[ci_], s_g[si])
    nrm = np.where(is_curve[:, None], cn[ci_], s_n[si])
    clear = ~is_curve & (s_kind[si] == 1)
    on_surface = is_curve | (s_kind[si] == 0)
    return finish_path(zm, config, cc=cc, normal=nrm, b=b, g=g, clear=clear, on_surface=on_surface, move=move,
                       region_id=region_id, curve_id=curve_id, curves=table)


def finish_path(zm: ZMap, config: Config, *, cc, normal, b, g, clear, on_surface, move, region_id, curve_id,
                curves) -> Toolpath:
    """The common end of linking: C held where free, axes, gouge lifting, vertical approaches, the Toolpath.

    cc, normal : (N, 3); b, g : (N,) rad (g NaN where a whole curve was
    free); clear : (N,) bool, clearance points (their normal becomes the
    axis); on_surface : (N,) bool, points the drop-cutter checks; move,
    region_id, curve_id : (N,); curves : the CURVE_DTYPE table.
    """
    R = config.tool.radius_mm
    approach_mm = config.planner.approach_mm
    # C where the whole curve was free: hold the previous value along the path
    bad = ~np.isfinite(g)
    if bad.any():
        idx = np.where(~bad, np.arange(g.shape[0]), 0)
        idx = np.maximum.accumulate(idx)
        g = np.where(bad, g[idx], g)
        g = np.where(np.isfinite(g), g, 0.0)
    axis = tool_axis(b, g)
    nrm = np.where(clear[:, None], axis, normal)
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
        curves=curves,
    )
    tp.n_lifted = int(n_lifted)
    from .chords import thin_and_refine

    return thin_and_refine(zm, tp, config)  # thinned, then no chord gouges
