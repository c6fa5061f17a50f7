"""Grey-scale dilation of a height image by a ball (``tpath.reach``: the surface a ball can reach).

For every pixel (i, j) of ``out``:

    out[i, j] = max over pixels (a, b) with d <= R of z[a, b] + sqrt(R^2 - d^2),

d = hypot(a - i, b - j) / res mm, heights in mm, pixels whose height is below
-1e30 ignored (the host passes -3e38 off the mask); -3e38 where none is in
reach. This is the lowest height of a ball centred above the pixel centre that
touches but does not enter the surface (the drop-cutter height at every pixel
centre); the opening from above is this image eroded by the same ball, which
``tpath.reach`` takes as ``-dilate(-c)``.

Blocks of B x B pixels whose maximum cannot lift the current best
(``ball.may_exceed`` on the block maximum and the nearest distance to the
block) are skipped, so a pixel costs a few block tests and the pixels near its
contact. float64 arithmetic; checked on x64 (CPU).
"""

import taichi as ti

from .ball import may_exceed


@ti.kernel
def block_max(
    z: ti.types.ndarray(dtype=ti.f64, ndim=2),
    block: ti.i32,
    out: ti.types.ndarray(dtype=ti.f64, ndim=2),
):
    """out[I, J] = max of z over block (I, J) of block x block pixels (clipped to the image)."""
    h = z.shape[0]
    w = z.shape[1]
    for bi, bj in out:
        m = ti.cast(-3.0e38, ti.f64)
        for a in range(bi * block, ti.min(h, (bi + 1) * block)):
            for b in range(bj * block, ti.min(w, (bj + 1) * block)):
                m = ti.max(m, z[a, b])
        out[bi, bj] = m


@ti.kernel
def dilate_ball(
    z: ti.types.ndarray(dtype=ti.f64, ndim=2),
    bmax: ti.types.ndarray(dtype=ti.f64, ndim=2),
    block: ti.i32,
    radius_px: ti.f64,
    res: ti.f64,
    out: ti.types.ndarray(dtype=ti.f64, ndim=2),
    need: ti.types.ndarray(dtype=ti.u8, ndim=2),
    masked: ti.template(),
):
    """out = z dilated by the ball of radius ``radius_px`` pixels (= R mm * res); see the module docstring.

    z, out : (H, W) float64 mm; bmax : (ceil(H / block), ceil(W / block)) float64, ``block_max`` of z.
    With ``masked``, only the pixels where ``need`` ((H, W) uint8) is nonzero are computed (the same
    values); the others get -3e38. Without, ``need`` is not read (a (1, 1) placeholder).
    """
    h = z.shape[0]
    w = z.shape[1]
    r2 = radius_px * radius_px  # px^2
    inv2 = 1.0 / (res * res)  # mm^2 per px^2
    rr = ti.cast(ti.floor(radius_px), ti.i32)
    for i, j in out:
        go = 1
        if ti.static(masked):
            go = ti.cast(need[i, j], ti.i32)
        best = ti.cast(-3.0e38, ti.f64)
        zc = z[i, j]
        if zc > -1.0e30 and go != 0:
            best = zc + radius_px / res
        bi_lo = ti.max(0, i - rr) // block
        bi_hi = ti.min(h - 1, i + rr) // block
        bj_lo = ti.max(0, j - rr) // block
        bj_hi = ti.min(w - 1, j + rr) // block
        if go == 0:
            bi_hi = bi_lo - 1  # nothing to visit
        for bi in range(bi_lo, bi_hi + 1):
            for bj in range(bj_lo, bj_hi + 1):
                m = bmax[bi, bj]
                if m > -1.0e30:
                    a0 = bi * block
                    b0 = bj * block
                    a1 = ti.min(h, a0 + block) - 1
                    b1 = ti.min(w, b0 + block) - 1
                    dy = ti.cast(ti.max(0, ti.max(a0 - i, i - a1)), ti.f64)
                    dx = ti.cast(ti.max(0, ti.max(b0 - j, j - b1)), ti.f64)
                    d2 = dx * dx + dy * dy
                    if d2 <= r2 and may_exceed(m, (r2 - d2) * inv2, best):
                        for a in range(a0, a1 + 1):
                            ey = ti.cast(a - i, ti.f64)
                            for b in range(b0, b1 + 1):
                                zp = z[a, b]
                                if zp > -1.0e30:
                                    ex = ti.cast(b - j, ti.f64)
                                    q = r2 - ex * ex - ey * ey
                                    if q >= 0.0 and may_exceed(zp, q * inv2, best):
                                        best = ti.max(best, zp + ti.sqrt(q * inv2))
        out[i, j] = best
