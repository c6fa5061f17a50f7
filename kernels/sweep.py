"""Ball sweep on a Z-map: the lower envelope of balls (SPEC 3, scallop and gouge check).

Algorithm: parallel over ball samples (centres ``c`` in WCS mm, radius R).
Each ball visits the pixels of its footprint, the pixel centres p with
horizontal distance ``d = |p - c|_xy <= R``, and lowers the machined height
there to the bottom of the ball above p:

    machined[iy, ix] = min over balls of (c_z - sqrt(R^2 - d^2))

with ``ti.atomic_min`` (``sweep_balls``, a thread per ball: the GPU's
kernel). On the CPU, ``sweep_bands`` runs a thread per band of
``BAND_ROWS`` rows over the balls the host binned to that band, and stores
the minimum without atomics; both give the same image. The footprint's
pixel range is conservative (the rows of the disc's bounding box, on each
row the columns of the disc's chord, both one pixel wider on each side and
clipped to the image) and the disc test ``d^2 <= R^2`` decides; the box
bounds are clamped in float before the cast to int, so balls far outside
the image cost nothing. A pixel is read before it is written so that most
ball/pixel pairs that cannot lower the value skip the store (and the
square root, ``ball.may_exceed``). Min is order independent: the result
does not depend on thread order.

Precision: geometry in float64 (pixel centre ``x0 + (ix + 0.5)/res``, the
same expression as ``tpath.zmap.ZMap.xy_of``), the height rounded once to
float32. ``machined`` must be filled with ``EMPTY`` (+3e38) first; pixels no
ball reaches keep it. Checked on x64 (CPU).
"""

import taichi as ti

from .ball import fill_centres, may_exceed

EMPTY = 3.0e38
BAND_ROWS = 16  # rows per band of sweep_bands


@ti.func
def _ball(centres: ti.template(), b: ti.i32, radius: ti.f64, r2: ti.f64, x0: ti.f64, y0: ti.f64, res: ti.f64,
          machined: ti.template(), xs: ti.template(), ys: ti.template(), ra: ti.i32, rb: ti.i32,
          atomic: ti.template()):
    """Lower ``machined`` by ball b on its rows within ra..rb (atomically when ``atomic``)."""
    h = machined.shape[0]
    w = machined.shape[1]
    cx = centres[b, 0]
    cy = centres[b, 1]
    cz = centres[b, 2]
    # pixel index of a coordinate: (x - x0) * res - 0.5; widen by one pixel
    flo_r = ti.max(-1.0, ti.min(ti.cast(h, ti.f64), ti.floor((cy - radius - y0) * res - 0.5) - 1.0))
    fhi_r = ti.max(-1.0, ti.min(ti.cast(h, ti.f64), ti.ceil((cy + radius - y0) * res - 0.5) + 1.0))
    r_lo = ti.max(ra, ti.cast(flo_r, ti.i32))
    r_hi = ti.min(rb, ti.cast(fhi_r, ti.i32))
    for iy in range(r_lo, r_hi + 1):
        dy = ys[iy] - cy
        dy2 = dy * dy
        if dy2 <= r2:
            # the chord of the disc on this row, widened by one pixel
            half = ti.sqrt(r2 - dy2)
            flo_c = ti.max(-1.0, ti.min(ti.cast(w, ti.f64), ti.floor((cx - half - x0) * res - 0.5) - 1.0))
            fhi_c = ti.max(-1.0, ti.min(ti.cast(w, ti.f64), ti.ceil((cx + half - x0) * res - 0.5) + 1.0))
            c_lo = ti.max(0, ti.cast(flo_c, ti.i32))
            c_hi = ti.min(w - 1, ti.cast(fhi_c, ti.i32))
            for ix in range(c_lo, c_hi + 1):
                dx = xs[ix] - cx
                d2 = dx * dx + dy2
                if d2 <= r2:
                    q = r2 - d2
                    m = machined[iy, ix]
                    if may_exceed(ti.cast(m, ti.f64), q, cz):  # else m + sqrt(q) < cz: the bottom is above m
                        v = ti.cast(cz - ti.sqrt(q), ti.f32)
                        if v < m:
                            if ti.static(atomic):
                                ti.atomic_min(machined[iy, ix], v)
                            else:
                                machined[iy, ix] = v


