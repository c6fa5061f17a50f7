"""Iso-planar benchmark kernels: the spacing limits of every pass row, the samples and the contact points of all passes.

The benchmark (``tpath.isoplanar``) sees the Z-map in a frame with rows
across the passes and columns along the feed: the image itself for X passes,
its transpose for Y passes (``transposed``). The kernels read the images as
they are and swap the indices (a template argument), so no transposed or
float64 copy of an image is made.

- ``row_limits``: per frame row, the largest |cross slope| of its samples
  (the smallest cos(atan |cross slope|) is the host's 1 / sqrt(1 + g^2) of
  it: every rounded step of that is monotone), the largest convex
  cross-feed curvature (``tpath.isoplanar.cross_curvature``: the cross
  slope averaged over 2 half + 1 rows, differenced over 2 d rows, over
  (1 + g^2)^(3/2)), whether it holds a mask pixel and a sample, and the
  highest masked height. Strips of ``strip`` adjacent frame columns run in
  parallel (``rep``, as ``tpath.runtime.loop_rep``), each walking down the
  frame rows with its columns side by side. Each column keeps, in a ring
  of the last 2 (d + half) + 2 rows, the float64 prefix sums of its cross
  slopes, the window means (NaN where a window is not all samples: the
  column's run of samples down to the window's last row is shorter) and
  the rows' slopes (NaN off the samples), so the curvature of row
  i - d - half is known at row i without any image-sized temporary. The
  pow of the curvature is taken only where bend^2 / (1 + g^2)^3 is within
  1e-9 of the row's largest in the strip (no rounding can hide a larger
  curvature elsewhere). Each strip writes its own row maxima; the host
  reduces the strips (max is exact in any order).
- ``sample_passes``: the height and slopes of every pass at every frame
  column, interpolated linearly between the two rows the pass lies between.
- ``place_runs``: every run's contact points, normals and tool axes
  (``tpath.isoplanar.contacts``), written straight into the path.

Bits: the prefix sums add the rows in order from the first (the first is
the value itself, as ``numpy.cumsum``), every window sum is the difference
of two prefix sums, and every expression has numpy's operations in numpy's
order, so with fast math off (``tpath.runtime.kernel_settings``) the results
equal the numpy twins (``tpath._reference.isoplanar_row_limits_reference``,
``isoplanar_sample_reference``, ``tpath.isoplanar.contacts``; the planner as a
whole ``tpath._reference.isoplanar_reference``) bit for bit. ``x ** 1.5`` is the C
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
    return ti.cast(ti.abs(v) < ti.math.inf, ti.i32)  # false for NaN too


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
def _pixel(z: ti.template(), mask: ti.template(), gf: ti.template(), gc: ti.template(), ring_p: ti.template(),
           ring_m: ti.template(), ring_g: ti.template(), run: ti.template(), i: ti.i32, j: ti.i32, cur: ti.i32,
           nxt: ti.i32, a_lo: ti.i32, b_hi: ti.i32, r_at: ti.i32, half: ti.i32, d: ti.i32, span: ti.f64,
           transposed: ti.template(), curvature: ti.template()):
    """Frame pixel (i, j). Ring column j holds, at slot (k + 1) % R for row k, the prefix sum P[k + 1] of
    the column's cross slopes (P[i] at cur; P[i + 1] and row i's values go to nxt; P[i - 2 half] at a_lo),
    the mean over rows [k - 2 half, k] (NaN unless all are samples) and the row's cross slope (NaN unless a
    sample); run[j] counts the samples in a row down to row i. The curvature of row r = i - d - half needs
    the means of rows r + d = i (at nxt) and r - d (at b_hi) and r's slope (at r_at).

    Returns (height where in the mask else -inf, flags (bit 0: in the mask, bit 1: a sample), |cross slope|
    of a sample else 0, -z_vv at pixel (r, j) where it is a convex sample with both windows full else 0,
    1 + g^2 there with g its cross slope).
    """
    m = _at(mask, i, j, transposed) != 0
    zv = ti.f64(-ti.math.inf)
    if m:
        zv = ti.cast(_at(z, i, j, transposed), ti.f64)
    ok = _sample_ok(z, mask, gf, gc, i, j, transposed)
    g32 = _at(gc, i, j, transposed)
    g = ti.cast(g32, ti.f64)
    flags = ti.cast(m, ti.i32) | (ok << 1)
    gabs = ti.f64(0.0)
    if ok:
        gabs = ti.abs(g)
    bend = ti.f64(0.0)
    tt = ti.f64(1.0)
    if ti.static(curvature):
        g0 = ti.f64(0.0)
        gs = ti.f32(ti.math.nan)
        if ok:
            g0 = g
            gs = g32
        p = g0  # numpy.cumsum: the first prefix is the value itself
        c = ok
        if i > 0:
            p = ring_p[cur, j] + g0
            if ok:
                c = run[j] + 1
        run[j] = c
        mean = ti.f64(ti.math.nan)
        if c >= 2 * half + 1:  # a full window: numpy's (cs[hi] - cs[lo]) / (2 half + 1)
            mean = (p - ring_p[a_lo, j]) / ti.cast(2 * half + 1, ti.f64)
        ring_p[nxt, j] = p
        ring_m[nxt, j] = mean
        ring_g[nxt, j] = gs
        r = i - d - half
        if r >= d and r - d - half >= 0:
            zvv = (mean - ring_m[b_hi, j]) * span  # NaN unless both windows are full
            gr = ti.cast(ring_g[r_at, j], ti.f64)  # NaN unless row r is a sample
            if -zvv > 0.0 and not ti.math.isnan(gr):
                bend = -zvv
                tt = 1.0 + gr * gr
    return ti.Vector([zv, ti.cast(flags, ti.f64), gabs, bend, tt], dt=ti.f64)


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
    ring_m: ti.types.ndarray(dtype=ti.f64, ndim=2),
    ring_g: ti.types.ndarray(dtype=ti.f32, ndim=2),
    run: ti.types.ndarray(dtype=ti.i32, ndim=1),
    bends: ti.types.ndarray(dtype=ti.f64, ndim=2),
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
    resolution / (2 d) (1/mm); strip : frame columns per strip; scratch: ring_p, ring_m (R, n_feed) float64,
    ring_g (R, n_feed) float32 (R = 2 (d + half) + 2), run (n_feed,) int32, bends (2, n_feed) float64. Out, (S, n_cross) per
    strip s: row_g float64 the largest |cross slope| of the row's samples (0: none), row_k float64 (1/mm,
    >= 0; with ``curvature``) the largest convex curvature, row_flags int32 (bit 0: a mask pixel, bit 1: a
    sample); z_max (S,) float64 the highest masked height (NaN if one is NaN, -inf if none).

    A strip walks down the frame rows with its columns side by side. The curvature's pow is taken only
    where the bend's square over (1 + g^2)^3 is within 1e-9 of the row's largest (that rounding cannot
    hide a larger curvature than the ones taken).
    """
    n = z.shape[0]
    nf = z.shape[1]
    if ti.static(transposed):
        n = z.shape[1]
        nf = z.shape[0]
    ring = ring_p.shape[0]
    n_strips = (nf + strip - 1) // strip
    for t in range(n_strips * rep):
        if t % rep == 0:
            s = t // rep
            j0 = s * strip
            j1 = ti.min(j0 + strip, nf)
            top = ti.f64(-ti.math.inf)
            top_nan = 0
            if ti.static(curvature):
                for j in range(j0, j1):
                    ring_p[0, j] = 0.0
            for i in range(n):
                cur, nxt = i % ring, (i + 1) % ring
                a_lo = (i + ring - 2 * half) % ring
                b_hi = (i + 1 + ring - 2 * d) % ring
                r_at = (i + 1 + ring - d - half) % ring
                flags = 0
                gmax = ti.f64(0.0)
                lead_n, lead_d = ti.f64(0.0), ti.f64(1.0)  # the largest bend^2 / (1 + g^2)^3 of row r so far
                for j in range(j0, j1):
                    o = _pixel(z, mask, gf, gc, ring_p, ring_m, ring_g, run, i, j, cur, nxt, a_lo, b_hi, r_at, half, d,
                               span, transposed, curvature)
                    if ti.math.isnan(o[0]):
                        top_nan = 1
                    else:
                        top = ti.max(top, o[0])
                    flags |= ti.cast(o[1], ti.i32)
                    gmax = ti.max(gmax, o[2])
                    if ti.static(curvature):
                        bends[0, j] = o[3]
                        bends[1, j] = o[4]
                        if o[3] > 0.0:
                            b2, t3 = o[3] * o[3], o[4] * o[4] * o[4]
                            if b2 * lead_d > lead_n * t3:
                                lead_n, lead_d = b2, t3
                row_flags[s, i] = flags
                row_g[s, i] = gmax
                if ti.static(curvature):
                    r = i - d - half
                    kmax = ti.f64(0.0)
                    if lead_n > 0.0:
                        for j in range(j0, j1):
                            b = bends[0, j]
                            tt = bends[1, j]
                            if b > 0.0 and (b * b) * lead_d >= lead_n * (tt * tt * tt) * (1.0 - 1e-9):
                                kmax = ti.max(kmax, ti.max(b, 0.0) / ti.pow(tt, 1.5))
                    row_k[s, i] = 0.0
                    if r >= 0:
                        row_k[s, r] = kmax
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


