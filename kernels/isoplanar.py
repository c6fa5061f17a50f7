"""Iso-planar benchmark kernels: the spacing limits of every pass row and the samples of all passes at once.

The benchmark (``tpath.isoplanar``) sees the Z-map in a frame with rows
across the passes and columns along the feed: the image itself for X passes,
its transpose for Y passes (``transposed``). The kernels read the images as
they are and swap the indices (a template argument), so no transposed or
float64 copy of an image is made.

- ``row_limits``: per frame row, the largest |cross slope| of its samples
  (the smallest cos(atan |cross slope|) is the host's 1 / sqrt(1 + g^2) of
  it: every rounded step of that is monotone), the largest convex cross-feed curvature (``tpath.isoplanar.
  cross_curvature``: the cross slope averaged over 2 half + 1 rows,
  differenced over 2 d rows, over (1 + g^2)^(3/2)), whether it holds a
  mask pixel and a sample, and the highest masked height. Strips of
  ``strip`` adjacent frame columns run in parallel (``rep``, as
  ``tpath.runtime.loop_rep``); a strip walks its columns one after the
  other, each down all frame rows with the column's float64 prefix sums of
  the cross slope (and int32 counts of the samples) in a ring of the last
  2 (d + half) + 2 values, so the curvature of row i - d - half is known at
  row i without any image-sized temporary. The pow of the curvature is
  taken only where the bend is convex and above the row's maximum so far by
  more than pow's rounding can hide. Each strip keeps its own row maxima;
  the host reduces the strips (max is exact in any order).
- ``sample_passes``: the height and slopes of every pass at every frame
  column, interpolated linearly between the two rows the pass lies between.

Bits: the prefix sums add the rows in order from the first (the first is
the value itself, as ``numpy.cumsum``), every window sum is the difference
of two prefix sums, and every expression has numpy's operations in numpy's
order, so with fast math off (``tpath.runtime.kernel_settings``) the results
equal the numpy twins (``tpath._reference.isoplanar_row_limits_reference``,
``isoplanar_sample_reference``) bit for bit. ``x ** 1.5`` is the C
library's ``pow`` in both on the CPU. Checked on x64 (CPU).
"""

import taichi as ti


@ti.func
def _at(a: ti.template(), i: ti.i32, j: ti.i32, transposed: ti.template()):
    """a at frame row i, column j: a[i, j], or a[j, i] for the transposed frame."""
    v = a[i, j]
    if ti.static(transposed):
        v = a[j, i]
    return v


@ti.func
def _finite32(v: ti.f32) -> ti.i32:
    return ti.cast((v == v) and (ti.abs(v) < ti.math.inf), ti.i32)


@ti.func
def _sample_ok(z: ti.template(), mask: ti.template(), gf: ti.template(), gc: ti.template(), i: ti.i32, j: ti.i32,
               transposed: ti.template()) -> ti.i32:
    """1 where frame pixel (i, j) is in the mask with a finite height and slopes."""
    return ti.cast(_at(mask, i, j, transposed) != 0, ti.i32) & _finite32(_at(z, i, j, transposed)) & _finite32(
        _at(gf, i, j, transposed)) & _finite32(_at(gc, i, j, transposed))


@ti.func
def _plus_zero(x: ti.f64) -> ti.f64:
    """0.0 + x as numpy adds it (-0.0 becomes +0.0), said without a constant that could be folded away."""
    return ti.select(x == 0.0, ti.f64(0.0), x)


@ti.func
def _next(slot: ti.i32, ring: ti.i32) -> ti.i32:
    """The ring slot after ``slot``."""
    nxt = slot + 1
    if nxt == ring:
        nxt = 0
    return nxt


