"""Eikonal equation on a height field's surface: |grad_S u| = F(x), u given on seed pixels.

The method is Gauss-Seidel fast sweeping (Zhao 2005) on the 8-neighbour
stencil with the anisotropic local solver of the surface metric
G = I + grad z grad z^T: a pixel's value is the least over its 8 edges,

    u_e = u(x + e) + F(x) sqrt(e^T G(x) e),

and its 8 triangles (two neighbouring stencil directions e1, e2), where the
front crosses the segment between x + e1 and x + e2:

    u_t = min over l in (0, 1) of  l u1 + (1 - l) u2 + F sqrt(d_l^T G d_l),
    d_l = l e1 + (1 - l) e2,

solved in closed form (the minimiser of a linear term plus the norm of an
affine vector). Displacements are in px, (row, col); G holds the gradient
(gx = dz/dx along columns, gy = dz/dy along rows, mm/mm) and F is the
slowness in u per px of surface length. Sweeps run in the four row/column
orders in turn, in place, and repeat until no value of a region drops by
more than ``tol`` in a whole cycle (or ``max_cycles``).

Regions (labels >= 0) are solved independently: a pixel reads only
neighbours of its own label, so one thread per region sweeps its bounding
box and the result does not depend on thread timing. float64 arithmetic,
float32 storage. numpy twin: ``tests/test_eikonal.py::eikonal_reference``.
Checked on x64 (CPU).
"""

import taichi as ti


@ti.func
def _edge(un: ti.f64, f: ti.f64, dr: ti.f64, dc: ti.f64, gx: ti.f64, gy: ti.f64) -> ti.f64:
    s = gx * dc + gy * dr
    return un + f * ti.sqrt(dr * dr + dc * dc + s * s)


@ti.func
def _triangle(u1: ti.f64, u2: ti.f64, f: ti.f64, r1: ti.f64, c1: ti.f64, r2: ti.f64, c2: ti.f64,
              gx: ti.f64, gy: ti.f64) -> ti.f64:
    """The least of l u1 + (1 - l) u2 + f |l e1 + (1 - l) e2|_G over the open interval (inf if at an end)."""
    out = ti.math.inf
    dr, dc = r1 - r2, c1 - c2
    sd = gx * dc + gy * dr
    s2 = gx * c2 + gy * r2
    a = dr * dr + dc * dc + sd * sd
    b = dr * r2 + dc * c2 + sd * s2
    c = r2 * r2 + c2 * c2 + s2 * s2
    disc = a * c - b * b
    delta = u1 - u2
    den = a * f * f - delta * delta
    if den > 0.0 and disc > 0.0:
        t = -delta * ti.sqrt(disc / den)
        lam = (t - b) / a
        if lam > 0.0 and lam < 1.0:
            q = a * lam * lam + 2.0 * b * lam + c
            out = u2 + lam * delta + f * ti.sqrt(ti.max(q, 0.0))
    return out


@ti.func
def _update(labels: ti.template(), gx: ti.template(), gy: ti.template(), slow: ti.template(), u: ti.template(),
            i: ti.i32, j: ti.i32, lab: ti.i32) -> ti.f64:
    """The local solution at pixel (i, j) from its 8 neighbours' current values (inf when none is known)."""
    h, w = labels.shape[0], labels.shape[1]
    f = ti.cast(slow[i, j], ti.f64)
    g1 = ti.cast(gx[i, j], ti.f64)
    g2 = ti.cast(gy[i, j], ti.f64)
    # the 8 stencil directions counter-clockwise; vals[k] the neighbour's value (inf off the region)
    dirs = ti.Matrix([[0, 1], [1, 1], [1, 0], [1, -1], [0, -1], [-1, -1], [-1, 0], [-1, 1]], ti.i32)
    vals = ti.Vector([ti.math.inf] * 8, ti.f64)
    for k in ti.static(range(8)):
        ni = i + dirs[k, 0]
        nj = j + dirs[k, 1]
        if 0 <= ni < h and 0 <= nj < w:
            if labels[ni, nj] == lab:
                vals[k] = ti.cast(u[ni, nj], ti.f64)
    best = ti.math.inf
    for k in ti.static(range(8)):
        if vals[k] < ti.math.inf:
            best = ti.min(best, _edge(vals[k], f, ti.cast(dirs[k, 0], ti.f64), ti.cast(dirs[k, 1], ti.f64), g1, g2))
            k2 = (k + 1) % 8
            if vals[k2] < ti.math.inf:
                best = ti.min(best, _triangle(vals[k], vals[k2], f,
                                              ti.cast(dirs[k, 0], ti.f64), ti.cast(dirs[k, 1], ti.f64),
                                              ti.cast(dirs[k2, 0], ti.f64), ti.cast(dirs[k2, 1], ti.f64), g1, g2))
    return best