@ti.func
def _norm3(a: ti.f64, b: ti.f64, c: ti.f64) -> ti.f64:
    """sqrt((a^2 + b^2) + c^2): ``numpy.linalg.norm`` of a 3-vector along the last axis (the same order)."""
    return ti.sqrt((a * a + b * b) + c * c)


@ti.kernel
def place_runs(
    zs: ti.types.ndarray(dtype=ti.f64, ndim=2),
    gfs: ti.types.ndarray(dtype=ti.f64, ndim=2),
    gcs: ti.types.ndarray(dtype=ti.f64, ndim=2),
    u: ti.types.ndarray(dtype=ti.f64, ndim=1),
    row: ti.types.ndarray(dtype=ti.i32, ndim=1),
    first: ti.types.ndarray(dtype=ti.i32, ndim=1),
    count: ti.types.ndarray(dtype=ti.i32, ndim=1),
    sign: ti.types.ndarray(dtype=ti.f64, ndim=1),
    v: ti.types.ndarray(dtype=ti.f64, ndim=1),
    pass_no: ti.types.ndarray(dtype=ti.i32, ndim=1),
    start: ti.types.ndarray(dtype=ti.i64, ndim=1),
    cos_lead: ti.f64,
    sin_lead: ti.f64,
    zero: ti.f64,
    rep: ti.i32,
    cc: ti.types.ndarray(dtype=ti.f64, ndim=2),
    nrm: ti.types.ndarray(dtype=ti.f64, ndim=2),
    axis: ti.types.ndarray(dtype=ti.f64, ndim=2),
    move: ti.types.ndarray(dtype=ti.u8, ndim=1),
    curve_id: ti.types.ndarray(dtype=ti.i32, ndim=1),
    cut: ti.u8,
    link: ti.u8,
    transposed: ti.template(),
):
    """Contact points, normals and tool axes of every run's samples, written straight into the path.

    zs, gfs, gcs : (P, n_feed) float64 the passes' samples (``sample_passes``); u : (n_feed,) float64 feed
    position (mm) of each frame column; per run (K,): row its pass's row in the samples, first its first
    frame column, count its samples, sign its direction (+1: towards +feed, its columns first, first + 1,
    ...; -1: first, first - 1, ...), v its cross position (mm), pass_no its curve id, start the index of
    its first point in the path. cos_lead, sin_lead : of the lead angle; zero : 0.0 (an argument, so that
    0 * x keeps its sign as numpy's). Out at start .. start + count - 1: cc (mm), nrm, axis (N, 3)
    float64, move (``cut``, the first ``link``), curve_id.

    As ``tpath.isoplanar.contacts`` (numpy twin): n = (-gx, -gy, 1) / |.|; t = s (1, 0, g_feed) in the
    feed direction, made orthogonal to n and unit; axis = unit(cos n + sin t); every norm sums its
    squares in order.
    """
    for t in range(row.shape[0] * rep):
        if t % rep == 0:
            k = t // rep
            p = row[k]
            sg = sign[k]
            for e in range(count[k]):
                col = first[k] + e
                if sg < 0.0:
                    col = first[k] - e
                dst = start[k] + e
                z = zs[p, col]
                g_f = gfs[p, col]
                g_c = gcs[p, col]
                gx, gy = g_f, g_c
                if ti.static(transposed):
                    gx, gy = g_c, g_f
                n0, n1, n2 = -gx, -gy, ti.f64(1.0)
                nn = _norm3(n0, n1, n2)
                n0, n1, n2 = n0 / nn, n1 / nn, n2 / nn
                t0, t1, t2 = sg * 1.0, zero * 1.0, sg * g_f
                if ti.static(transposed):
                    t0, t1 = zero * 1.0, sg * 1.0
                dot = (t0 * n0 + t1 * n1) + t2 * n2
                t0, t1, t2 = t0 - dot * n0, t1 - dot * n1, t2 - dot * n2
                tn = _norm3(t0, t1, t2)
                t0, t1, t2 = t0 / tn, t1 / tn, t2 / tn
                a0, a1, a2 = cos_lead * n0 + sin_lead * t0, cos_lead * n1 + sin_lead * t1, cos_lead * n2 + sin_lead * t2
                an = _norm3(a0, a1, a2)
                x, y = u[col], v[k] * 1.0
                if ti.static(transposed):
                    x, y = v[k] * 1.0, u[col]
                cc[dst, 0], cc[dst, 1], cc[dst, 2] = x, y, z
                nrm[dst, 0], nrm[dst, 1], nrm[dst, 2] = n0, n1, n2
                axis[dst, 0], axis[dst, 1], axis[dst, 2] = a0 / an, a1 / an, a2 / an
                move[dst] = cut
                if e == 0:
                    move[dst] = link
                curve_id[dst] = pass_no[k]
