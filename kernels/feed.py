"""Knot speeds of the kinematic feed model (SPEC 7, machining time).

A path of N points is parametrised by a length s; segment i (into point i,
i >= 1) has length ``seg_len[i]`` and tangential acceleration limit
``seg_acc[i]``; ``knot_limit[k]`` caps the speed at point k (0 at the ends,
at move-kind changes and at sharp corners). The knot speeds are the
largest ones reachable with constant acceleration on every segment:

    forward:  u[k+1] = min(knot_limit[k+1], sqrt(u[k]^2 + 2 a[k+1] s[k+1]))
    backward: u[k]   = min(u[k],            sqrt(u[k+1]^2 + 2 a[k+1] s[k+1]))

Both passes are inherently serial; each runs as one serialised loop
(``ti.loop_config(serialize=True)``) inside a single kernel launch, so the
result does not depend on threads. float64 in, float64 out; identical to
the Python-loop twin ``tpath._reference.knot_speeds_reference`` up to the
last bits of sqrt. Checked on x64 (CPU).
"""

import taichi as ti


@ti.kernel
def knot_speeds(
    seg_len: ti.types.ndarray(dtype=ti.f64, ndim=1),
    seg_acc: ti.types.ndarray(dtype=ti.f64, ndim=1),
    knot_limit: ti.types.ndarray(dtype=ti.f64, ndim=1),
    speed: ti.types.ndarray(dtype=ti.f64, ndim=1),
):
    """Knot speeds ``speed`` (N,) from ``seg_len`` (N,) mm, ``seg_acc`` (N,) mm/s^2, ``knot_limit`` (N,) mm/s."""
    n = speed.shape[0]
    for k in range(n):
        speed[k] = knot_limit[k]
    ti.loop_config(serialize=True)
    for k in range(n - 1):
        reach = ti.sqrt(speed[k] * speed[k] + 2.0 * seg_acc[k + 1] * seg_len[k + 1])
        speed[k + 1] = ti.min(speed[k + 1], reach)
    ti.loop_config(serialize=True)
    for j in range(n - 1):
        k = n - 2 - j
        reach = ti.sqrt(speed[k + 1] * speed[k + 1] + 2.0 * seg_acc[k + 1] * seg_len[k + 1])
        speed[k] = ti.min(speed[k], reach)