@ti.kernel
def sweep_regions(
    labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
    seed: ti.types.ndarray(dtype=ti.u8, ndim=2),
    gx: ti.types.ndarray(dtype=ti.f32, ndim=2),
    gy: ti.types.ndarray(dtype=ti.f32, ndim=2),
    slow: ti.types.ndarray(dtype=ti.f32, ndim=2),
    box: ti.types.ndarray(dtype=ti.i32, ndim=2),
    max_cycles: ti.i32,
    tol: ti.f64,
    u: ti.types.ndarray(dtype=ti.f32, ndim=2),
    cycles: ti.types.ndarray(dtype=ti.i32, ndim=1),
):
    """Fast sweeping of every region r in its box (r0, r1, c0, c1) (inclusive rows r0..r1 - 1, columns c0..c1 - 1).

    u : (H, W) float32, in: the fixed values at seed pixels (kept), anything elsewhere (overwritten);
    out: the solution on the region pixels (inf where no seed is reachable), untouched elsewhere.
    cycles[r]: the cycles of four sweeps taken.
    """
    for r in range(box.shape[0]):
        r0, r1, c0, c1 = box[r, 0], box[r, 1], box[r, 2], box[r, 3]
        for i, j in ti.ndrange((r0, r1), (c0, c1)):
            if labels[i, j] == r and seed[i, j] == 0:
                u[i, j] = ti.math.inf
        n = 0
        going = 1
        while going == 1 and n < max_cycles:
            change = 0.0
            for s in range(4):
                nr = r1 - r0
                nc = c1 - c0
                for a in range(nr):
                    i = r0 + a if s % 2 == 0 else r1 - 1 - a
                    for b in range(nc):
                        j = c0 + b if s < 2 else c1 - 1 - b
                        if labels[i, j] == r and seed[i, j] == 0:
                            v = _update(labels, gx, gy, slow, u, i, j, r)
                            old = ti.cast(u[i, j], ti.f64)
                            if v < old:
                                nv = ti.cast(v, ti.f32)
                                if nv < u[i, j]:
                                    if old < ti.math.inf:
                                        change = ti.max(change, old - v)
                                    else:
                                        change = ti.math.inf
                                    u[i, j] = nv
            n += 1
            if change <= tol:
                going = 0
        cycles[r] = n


@ti.func
def _stale(labels: ti.template(), stamp: ti.template(), i: ti.i32, j: ti.i32, lab: ti.i32) -> ti.i32:
    """1 when pixel (i, j) was never evaluated or a neighbour of its label changed since it last was."""
    h, w = labels.shape[0], labels.shape[1]
    seen = stamp[i, j, 1]
    out = 1 if seen < 0 else 0
    for a, b in ti.static(ti.ndrange((-1, 2), (-1, 2))):
        if ti.static(a != 0 or b != 0):
            ni = i + a
            nj = j + b
            if 0 <= ni < h and 0 <= nj < w:
                if labels[ni, nj] == lab and stamp[ni, nj, 0] > seen:
                    out = 1
    return out


@ti.kernel
def sweep_regions_locked(
    labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
    seed: ti.types.ndarray(dtype=ti.u8, ndim=2),
    gx: ti.types.ndarray(dtype=ti.f32, ndim=2),
    gy: ti.types.ndarray(dtype=ti.f32, ndim=2),
    slow: ti.types.ndarray(dtype=ti.f32, ndim=2),
    box: ti.types.ndarray(dtype=ti.i32, ndim=2),
    max_cycles: ti.i32,
    tol: ti.f64,
    u: ti.types.ndarray(dtype=ti.f32, ndim=2),
    cycles: ti.types.ndarray(dtype=ti.i32, ndim=1),
    stamp: ti.types.ndarray(dtype=ti.i32, ndim=3),
):
    """:func:`sweep_regions` with locking: the same sweeps, cycles and bits, but a pixel is evaluated only
    when a neighbour of its label changed since its last evaluation (or never was): the local solution
    reads nothing else, so the skipped evaluations would have given its value again and written nothing.

    stamp : (H, W, 2) int32 work space: the visit count of each pixel's last change and last evaluation
    (overwritten on the region pixels).
    """
    for r in range(box.shape[0]):
        r0, r1, c0, c1 = box[r, 0], box[r, 1], box[r, 2], box[r, 3]
        for i, j in ti.ndrange((r0, r1), (c0, c1)):
            if labels[i, j] == r:
                stamp[i, j, 0] = -2
                stamp[i, j, 1] = -1
                if seed[i, j] == 0:
                    u[i, j] = ti.math.inf
        n = 0
        tick = 0
        going = 1
        while going == 1 and n < max_cycles:
            change = 0.0
            for s in range(4):
                nr = r1 - r0
                nc = c1 - c0
                for a in range(nr):
                    i = r0 + a if s % 2 == 0 else r1 - 1 - a
                    for b in range(nc):
                        j = c0 + b if s < 2 else c1 - 1 - b
                        if labels[i, j] == r and seed[i, j] == 0:
                            tick += 1
                            if _stale(labels, stamp, i, j, r) == 1:
                                stamp[i, j, 1] = tick
                                v = _update(labels, gx, gy, slow, u, i, j, r)
                                old = ti.cast(u[i, j], ti.f64)
                                if v < old:
                                    nv = ti.cast(v, ti.f32)
                                    if nv < u[i, j]:
                                        if old < ti.math.inf:
                                            change = ti.max(change, old - v)
                                        else:
                                            change = ti.math.inf
                                        u[i, j] = nv
                                        stamp[i, j, 0] = tick
            n += 1
            if change <= tol:
                going = 0
        cycles[r] = n


