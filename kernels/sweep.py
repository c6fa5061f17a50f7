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
#: 11-12 how far (mm) the gate reaches past A and past B for the end balls
SEG_COLUMNS = 13
#: below this cos(elevation) a segment is treated as vertical: its capsule is its two end balls
CMIN = 1.0e-7
#: the gates' slack (mm) for rounding
GATE_SLACK = 1.0e-6


@ti.func
def capsule_value(seg: ti.template(), k: ti.i32, px: ti.f64, py: ti.f64, radius: ti.f64, r2: ti.f64) -> ti.f64:
    """Lowest point (mm) of the capsule of segment k (the ball swept along it) at (px, py); EMPTY if it misses.

    min(ball A, ball B, the cylinder's lower surface where the foot of its lowest point lies on
    the segment): with s, d the coordinates of (px, py) - A along and across the xy direction,
    a = sqrt(R^2 - d^2), the lowest cylinder point is A_z + sin * w / cos - a cos with
    w = s - a sin in [0, L_xy] (its foot t = w / cos).
    """
    ax = seg[k, 0]
    ay = seg[k, 1]
    dx = px - ax
    dy = py - ay
    v = ti.cast(EMPTY, ti.f64) * 2.0
    qa = dx * dx + dy * dy
    if qa <= r2:
        v = seg[k, 2] - ti.sqrt(r2 - qa)
    dxb = px - seg[k, 3]
    dyb = py - seg[k, 4]
    qb = dxb * dxb + dyb * dyb
    if qb <= r2:
        v = ti.min(v, seg[k, 5] - ti.sqrt(r2 - qb))
    c = seg[k, 10]
    if c >= CMIN:
        ux = seg[k, 6]
        uy = seg[k, 7]
        s = dx * ux + dy * uy
        d = dy * ux - dx * uy
        q = r2 - d * d
        if q >= 0.0:
            a = ti.sqrt(q)
            sn = seg[k, 9]
            w = s - a * sn
            if w >= 0.0 and w <= seg[k, 8]:
                v = ti.min(v, seg[k, 2] + sn * w / c - a * c)
    return v


@ti.func
def _interval(lo: ti.f64, hi: ti.f64, off: ti.f64, slope: ti.f64, a: ti.f64, b: ti.f64):
    """Cut [lo, hi] to the x with a <= off + slope * x <= b (an empty cut leaves lo > hi)."""
    out_lo = lo
    out_hi = hi
    if ti.abs(slope) > 1.0e-12:
        x1 = (a - off) / slope
        x2 = (b - off) / slope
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
def _capsule(seg: ti.template(), k: ti.i32, radius: ti.f64, r2: ti.f64, x0: ti.f64, y0: ti.f64, res: ti.f64,
             machined: ti.template(), xs: ti.template(), ys: ti.template(), ra: ti.i32, rb: ti.i32,
             atomic: ti.template()):
    """Lower ``machined`` by the capsule of segment k on the pixels of its gate, rows ra..rb.

    The gate (``tpath.verify.segments``): |d| <= R and w = s - a sin in [-E_A, L_xy + E_B], plus
    GATE_SLACK, the pixels where this capsule can be the lowest of the path's. Per row, the
    columns where s = w + a sin can reach it for the range of a on the row, one pixel wider.
    """
    h = machined.shape[0]
    w = machined.shape[1]
    ax = seg[k, 0]
    ay = seg[k, 1]
    ux = seg[k, 6]
    uy = seg[k, 7]
    lxy = seg[k, 8]
    sn = seg[k, 9]
    w0 = -seg[k, 11] - GATE_SLACK
    w1 = lxy + seg[k, 12] + GATE_SLACK
    rr = radius + GATE_SLACK
    lowest = ti.min(seg[k, 2], seg[k, 5]) - radius
    ylo = ti.min(ay, seg[k, 4]) - radius
    yhi = ti.max(ay, seg[k, 4]) + radius
    flo_r = ti.max(-1.0, ti.min(ti.cast(h, ti.f64), ti.floor((ylo - y0) * res - 0.5) - 1.0))
    fhi_r = ti.max(-1.0, ti.min(ti.cast(h, ti.f64), ti.ceil((yhi - y0) * res - 0.5) + 1.0))
    r_lo = ti.max(ra, ti.cast(flo_r, ti.i32))
    r_hi = ti.min(rb, ti.cast(fhi_r, ti.i32))
    for iy in range(r_lo, r_hi + 1):
        dy = ys[iy] - ay
        # s = dx ux + dy uy, d = dy ux - dx uy: the dx of the gate on this row, a in [0, R] first
        lo, hi = _interval(-4.0 * radius - lxy, 4.0 * radius + lxy, dy * ux, -uy, -rr, rr)
        lo, hi = _interval(lo, hi, dy * uy, ux, w0 + ti.min(0.0, radius * sn), w1 + ti.max(0.0, radius * sn))
        if lo <= hi:  # then with the range of a over those columns
            a_lo, a_hi = _a_range(lo, hi, dy * ux, -uy, r2)
            lo, hi = _interval(lo, hi, dy * uy, ux, w0 + ti.min(a_lo * sn, a_hi * sn),
                               w1 + ti.max(a_lo * sn, a_hi * sn))
        if lo <= hi:
            flo_c = ti.max(-1.0, ti.min(ti.cast(w, ti.f64), ti.floor((ax + lo - x0) * res - 0.5) - 1.0))
            fhi_c = ti.max(-1.0, ti.min(ti.cast(w, ti.f64), ti.ceil((ax + hi - x0) * res - 0.5) + 1.0))
            c_lo = ti.max(0, ti.cast(flo_c, ti.i32))
            c_hi = ti.min(w - 1, ti.cast(fhi_c, ti.i32))
            for ix in range(c_lo, c_hi + 1):
                m = machined[iy, ix]
                if lowest < ti.cast(m, ti.f64):
                    dx = xs[ix] - ax
                    s = dx * ux + dy * uy
                    d = dy * ux - dx * uy
                    q = r2 - d * d
                    if q >= -2.0 * GATE_SLACK * rr:
                        ws = s - ti.sqrt(ti.max(q, 0.0)) * sn
                        if ws >= w0 and ws <= w1:
                            v = ti.cast(capsule_value(seg, k, xs[ix], ys[iy], radius, r2), ti.f32)
                            if v < m:
                                if ti.static(atomic):
                                    ti.atomic_min(machined[iy, ix], v)
                                else:
                                    machined[iy, ix] = v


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
        _capsule(seg, k, radius, r2, x0, y0, res, machined, xs, ys, 0, h - 1, True)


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
    band_start: ti.types.ndarray(dtype=ti.i64, ndim=1),
    band_segs: ti.types.ndarray(dtype=ti.i32, ndim=1),
    rep: ti.i32,
):
    """:func:`sweep_capsules` by bands of ``band_rows`` rows, each band in one thread: no atomics.

    band_start (n_bands + 1,) int64 and band_segs: the segments whose rows may reach each band;
    rep : ``tpath.runtime.loop_rep()``. The same image as :func:`sweep_capsules`.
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
        while k < band_start[bnd + 1]:
            _capsule(seg, band_segs[k], radius, r2, x0, y0, res, machined, xs, ys, ra, rb, False)
            k += 1
