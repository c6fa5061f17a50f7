"""Tool-path thinning kernel: chordal and tool-axis tolerances together, parallel over runs.

``thin_runs`` (host wrapper: ``tpath.thinning.thin_toolpath``) is the greedy
forward thinning of ``kernels.polyline.thin_polylines`` with a second test:
from an anchor a the chord end e is pushed forward while every point i
strictly between them

- lies within the chordal tolerance of the segment [p_a, p_e] (3D distance,
  end points clamped), and
- has its tool axis within the angle tolerance of the axis the controller
  passes through there: B and C interpolated linearly between a and e at the
  parameter t of i's projection on the chord (clamped to [0, 1]),
  ``T(b, c) = (sin b cos c, sin b sin c, cos b)``.

Runs are open (first and last points kept); each is one serial task and runs
are spread over the threads, so the result does not depend on thread order.
float64; the angle test compares cosines (``cos_tol``). Checked on x64 CPU;
the twin is ``tpath._reference.thin_runs_reference``.
"""

import taichi as ti

from .polyline import _point, segment_param


@ti.func
def _axis(b: ti.f64, c: ti.f64) -> ti.types.vector(3, ti.f64):
    sb = ti.sin(b)
    return ti.Vector([sb * ti.cos(c), sb * ti.sin(c), ti.cos(b)], ti.f64)


@ti.func
def _ok(pts: ti.template(), bc: ti.template(), ia: ti.i64, ie: ti.i64, i: ti.i64, tol2: ti.f64,
        cos_tol: ti.f64, quick: ti.f64) -> ti.i32:
    pa = _point(pts, ia)
    pe = _point(pts, ie)
    p = _point(pts, i)
    t = segment_param(p, pa, pe)
    dv = (p - pa) - t * (pe - pa)
    good = 1
    if dv.dot(dv) > tol2:
        good = 0
    else:
        b = (1.0 - t) * bc[ia, 0] + t * bc[ie, 0]
        c = (1.0 - t) * bc[ia, 1] + t * bc[ie, 1]
        # the angle between T(b, c) and T(b', c') is at most |b - b'| + |c - c'|: below ``quick`` (the
        # tolerance less a margin far above rounding) the cosine test passes without the trigonometry
        if ti.abs(b - bc[i, 0]) + ti.abs(c - bc[i, 1]) >= quick:
            if _axis(b, c).dot(_axis(bc[i, 0], bc[i, 1])) < cos_tol:
                good = 0
    return good


@ti.kernel
def thin_runs(pts: ti.types.ndarray(dtype=ti.f64, ndim=2),
              bc: ti.types.ndarray(dtype=ti.f64, ndim=2),
              start: ti.types.ndarray(dtype=ti.i64, ndim=1),
              count: ti.types.ndarray(dtype=ti.i64, ndim=1),
              tol2: ti.f64,
              cos_tol: ti.f64,
              keep: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    """keep[i] = 1 for the kept points of each run; pts (M, 3) mm, bc (M, 2) rad, keep (M,) zero on entry."""
    quick = ti.acos(ti.min(cos_tol, 1.0)) * (1.0 - 1.0e-6) - 1.0e-12
    for k in range(start.shape[0]):
        s = start[k]
        n = count[k]
        if n > 0:
            keep[s] = 1
            keep[s + n - 1] = 1
            last = n - 1
            a = ti.cast(0, ti.i64)
            while a < last:
                e = a + 1
                while e < last:
                    cand = e + 1
                    ok = 1
                    i = a + 1
                    while i < cand:
                        if _ok(pts, bc, s + a, s + cand, s + i, tol2, cos_tol, quick) == 0:
                            ok = 0
                            break
                        i += 1
                    if ok == 0:
                        break
                    e = cand
                keep[s + e] = 1
                a = e