@ti.kernel
def sweep_balls(
    centres: ti.types.ndarray(dtype=ti.f64, ndim=2),
    radius: ti.f64,
    x0: ti.f64,
    y0: ti.f64,
    res: ti.f64,
    machined: ti.types.ndarray(dtype=ti.f32, ndim=2),
    xs: ti.types.ndarray(dtype=ti.f64, ndim=1),
    ys: ti.types.ndarray(dtype=ti.f64, ndim=1),
):
    """Lower ``machined`` (H, W) float32 mm by every ball of ``centres`` (N, 3) float64 mm.

    xs (W,), ys (H,) float64 scratch: filled here with the pixel centres
    (mm), so a pixel looks its centre up instead of dividing by the
    resolution. A pixel whose height the ball surely cannot lower
    (``ball.may_exceed``) skips the square root.
    """
    h = machined.shape[0]
    r2 = radius * radius
    fill_centres(xs, ys, x0, y0, res)
    for b in range(centres.shape[0]):
        _ball(centres, b, radius, r2, x0, y0, res, machined, xs, ys, 0, h - 1, True)


@ti.kernel
def sweep_bands(
    centres: ti.types.ndarray(dtype=ti.f64, ndim=2),
    radius: ti.f64,
    x0: ti.f64,
    y0: ti.f64,
    res: ti.f64,
    machined: ti.types.ndarray(dtype=ti.f32, ndim=2),
    xs: ti.types.ndarray(dtype=ti.f64, ndim=1),
    ys: ti.types.ndarray(dtype=ti.f64, ndim=1),
    band_rows: ti.i32,
    band_start: ti.types.ndarray(dtype=ti.i64, ndim=1),
    band_balls: ti.types.ndarray(dtype=ti.i32, ndim=1),
    rep: ti.i32,
):
    """:func:`sweep_balls` by bands of ``band_rows`` rows, each band in one thread: no atomics.

    band_start (n_bands + 1,) int64 and band_balls: the balls whose rows may
    reach each band (a superset is fine: each ball's rows are cut to the
    band here). rep : ``tpath.runtime.loop_rep()`` (one band per task).
    Every (ball, pixel) pair gets the same value as in :func:`sweep_balls`
    and the minimum does not depend on order, so the image is the same.
    """
    h = machined.shape[0]
    r2 = radius * radius
    fill_centres(xs, ys, x0, y0, res)
    for t in range((band_start.shape[0] - 1) * rep):
        if t % rep != 0:
            continue
        bnd = t // rep
        ra = bnd * band_rows
        rb = ti.min(ra + band_rows, h) - 1
        k = band_start[bnd]
        while k < band_start[bnd + 1]:  # int64 index (a while loop: range() would be int32)
            _ball(centres, band_balls[k], radius, r2, x0, y0, res, machined, xs, ys, ra, rb, False)
            k += 1


# -- the exact sweep: capsules ---------------------------------------------------------
#: columns of a segment row (``tpath.verify.segments``): 0-5 the two ball centres A, B (mm), 6-7 the
#: unit xy direction (ux, uy), 8 the xy length (mm), 9-10 sin and cos of the segment's elevation,
#: 11-12 how far (mm) the gate reaches past A and past B for the end balls, 13-15 and 16-18 the
#: outer directions u_in - u_out of the turns at A and at B (zero at a free end), 19-20 1 / ux and
#: 1 / uy (0 where |ux|, |uy| <= 1e-12)
SEG_COLUMNS = 21
#: below this cos(elevation) a segment is treated as vertical: its capsule is its two end balls
CMIN = 1.0e-7
#: the gates' slack (mm) for rounding
GATE_SLACK = 1.0e-6
#: a pixel whose lowest point's foot lies this far (mm, in xy) inside its segment takes the
#: cylinder's height without the end balls (they lie at least ~1e-9 mm higher there)
SLAB_MARGIN = 1.0e-4


