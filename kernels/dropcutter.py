"""Drop-cutter for a ball end on the Z-map: one thread per tool position.

For each ball centre (x, y) the kernel scans the mask pixels within the
ball's radius R and returns the lowest centre height at which the ball
touches but does not enter the Z-map: max over pixels p with horizontal
distance d <= R of z_p + sqrt(R^2 - d^2), with the pixel that attains it
(the first in row-major order on ties, so the result does not depend on
thread order). Pixels outside the mask carry -inf. float64 arithmetic;
checked on x64 (CPU).
"""

import taichi as ti


@ti.kernel
def drop(
    xy: ti.types.ndarray(dtype=ti.f64, ndim=2),
    zmap: ti.types.ndarray(dtype=ti.f32, ndim=2),
    x0: ti.f64,
    y0: ti.f64,
    res: ti.f64,
    radius: ti.f64,
    z_out: ti.types.ndarray(dtype=ti.f64, ndim=1),
    pixel_out: ti.types.ndarray(dtype=ti.i32, ndim=2),
):
    """z_out[i]: lowest safe ball-centre height at xy[i]; pixel_out[i]: (row, col) touched, or -1."""
    h = zmap.shape[0]
    w = zmap.shape[1]
    k = ti.cast(radius * res, ti.i32) + 1
    r2 = radius * radius
    for i in range(xy.shape[0]):
        cx = xy[i, 0]
        cy = xy[i, 1]
        ci = ti.cast(ti.round((cy - y0) * res - 0.5), ti.i32)
        cj = ti.cast(ti.round((cx - x0) * res - 0.5), ti.i32)
        best = ti.f64(-1.0e300)
        bi = -1
        bj = -1
        for a in range(ti.max(0, ci - k), ti.min(h, ci + k + 1)):
            py = y0 + (ti.cast(a, ti.f64) + 0.5) / res
            dy2 = (py - cy) * (py - cy)
            if dy2 <= r2:
                for b in range(ti.max(0, cj - k), ti.min(w, cj + k + 1)):
                    zp = ti.cast(zmap[a, b], ti.f64)
                    if zp > -1.0e30:
                        px = x0 + (ti.cast(b, ti.f64) + 0.5) / res
                        d2 = (px - cx) * (px - cx) + dy2
                        if d2 <= r2:
                            zc = zp + ti.sqrt(r2 - d2)
                            if zc > best:
                                best = zc
                                bi = a
                                bj = b
        z_out[i] = best
        pixel_out[i, 0] = bi
        pixel_out[i, 1] = bj
