"""Pieces the ball kernels share (``dropcutter``, ``sweep``): pixel-centre tables and a height test.

- :func:`fill_centres`: the pixel centres (mm) of every column and row,
  ``o + (k + 0.5) / res`` (the same expression as ``tpath.zmap.ZMap.xy_of``),
  so a pixel test looks its centre up instead of dividing by the resolution;
- :func:`may_exceed`: whether ``z + sqrt(q)`` may reach a height, without
  the square root.

float64 arithmetic; checked on x64 (CPU).
"""

import taichi as ti


@ti.func
def fill_centres(xs: ti.template(), ys: ti.template(), x0: ti.f64, y0: ti.f64, res: ti.f64):
    """xs[k] = x0 + (k + 0.5) / res over all of xs, ys[k] likewise from y0 (mm); two parallel loops."""
    for k in range(xs.shape[0]):
        xs[k] = x0 + (ti.cast(k, ti.f64) + 0.5) / res
    for k in range(ys.shape[0]):
        ys[k] = y0 + (ti.cast(k, ti.f64) + 0.5) / res


@ti.func
def may_exceed(z: ti.f64, q: ti.f64, top: ti.f64) -> ti.i32:
    """0 only when z + sqrt(q) < top for certain (q >= 0), without a sqrt.

    sqrt(q) < gap is tested as q < gap'^2 with gap' = gap - 1e-9 (1 + |top|)
    mm and a relative margin of 1e-9 on the square, both far above the
    rounding of either form, so a pixel or block that the rounded
    ``z + sqrt(q) >= top`` would take is never dropped here.
    """
    gap = top - z - 1.0e-9 * (1.0 + ti.abs(top))
    out = 1
    if gap > 0.0:
        if q < gap * gap * (1.0 - 1.0e-9):
            out = 0
    return out