@ti.func
def capsule_value(g: ti.template(), px: ti.f64, py: ti.f64, radius: ti.f64, r2: ti.f64) -> ti.f64:
    """Lowest point (mm) of the capsule of a segment (its row g, the ball swept along it) at (px, py); 2 EMPTY if it misses.

    min(ball A, ball B, the cylinder's lower surface where the foot of its lowest point lies on
    the segment): with s, d the coordinates of (px, py) - A along and across the xy direction,
    a = sqrt(R^2 - d^2), the lowest cylinder point is A_z + sin * w / cos - a cos with
    w = s - a sin in [0, L_xy] (its foot t = w / cos).
    """
    ax = g[0]
    ay = g[1]
    dx = px - ax
    dy = py - ay
    v = ti.cast(EMPTY, ti.f64) * 2.0
    qa = dx * dx + dy * dy
    if qa <= r2:
        v = g[2] - ti.sqrt(r2 - qa)
    dxb = px - g[3]
    dyb = py - g[4]
    qb = dxb * dxb + dyb * dyb
    if qb <= r2:
        v = ti.min(v, g[5] - ti.sqrt(r2 - qb))
    c = g[10]
    if c >= CMIN:
        ux = g[6]
        uy = g[7]
        s = dx * ux + dy * uy
        d = dy * ux - dx * uy
        q = r2 - d * d
        if q >= 0.0:
            a = ti.sqrt(q)
            sn = g[9]
            w = s - a * sn
            if w >= 0.0 and w <= g[8]:
                v = ti.min(v, g[2] + sn * w / c - a * c)
    return v


@ti.func
def _interval(lo: ti.f64, hi: ti.f64, off: ti.f64, slope: ti.f64, inv: ti.f64, a: ti.f64, b: ti.f64):
    """Cut [lo, hi] to the x with a <= off + slope * x <= b, inv = 1 / slope (0 when |slope| <= 1e-12);
    an empty cut leaves lo > hi."""
    out_lo = lo
    out_hi = hi
    if inv != 0.0:
        x1 = (a - off) * inv
        x2 = (b - off) * inv
        out_lo = ti.max(out_lo, ti.min(x1, x2))
        out_hi = ti.min(out_hi, ti.max(x1, x2))
    elif off < a or off > b:
        out_lo = 1.0
        out_hi = -1.0
    return out_lo, out_hi


@ti.func
def _a_range(lo: ti.f64, hi: ti.f64, off: ti.f64, slope: ti.f64, r2: ti.f64):
    """(min, max) of a = sqrt(max(0, R^2 - d^2)) over d = off + slope * x, x in [lo, hi]."""
    d1 = off + slope * lo
    d2 = off + slope * hi
    dmin2 = ti.min(d1 * d1, d2 * d2)
    if d1 * d2 <= 0.0:
        dmin2 = 0.0
    dmax2 = ti.max(d1 * d1, d2 * d2)
    return ti.sqrt(ti.max(0.0, r2 - dmax2)), ti.sqrt(ti.max(0.0, r2 - dmin2))


@ti.func
def _outer(g: ti.template(), col: ti.template(), dx: ti.f64, dy: ti.f64, r2: ti.f64) -> ti.i32:
    """1 when the lowest point q of the end ball at (dx, dy) from it lies on the outer side of its
    turn, q . n >= 0 with n = g[col:col + 3], g a segment row (a rounding's width of slack)."""
    q = r2 - dx * dx - dy * dy
    out = 0
    if q >= 0.0:
        if dx * g[col] + dy * g[col + 1] - ti.sqrt(q) * g[col + 2] >= -1.0e-9:
            out = 1
    return out