@ti.kernel
def row_limits(
    z: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    gf: ti.types.ndarray(dtype=ti.f32, ndim=2),
    gc: ti.types.ndarray(dtype=ti.f32, ndim=2),
    half: ti.i32,
    d: ti.i32,
    span: ti.f64,
    strip: ti.i32,
    rep: ti.i32,
    ring_p: ti.types.ndarray(dtype=ti.f64, ndim=2),
    ring_c: ti.types.ndarray(dtype=ti.i32, ndim=2),
    row_g: ti.types.ndarray(dtype=ti.f64, ndim=2),
    row_k: ti.types.ndarray(dtype=ti.f64, ndim=2),
    row_flags: ti.types.ndarray(dtype=ti.i32, ndim=2),
    z_max: ti.types.ndarray(dtype=ti.f64, ndim=1),
    transposed: ti.template(),
    curvature: ti.template(),
):
    """Per-strip row limits of the frame (module doc).

    z, gf, gc : (H, W) float32 image height (mm), feed and cross slope (mm/mm); mask : (H, W) uint8;
    half, d : the curvature's averaging half-width and differencing distance (rows); span :
    resolution / (2 d) (1/mm); strip : frame columns per strip; ring_p (R, S) float64 and ring_c (R, S)
    int32 scratch, R = 2 (d + half) + 2. Updated in place, (S, n_cross) per strip s (zeros on entry):
    row_g float64 the largest |cross slope| of the row's samples, row_k float64 (1/mm, >= 0; with
    ``curvature``) the largest convex curvature, row_flags int32 (bit 0: a mask pixel, bit 1: a sample);
    out: z_max (S,) float64 the highest masked height (NaN if one is NaN, -inf if none).
    """
    n = z.shape[0]
    nf = z.shape[1]
    if ti.static(transposed):
        n = z.shape[1]
        nf = z.shape[0]
    ring = ring_p.shape[0]
    n_strips = (nf + strip - 1) // strip
    width = ti.cast(2 * half + 1, ti.f64)
    for t in range(n_strips * rep):
        if t % rep == 0:
            s = t // rep
            top = ti.f64(-ti.math.inf)
            top_nan = 0
            for j in range(s * strip, ti.min(s * strip + strip, nf)):
                # ring slots of the prefix sums row i reads and writes: P[i], P[i + 1] and the window ends of
                # the means at rows r + d ([r + d - half, r + d + half]) and r - d, r = i - d - half
                cur, nxt = 0, 1 % ring
                a_lo = (ring - 2 * half) % ring
                b_hi = (1 + ring - 2 * d) % ring
                b_lo = (2 * ring - 2 * d - 2 * half) % ring
                if ti.static(curvature):
                    ring_p[0, s] = 0.0
                    ring_c[0, s] = 0
                for i in range(n):
                    m = _at(mask, i, j, transposed) != 0
                    zv = _at(z, i, j, transposed)
                    ok = _sample_ok(z, mask, gf, gc, i, j, transposed)
                    g = ti.cast(_at(gc, i, j, transposed), ti.f64)
                    if m:
                        row_flags[s, i] |= 1
                        if ti.math.isnan(zv):
                            top_nan = 1
                        else:
                            top = ti.max(top, ti.cast(zv, ti.f64))
                    if ok:
                        row_flags[s, i] |= 2
                        row_g[s, i] = ti.max(row_g[s, i], ti.abs(g))
                    if ti.static(curvature):
                        g0 = ti.f64(0.0)
                        if ok:
                            g0 = g
                        p = g0
                        c = ok
                        if i > 0:
                            p = ring_p[cur, s] + g0
                            c = ring_c[cur, s] + ok
                        ring_p[nxt, s] = p
                        ring_c[nxt, s] = c
                        r = i - d - half
                        if r >= d and r - d - half >= 0:
                            full = (c - ring_c[a_lo, s] == 2 * half + 1) and (
                                ring_c[b_hi, s] - ring_c[b_lo, s] == 2 * half + 1)
                            if full:
                                mean_hi = (p - ring_p[a_lo, s]) / width
                                mean_lo = (ring_p[b_hi, s] - ring_p[b_lo, s]) / width
                                zvv = (mean_hi - mean_lo) * span
                                # only a convex bend can raise the maximum, and only where it is above the
                                # maximum so far by more than pow's rounding: t sqrt(t) (1 - 1e-12) < pow(t, 1.5)
                                kmax = row_k[s, r]
                                if -zvv > 0.0 and _sample_ok(z, mask, gf, gc, r, j, transposed):
                                    gr = ti.cast(_at(gc, r, j, transposed), ti.f64)
                                    tt = 1.0 + gr * gr
                                    if -zvv > kmax * (tt * ti.sqrt(tt) * (1.0 - 1e-12)):
                                        row_k[s, r] = ti.max(kmax, ti.max(-zvv, 0.0) / ti.pow(tt, 1.5))
                        cur, nxt = nxt, _next(nxt, ring)
                        a_lo, b_hi, b_lo = _next(a_lo, ring), _next(b_hi, ring), _next(b_lo, ring)
            z_max[s] = top
            if top_nan:
                z_max[s] = ti.f64(ti.math.nan)


