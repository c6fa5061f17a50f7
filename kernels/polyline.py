"""Polyline kernels: chordal thinning in 3D, parallel over polylines.

``thin_polylines`` (host wrapper: ``tpath.contours.thin``) is a greedy
forward chordal thinning: from an anchor point a, the chord end e is pushed
forward while every point strictly between a and e lies within the tolerance
of the segment [p_a, p_e] (3D Euclidean distance to the segment, end points
clamped); the first failing end stops the run, e - 1 becomes kept and the
next anchor. Open polylines keep their first and last points; a closed
polyline keeps its first point and is walked as if it ended at a copy of its
first point (so its last chord closes the loop). Each polyline is one serial
task; polylines run in parallel, so the result does not depend on thread
order. Cost: O(sum of run length squared) per polyline.

Checked on: x64 CPU. Precision: float64, squared distances compared with
tolerance**2.
"""

import taichi as ti


@ti.func
def segment_param(p: ti.types.vector(3, ti.f64), a: ti.types.vector(3, ti.f64),
                  b: ti.types.vector(3, ti.f64)) -> ti.f64:
    """Parameter t in [0, 1] of p's projection on the segment [a, b] (0 when a == b)."""
    ab = b - a
    den = ab.dot(ab)
    t = ti.cast(0.0, ti.f64)  # default_fp is f32: keep the parameter in float64
    if den > 0.0:
        t = ti.min(ti.max((p - a).dot(ab) / den, 0.0), 1.0)
    return t


@ti.func
def point_segment_dist2(p: ti.types.vector(3, ti.f64), a: ti.types.vector(3, ti.f64),
                        b: ti.types.vector(3, ti.f64)) -> ti.f64:
    """Squared distance from p to the segment [a, b] (a == b allowed)."""
    dv = (p - a) - segment_param(p, a, b) * (b - a)
    return dv.dot(dv)


@ti.func
def _point(pts: ti.template(), i: ti.i64) -> ti.types.vector(3, ti.f64):
    return ti.Vector([pts[i, 0], pts[i, 1], pts[i, 2]], ti.f64)


@ti.kernel
def thin_polylines(pts: ti.types.ndarray(dtype=ti.f64, ndim=2),
                   start: ti.types.ndarray(dtype=ti.i64, ndim=1),
                   count: ti.types.ndarray(dtype=ti.i64, ndim=1),
                   closed: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   tol2: ti.f64,
                   keep: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   rep: ti.i32):
    """keep[i] = 1 for the kept points; pts (M, 3) float64, keep (M,) zero on entry.

    rep : ``tpath.runtime.loop_rep()`` (a few hundred curves spread over the CPU threads).
    """
    for t_k in range(start.shape[0] * rep):
        if t_k % rep != 0:
            continue
        k = t_k // rep
        s = start[k]
        n = count[k]
        if n > 0:
            keep[s] = 1
            last = n - 1
            if closed[k] != 0:
                last = n  # virtual copy of point 0
            else:
                keep[s + n - 1] = 1
            a = ti.cast(0, ti.i64)
            while a < last:
                pa = _point(pts, s + a)
                e = a + 1
                while e < last:
                    cand = e + 1
                    pc = _point(pts, s + (cand % n))
                    ok = 1
                    i = a + 1
                    while i < cand:
                        if point_segment_dist2(_point(pts, s + i), pa, pc) > tol2:
                            ok = 0
                            break
                        i += 1
                    if ok == 0:
                        break
                    e = cand
                if e < n:
                    keep[s + e] = 1
                a = e
