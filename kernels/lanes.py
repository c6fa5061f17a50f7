"""Helpers for the kernels that work on SIMD vectors of pixels along a row (CPU).

Such a kernel is compiled with Taichi's ``real_matrix_scalarize`` off
(``tpath.runtime.kernel_settings(lanes=True)``), so its vectors stay LLVM
vectors. An (H, W) image (W a multiple of 4) is passed as an (H, W / 4)
ndarray of 4-vectors: a 4-vector load or store needs only the alignment of
a numpy buffer, and ``groups`` adjacent 4-vectors make one vector of
4 ``groups`` lanes.

Taichi 1.7 limits, which the callers work around: no whole-vector cast
between int and float or float32 and float64 (cast lane by lane, :func:`f64`),
no unary minus, ``abs`` or ``-=`` on a vector (multiply by -1, compare twice),
and a vector comparison only feeds a ``select`` as it comes (cast it to
int32 lanes before ``&``, ``|`` or reading one lane). Checked on x64.
"""

import taichi as ti

F4 = ti.types.vector(4, ti.f32)
I4 = ti.types.vector(4, ti.i32)
U4 = ti.types.vector(4, ti.u8)


@ti.func
def load(a: ti.template(), r: ti.i32, g0: ti.i32, groups: ti.template()):
    """Row r, 4-vector groups g0 .. g0 + groups - 1 of ``a`` as one vector of 4 ``groups`` lanes.

    Groups outside 0 .. a.shape[1] - 1 are clamped to the nearest one: their
    lanes hold another column's values, which the caller must mask.
    """
    last = a.shape[1] - 1
    parts = [a[r, ti.max(ti.min(g0 + s, last), 0)] for s in ti.static(range(groups))]
    return ti.Vector([parts[s][k] for s in ti.static(range(groups)) for k in ti.static(range(4))])


@ti.func
def store(a: ti.template(), r: ti.i32, g0: ti.i32, v, groups: ti.template()):
    """Write vector ``v`` (4 ``groups`` lanes) to row r from group g0 on, the groups inside ``a`` only."""
    for s in ti.static(range(groups)):
        if g0 + s < a.shape[1]:
            a[r, g0 + s] = ti.Vector([v[4 * s + k] for k in ti.static(range(4))])


@ti.func
def left(p, c, lanes: ti.template()):
    """Each lane's left neighbour: [p[-1], c[0], ..., c[-2]] for the blocks before (p) and at (c)."""
    return ti.Vector([p[lanes - 1]] + [c[k] for k in ti.static(range(lanes - 1))])


@ti.func
def right(c, n, lanes: ti.template()):
    """Each lane's right neighbour: [c[1], ..., c[-1], n[0]] for the blocks at (c) and after (n)."""
    return ti.Vector([c[k + 1] for k in ti.static(range(lanes - 1))] + [n[0]])


@ti.func
def f64(v, lanes: ti.template()):
    """A float32 vector as float64, lane by lane."""
    return ti.Vector([ti.cast(v[k], ti.f64) for k in ti.static(range(lanes))])


@ti.func
def i32(cond):
    """A comparison's lanes as int32 0/1."""
    return ti.cast(cond, ti.i32)
