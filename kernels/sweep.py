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