@ti.kernel
def chord_field(
    labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
    z: ti.types.ndarray(dtype=ti.f32, ndim=2),
    step: ti.types.ndarray(dtype=ti.f32, ndim=2),
    near: ti.types.ndarray(dtype=ti.i32, ndim=2),
    res: ti.f64,
    out: ti.types.ndarray(dtype=ti.f32, ndim=2),
):
    """out = (|P - S| + 1 / (2 res)) / step(P) at every region pixel P with a nearest seed S (near: its flat
    index, -1 for none): the 3D chord (mm) to the region's edge half a pixel beyond the seed's centre,
    over the local step (mm); inf where there is no seed, -1 outside the regions."""
    w = labels.shape[1]
    for i, j in labels:
        v = -1.0
        if labels[i, j] >= 0:
            v = ti.math.inf
            k = near[i, j]
            if k >= 0:
                si = k // w
                sj = k - si * w
                dr = ti.cast(i - si, ti.f64) / res
                dc = ti.cast(j - sj, ti.f64) / res
                dz = ti.cast(z[i, j], ti.f64) - ti.cast(z[si, sj], ti.f64)
                v = (ti.sqrt(dr * dr + dc * dc + dz * dz) + 0.5 / res) / ti.cast(step[i, j], ti.f64)
        out[i, j] = ti.cast(v, ti.f32)


@ti.kernel
def compose(
    labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
    chord: ti.types.ndarray(dtype=ti.f32, ndim=2),
    dist: ti.types.ndarray(dtype=ti.f32, ndim=2),
    coarse: ti.types.ndarray(dtype=ti.f32, ndim=2),
    coarse_labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
    f: ti.i32,
    band_px: ti.f64,
    blend_px: ti.f64,
    out: ti.types.ndarray(dtype=ti.f32, ndim=2),
):
    """The fine field: the chord field within band_px of a seed, the bilinear interpolation of the coarse
    solution (block f, coarse pixel (I, J) at fine pixel (f I + f // 2, f J + f // 2)) beyond
    band_px + blend_px, linearly blended between; the chord field where a coarse neighbour is off the
    region or unsolved; -1 outside the regions."""
    hc, wc = coarse.shape[0], coarse.shape[1]
    half = f // 2
    for i, j in labels:
        lab = labels[i, j]
        v = -1.0
        if lab >= 0:
            ch = ti.cast(chord[i, j], ti.f64)
            d = ti.cast(dist[i, j], ti.f64)
            v = ch
            if d > band_px:
                y = ti.cast(i - half, ti.f64) / ti.cast(f, ti.f64)
                x = ti.cast(j - half, ti.f64) / ti.cast(f, ti.f64)
                i0 = ti.max(0, ti.min(hc - 2, ti.cast(ti.floor(y), ti.i32)))
                j0 = ti.max(0, ti.min(wc - 2, ti.cast(ti.floor(x), ti.i32)))
                ty = ti.min(1.0, ti.max(0.0, y - ti.cast(i0, ti.f64)))
                tx = ti.min(1.0, ti.max(0.0, x - ti.cast(j0, ti.f64)))
                ok = 1
                for a, b in ti.static(ti.ndrange(2, 2)):
                    if coarse_labels[i0 + a, j0 + b] != lab or not (coarse[i0 + a, j0 + b] < ti.math.inf):
                        ok = 0
                if ok == 1:
                    ub = ((1.0 - ty) * ((1.0 - tx) * ti.cast(coarse[i0, j0], ti.f64) + tx * ti.cast(coarse[i0, j0 + 1], ti.f64))
                          + ty * ((1.0 - tx) * ti.cast(coarse[i0 + 1, j0], ti.f64) + tx * ti.cast(coarse[i0 + 1, j0 + 1], ti.f64)))
                    t = ti.min(1.0, (d - band_px) / blend_px)
                    v = ub if not (ch < ti.math.inf) else (1.0 - t) * ch + t * ub
        out[i, j] = ti.cast(v, ti.f32)