@ti.kernel
def sample_passes(
    z: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    gf: ti.types.ndarray(dtype=ti.f32, ndim=2),
    gc: ti.types.ndarray(dtype=ti.f32, ndim=2),
    i0: ti.types.ndarray(dtype=ti.i32, ndim=1),
    f: ti.types.ndarray(dtype=ti.f64, ndim=1),
    valid: ti.types.ndarray(dtype=ti.u8, ndim=2),
    zs: ti.types.ndarray(dtype=ti.f64, ndim=2),
    gfs: ti.types.ndarray(dtype=ti.f64, ndim=2),
    gcs: ti.types.ndarray(dtype=ti.f64, ndim=2),
    transposed: ti.template(),
):
    """The samples of every pass (module doc).

    z, gf, gc : (H, W) float32 image height and slopes; mask : (H, W) uint8; i0 : (P,) int32 the frame
    row below each pass (-1: outside the image, no samples); f : (P,) float64 the weight of the row
    above (0: on the row i0). Out, (P, n_feed): valid uint8, zs, gfs, gcs float64 (NaN where not valid).
    """
    nf = z.shape[1]
    if ti.static(transposed):
        nf = z.shape[0]
    for p in range(i0.shape[0]):
        for j in range(nf):
            ii = i0[p]
            w = f[p]
            v = 0
            if ii >= 0:
                v = _sample_ok(z, mask, gf, gc, ii, j, transposed)
                if w > 0.0 and v:
                    v = _sample_ok(z, mask, gf, gc, ii + 1, j, transposed)
            valid[p, j] = ti.cast(v, ti.u8)
            a0 = ti.f64(ti.math.nan)
            a1 = ti.f64(ti.math.nan)
            a2 = ti.f64(ti.math.nan)
            if v:
                a0 = _plus_zero(1.0 * ti.cast(_at(z, ii, j, transposed), ti.f64))
                a1 = _plus_zero(1.0 * ti.cast(_at(gf, ii, j, transposed), ti.f64))
                a2 = _plus_zero(1.0 * ti.cast(_at(gc, ii, j, transposed), ti.f64))
                if w > 0.0:
                    u = 1.0 - w
                    a0 = _plus_zero(u * ti.cast(_at(z, ii, j, transposed), ti.f64)) + w * ti.cast(
                        _at(z, ii + 1, j, transposed), ti.f64)
                    a1 = _plus_zero(u * ti.cast(_at(gf, ii, j, transposed), ti.f64)) + w * ti.cast(
                        _at(gf, ii + 1, j, transposed), ti.f64)
                    a2 = _plus_zero(u * ti.cast(_at(gc, ii, j, transposed), ti.f64)) + w * ti.cast(
                        _at(gc, ii + 1, j, transposed), ti.f64)
            zs[p, j] = a0
            gfs[p, j] = a1
            gcs[p, j] = a2