@ti.func
def _free_b(g: ti.template()) -> ti.f64:
    """1.0 when the end B of segment row g is free (no turn there: its outer direction is zero), else 0.0."""
    out = 0.0
    if g[16] == 0.0 and g[17] == 0.0 and g[18] == 0.0:
        out = 1.0
    return out


@ti.func
def _span(g: ti.template(), radius: ti.f64, r2: ti.f64, off_s: ti.f64, slope_s: ti.f64, inv_s: ti.f64,
          off_d: ti.f64, slope_d: ti.f64, inv_d: ti.f64, lim: ti.f64):
    """The range of a free coordinate t (mm from A along a row or a column) where the gate of
    segment k may hold, with s = off_s + slope_s t and d = off_d + slope_d t (inv_* their
    reciprocals, 0 for a zero slope), with twice the slack."""
    lxy = g[8]
    sn = g[9]
    v0 = -g[11] - 2.0 * GATE_SLACK
    v1 = ti.max(ti.max(lxy, g[11]), lxy + _free_b(g) * g[12]) + 2.0 * GATE_SLACK
    rr = radius + 2.0 * GATE_SLACK
    lo, hi = _interval(-lim, lim, off_d, slope_d, inv_d, -rr, rr)
    lo, hi = _interval(lo, hi, off_s, slope_s, inv_s, v0 + ti.min(0.0, radius * sn), v1 + ti.max(0.0, radius * sn))
    if lo <= hi and radius * ti.abs(sn) > GATE_SLACK:  # a climbing segment: with the range of a over that span
        a_lo, a_hi = _a_range(lo, hi, off_d, slope_d, r2)
        lo, hi = _interval(lo, hi, off_s, slope_s, inv_s, v0 + ti.min(a_lo * sn, a_hi * sn),
                           v1 + ti.max(a_lo * sn, a_hi * sn))
    return lo, hi


