"""Visiting order of the cutter-contact curves: nearest next curve, one thread (SPEC 2.8).

Each curve's start depends on where the previous one ended, so the walk is
inherently serial; it runs as one serialised loop inside a single launch.
Groups of curves (a region's nesting band) go in turn. Inside a group the
first curve comes first when nothing came before, and otherwise the curve
with a point nearest to the current end. A closed curve runs in its given
direction from its point nearest to the current end (and back to it); an
open one starts at whichever end is nearer. Distances closer than ``tie``
(mm) are a tie, which goes to the first in order, so the choice never
hangs on the last bit of a distance (the numpy twin,
``tpath._reference.link_toolpath_reference``, takes the same decisions
with ``np.hypot``). float64; checked on x64 (CPU).
"""

import taichi as ti


@ti.func
def _dist(xyz: ti.template(), p: ti.i32, q: ti.i32) -> ti.f64:
    """Horizontal distance (mm) between curve points p and q."""
    dx = xyz[p, 0] - xyz[q, 0]
    dy = xyz[p, 1] - xyz[q, 1]
    return ti.sqrt(dx * dx + dy * dy)


@ti.kernel
def visit_order(
    xyz: ti.types.ndarray(dtype=ti.f64, ndim=2),
    start: ti.types.ndarray(dtype=ti.i32, ndim=1),
    count: ti.types.ndarray(dtype=ti.i32, ndim=1),
    closed: ti.types.ndarray(dtype=ti.u8, ndim=1),
    flip: ti.types.ndarray(dtype=ti.u8, ndim=1),
    order: ti.types.ndarray(dtype=ti.i32, ndim=1),
    group_start: ti.types.ndarray(dtype=ti.i32, ndim=1),
    tie: ti.f64,
    best: ti.types.ndarray(dtype=ti.f64, ndim=1),
    left: ti.types.ndarray(dtype=ti.u8, ndim=1),
    visit: ti.types.ndarray(dtype=ti.i32, ndim=1),
    reverse: ti.types.ndarray(dtype=ti.u8, ndim=1),
    shift: ti.types.ndarray(dtype=ti.i32, ndim=1),
):
    """visit[v]: the v-th curve to cut; reverse[v], shift[v]: its point order.

    xyz : (M, 3) curve points (mm); start, count, closed : (K,) per curve
    (count >= 1); flip : (K,) 1 where a closed curve runs against its stored
    order; order : (K,) the curves sorted into their groups, group g being
    order[group_start[g]:group_start[g + 1]] ((G + 1,) bounds). The v-th
    curve c runs through its points s + q, q = 0 .. n - 1 reversed where
    ``reverse[v]``, started ``shift[v]`` places along that order (closed
    curves return to their first point). best (K,) f64, left (K,) u8:
    scratch.
    """
    ti.loop_config(serialize=True)
    for g in range(group_start.shape[0] - 1):  # one task: no thread wakes for a few hundred curves
        g0 = group_start[g]
        g1 = group_start[g + 1]
        for t in range(g0, g1):
            left[t] = ti.u8(1)
        for v in range(g0, g1):
            # the previous end: the last point of the curve cut before (none for the very first)
            pe = -1
            if v > 0:
                pv = visit[v - 1]
                s = start[pv]
                n = count[pv]
                q = n - 1
                if closed[pv] != 0:
                    q = shift[v - 1]
                if reverse[v - 1] != 0:
                    q = n - 1 - q
                pe = s + q
            k = g0
            while left[k] == 0:  # the first left in the group
                k += 1
            if pe >= 0 and v < g1 - 1:
                lo = ti.f64(1.0e300)
                for t in range(g0, g1):
                    if left[t] != 0:
                        c = order[t]
                        b = ti.f64(1.0e300)
                        for p in range(start[c], start[c] + count[c]):
                            b = ti.min(b, _dist(xyz, p, pe))
                        best[t] = b
                        lo = ti.min(lo, b)
                for t_ in range(g1 - g0):  # the first within tie of the nearest
                    t = g1 - 1 - t_
                    if left[t] != 0 and best[t] <= lo + tie:
                        k = t
            left[k] = ti.u8(0)
            c = order[k]
            s = start[c]
            n = count[c]
            rev = 0
            j = 0
            if closed[c] != 0:
                rev = ti.cast(flip[c], ti.i32)
                if pe >= 0:
                    lo = ti.f64(1.0e300)
                    for q in range(n):
                        lo = ti.min(lo, _dist(xyz, s + q, pe))
                    j = n - 1
                    for q_ in range(n):  # the first along the run within tie of the nearest
                        q = n - 1 - q_
                        p = s + q
                        if rev != 0:
                            p = s + n - 1 - q
                        if _dist(xyz, p, pe) <= lo + tie:
                            j = q
            elif pe >= 0:
                if _dist(xyz, s + n - 1, pe) < _dist(xyz, s, pe) - tie:
                    rev = 1
            visit[v] = c
            reverse[v] = ti.cast(rev, ti.u8)
            shift[v] = j