@ti.func
def _pixel(g: ti.template(), iy: ti.i32, ix: ti.i32, radius: ti.f64, r2: ti.f64,
           machined: ti.template(), xs: ti.template(), ys: ti.template(), atomic: ti.template(),
           erase: ti.template(), flags: ti.template(), tile: ti.i32):
    """Lower pixel (iy, ix) by the capsule of segment k if the pixel is in its gate; with ``erase``, empty it
    instead where the capsule's value is not above it (and flag its tile of ``tile`` pixels in ``flags``)."""
    ux = g[6]
    uy = g[7]
    lxy = g[8]
    dx = xs[ix] - g[0]
    dy = ys[iy] - g[1]
    d = dy * ux - dx * uy
    q = r2 - d * d
    if q >= -2.0 * GATE_SLACK * radius:
        a = ti.sqrt(ti.max(q, 0.0))
        m = machined[iy, ix]
        if ti.min(g[2], g[5]) - a < ti.cast(m, ti.f64):  # else the capsule lies above m here
            ws = dx * ux + dy * uy - a * g[9]
            inside = ws >= -GATE_SLACK and ws <= lxy + GATE_SLACK
            if not inside:  # the zone of the end ball A (the turn into this segment), or of a free end B
                ea = g[11] + GATE_SLACK
                if ws >= -ea and ws <= ea:
                    inside = _outer(g, 13, dx, dy, r2) == 1
                if not inside and _free_b(g) == 1.0:
                    eb = g[12] + GATE_SLACK
                    if ws >= lxy - eb and ws <= lxy + eb:
                        inside = _outer(g, 16, xs[ix] - g[3], ys[iy] - g[4], r2) == 1
            if inside:
                vd = 0.0
                c = g[10]
                if c >= CMIN and q >= 0.0 and ws > SLAB_MARGIN and ws < lxy - SLAB_MARGIN:
                    # the lowest point's foot is well inside: the capsule's lowest is its cylinder's,
                    # capsule_value's expression (the end balls lie higher by more than rounding)
                    vd = g[2] + g[9] * ws / c - a * c
                else:
                    vd = capsule_value(g, xs[ix], ys[iy], radius, r2)
                v = ti.cast(vd, ti.f32)
                if ti.static(erase):
                    if v <= m:  # this capsule may be the pixel's lowest (the same value, the same bits)
                        machined[iy, ix] = ti.cast(EMPTY, ti.f32)
                        flags[iy // tile, ix // tile] = ti.u8(1)
                elif v < m:
                    if ti.static(atomic):
                        ti.atomic_min(machined[iy, ix], v)
                    else:
                        machined[iy, ix] = v


@ti.func
def _clip_index(t: ti.f64, o: ti.f64, res: ti.f64, n: ti.i32, up: ti.i32) -> ti.i32:
    """Index of the first (up = 1) or last (up = 0) pixel centre at or past / before coordinate t (mm)."""
    f = (t - o) * res - 0.5
    g = ti.floor(f)
    if up == 1:
        g = ti.ceil(f)
    return ti.cast(ti.max(-1.0, ti.min(ti.cast(n, ti.f64), g)), ti.i32)


@ti.func
def row_major(ux: ti.f64, uy: ti.f64) -> ti.i32:
    """1 when a segment of xy direction (ux, uy) goes by rows (it runs at least as much along x), else by columns.

    ``tpath.verify`` bins the first kind by bands of rows, the second by bands of columns."""
    out = 0
    if ti.abs(ux) >= ti.abs(uy):
        out = 1
    return out


@ti.func
def _capsule(seg: ti.template(), k: ti.i32, radius: ti.f64, r2: ti.f64, x0: ti.f64, y0: ti.f64, res: ti.f64,
             machined: ti.template(), xs: ti.template(), ys: ti.template(), ra: ti.i32, rb: ti.i32,
             ca: ti.i32, cb: ti.i32, atomic: ti.template(), erase: ti.template(), flags: ti.template(),
             tile: ti.i32, masked: ti.template() = False):
    """Lower ``machined`` by the capsule of segment k on the pixels of its gate, rows ra..rb, columns ca..cb.

    The gate (``tpath.verify.segments``): d^2 <= R^2 and w = s - a sin in [0, L_xy], or
    |w| <= E_A with the lowest point of ball A on the outer side of A's turn, or, at a free end B,
    |w - L_xy| <= E_B (all with GATE_SLACK): the pixels where this capsule can be the lowest of
    the path's that no other segment's gate takes (the zone of a turn's ball goes to the
    segment after it). The pixels go by lines along the segment's main axis (rows when it runs more along
    x, columns otherwise), on each line only where s = w + a sin can reach the gate for the
    range of a there; a pixel whose capsule cannot go below the image (its lowest end minus a)
    is skipped.
    """
    h = machined.shape[0]
    w = machined.shape[1]
    g = ti.Vector([seg[k, j] for j in ti.static(range(SEG_COLUMNS))], dt=ti.f64)  # the segment's row, in registers
    ax = g[0]
    ay = g[1]
    ux = g[6]
    uy = g[7]
    lim = 4.0 * radius + g[8]
    r_lo = ti.max(ra, _clip_index(ti.min(ay, g[4]) - radius, y0, res, h, 1) - 1)
    r_hi = ti.min(rb, _clip_index(ti.max(ay, g[4]) + radius, y0, res, h, 0) + 1)
    c_lo = ti.max(ca, _clip_index(ti.min(ax, g[3]) - radius, x0, res, w, 1) - 1)
    c_hi = ti.min(cb, _clip_index(ti.max(ax, g[3]) + radius, x0, res, w, 0) + 1)
    if row_major(ux, uy):  # rows: dx free
        for iy in range(r_lo, r_hi + 1):
            dy = ys[iy] - ay
            lo, hi = _span(g, radius, r2, dy * uy, ux, g[19], dy * ux, -uy, -g[20], lim)
            if lo <= hi:
                i_lo = ti.max(c_lo, _clip_index(ax + lo, x0, res, w, 1))
                i_hi = ti.min(c_hi, _clip_index(ax + hi, x0, res, w, 0))
                if ti.static(masked):  # only the pixels of the flagged tiles
                    if i_lo <= i_hi:
                        for tc in range(i_lo // tile, i_hi // tile + 1):
                            if flags[iy // tile, tc] != 0:
                                for ix in range(ti.max(i_lo, tc * tile), ti.min(i_hi, tc * tile + tile - 1) + 1):
                                    _pixel(g, iy, ix, radius, r2, machined, xs, ys, atomic, erase, flags, tile)
                else:
                    for ix in range(i_lo, i_hi + 1):
                        _pixel(g, iy, ix, radius, r2, machined, xs, ys, atomic, erase, flags, tile)
    else:  # columns: dy free
        for ix in range(c_lo, c_hi + 1):
            dx = xs[ix] - ax
            lo, hi = _span(g, radius, r2, dx * ux, uy, g[20], -dx * uy, ux, g[19], lim)
            if lo <= hi:
                i_lo = ti.max(r_lo, _clip_index(ay + lo, y0, res, h, 1))
                i_hi = ti.min(r_hi, _clip_index(ay + hi, y0, res, h, 0))
                if ti.static(masked):
                    if i_lo <= i_hi:
                        for tr in range(i_lo // tile, i_hi // tile + 1):
                            if flags[tr, ix // tile] != 0:
                                for iy in range(ti.max(i_lo, tr * tile), ti.min(i_hi, tr * tile + tile - 1) + 1):
                                    _pixel(g, iy, ix, radius, r2, machined, xs, ys, atomic, erase, flags, tile)
                else:
                    for iy in range(i_lo, i_hi + 1):
                        _pixel(g, iy, ix, radius, r2, machined, xs, ys, atomic, erase, flags, tile)


@ti.kernel
def sweep_capsules(
    seg: ti.types.ndarray(dtype=ti.f64, ndim=2),
    radius: ti.f64,
    x0: ti.f64,
    y0: ti.f64,
    res: ti.f64,
    machined: ti.types.ndarray(dtype=ti.f32, ndim=2),
    xs: ti.types.ndarray(dtype=ti.f64, ndim=1),
    ys: ti.types.ndarray(dtype=ti.f64, ndim=1),
):
    """Lower ``machined`` (H, W) float32 mm by the capsule of every segment of ``seg`` (N, SEG_COLUMNS) float64.

    A thread per segment, atomic minima (the GPU's kernel). xs (W,), ys (H,) float64 scratch for
    the pixel centres. Each pixel gets min over the segments whose gate holds it of
    :func:`capsule_value`, rounded once to float32.
    """
    h = machined.shape[0]
    r2 = radius * radius
    fill_centres(xs, ys, x0, y0, res)
    for k in range(seg.shape[0]):
        _capsule(seg, k, radius, r2, x0, y0, res, machined, xs, ys, 0, h - 1, 0, machined.shape[1] - 1, True, False,
                 machined, 1)


@ti.kernel
def sweep_capsule_bands(
    seg: ti.types.ndarray(dtype=ti.f64, ndim=2),
    radius: ti.f64,
    x0: ti.f64,
    y0: ti.f64,
    res: ti.f64,
    machined: ti.types.ndarray(dtype=ti.f32, ndim=2),
    xs: ti.types.ndarray(dtype=ti.f64, ndim=1),
    ys: ti.types.ndarray(dtype=ti.f64, ndim=1),
    band_rows: ti.i32,
    row_start: ti.types.ndarray(dtype=ti.i64, ndim=1),
    row_segs: ti.types.ndarray(dtype=ti.i32, ndim=1),
    col_start: ti.types.ndarray(dtype=ti.i64, ndim=1),
    col_segs: ti.types.ndarray(dtype=ti.i32, ndim=1),
    rep: ti.i32,
    flags: ti.types.ndarray(dtype=ti.u8, ndim=2),
    tile: ti.i32,
    masked: ti.template(),
):
    """:func:`sweep_capsules` by bands, each band in one thread: no atomics.

    First the segments that go by rows (``row_major``), a thread per band of ``band_rows`` rows
    (row_start (n_row_bands + 1,) int64 and row_segs: the segments whose rows may reach each
    band), then those that go by columns, a thread per band of ``band_rows`` columns (col_start,
    col_segs). rep : ``tpath.runtime.loop_rep()``. The same image as :func:`sweep_capsules`.

    With ``masked``, on the pixels of the flagged tiles only: flags (ceil(H / tile), ceil(W / tile))
    uint8, nonzero for a tile of ``tile`` x ``tile`` pixels to lower (the rest of the image is not
    touched), for sweeping again, after :func:`erase_capsules`, the rows that may reach the tiles it
    emptied; without, flags is not read (any (1, 1) array).
    """
    h = machined.shape[0]
    w = machined.shape[1]
    r2 = radius * radius
    fill_centres(xs, ys, x0, y0, res)
    for t in range((row_start.shape[0] - 1) * rep):
        if t % rep != 0:
            continue
        bnd = t // rep
        ra = bnd * band_rows
        rb = ti.min(ra + band_rows, h) - 1
        k = row_start[bnd]
        while k < row_start[bnd + 1]:
            _capsule(seg, row_segs[k], radius, r2, x0, y0, res, machined, xs, ys, ra, rb, 0, w - 1, False, False,
                     flags, tile, masked)
            k += 1
    for t in range((col_start.shape[0] - 1) * rep):
        if t % rep != 0:
            continue
        bnd = t // rep
        ca = bnd * band_rows
        cb = ti.min(ca + band_rows, w) - 1
        k = col_start[bnd]
        while k < col_start[bnd + 1]:
            _capsule(seg, col_segs[k], radius, r2, x0, y0, res, machined, xs, ys, 0, h - 1, ca, cb, False, False,
                     flags, tile, masked)
            k += 1


@ti.kernel
def erase_capsules(
    seg: ti.types.ndarray(dtype=ti.f64, ndim=2),
    radius: ti.f64,
    x0: ti.f64,
    y0: ti.f64,
    res: ti.f64,
    machined: ti.types.ndarray(dtype=ti.f32, ndim=2),
    xs: ti.types.ndarray(dtype=ti.f64, ndim=1),
    ys: ti.types.ndarray(dtype=ti.f64, ndim=1),
    flags: ti.types.ndarray(dtype=ti.u8, ndim=2),
    tile: ti.i32,
):
    """Empty (``EMPTY``) every pixel of ``machined`` (H, W) float32 that a capsule of ``seg`` (N, SEG_COLUMNS) may
    have set: in its gate, where its value (as :func:`sweep_capsules` rounds it) is not above the pixel. Sets
    flags[iy // tile, ix // tile] = 1 (uint8, (ceil(H / tile), ceil(W / tile))) for every pixel emptied.

    ``machined`` must hold the sweep of a set of rows that contains ``seg``: a pixel is emptied where one of
    these rows was its minimum. A thread per segment; every writer writes the same values, so the outcome
    does not depend on thread order.
    """
    h = machined.shape[0]
    r2 = radius * radius
    fill_centres(xs, ys, x0, y0, res)
    for k in range(seg.shape[0]):
        _capsule(seg, k, radius, r2, x0, y0, res, machined, xs, ys, 0, h - 1, 0, machined.shape[1] - 1, False, True,
                 flags, tile)
