"""The scallop and gouge of a swept image in one pass over its pixels (``tpath.verify.assess``).

A thread per row. For each pixel: reached = on the mask, machined below
``empty`` (and not NaN) and a finite design height; the scallop image is
machined - reference there (float32, NaN elsewhere), and the row's
reductions are kept in ``stats``: the least machined - design over reached
pixels (the gouge), over the interior reached pixels the largest vertical
scallop and the largest scallop along the normal, s * cos(theta) with
cos(theta) = 1 / sqrt(1 + gx^2 + gy^2) in float64 (numpy's expression and
order), whether a NaN entered either (numpy's max is then NaN), the interior
pixels not reached and the counts of reached and interior reached pixels. float32 differences and float64 products as numpy forms them: the
same bits as the numpy twin (``tpath._reference.assess_reference``).
"""

import taichi as ti

#: columns of a row's ``stats``
GOUGE_MIN, MAX_VERTICAL, MAX_NORMAL, NAN_VERTICAL, NAN_NORMAL, UNCUT, N_REACHED, N_INNER = range(8)
STATS = 8


@ti.kernel
def assess_rows(
    machined: ti.types.ndarray(dtype=ti.f32, ndim=2),
    design: ti.types.ndarray(dtype=ti.f32, ndim=2),
    reference: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    interior: ti.types.ndarray(dtype=ti.u8, ndim=2),
    gx: ti.types.ndarray(dtype=ti.f32, ndim=2),
    gy: ti.types.ndarray(dtype=ti.f32, ndim=2),
    empty: ti.f32,
    machined_out: ti.types.ndarray(dtype=ti.f32, ndim=2),
    scallop: ti.types.ndarray(dtype=ti.f32, ndim=2),
    normal: ti.types.ndarray(dtype=ti.f64, ndim=2),
    want_normal: ti.i32,
    normal_from: ti.f64,
    stats: ti.types.ndarray(dtype=ti.f64, ndim=2),
):
    """machined, design, reference, gx, gy (H, W) float32 mm (machined: NaN or >= ``empty`` where no ball
    reaches; reference: the surface the scallop is measured from, ``design`` itself when there is none),
    mask, interior (H, W) uint8. Writes machined_out (H, W) float32 (machined, NaN where not reached),
    scallop (H, W) float32, with ``want_normal`` normal (H, W) float64 (the normal scallop of the vertical
    gap machined - design on the interior reached pixels where that gap exceeds ``normal_from`` mm, -inf
    elsewhere: the normal scallop is never above the vertical gap), and stats (H, STATS) float64.
    """
    h = machined.shape[0]
    w = machined.shape[1]
    nan32 = ti.bit_cast(ti.cast(0x7FC00000, ti.i32), ti.f32)  # numpy's NaN, bit for bit
    for iy in range(h):
        g_min = ti.cast(0.0, ti.f64)
        v_max = ti.cast(0.0, ti.f64)
        n_max = ti.cast(0.0, ti.f64)
        nan_v = 0
        nan_n = 0
        uncut = 0
        n_reached = 0
        n_inner = 0
        for ix in range(w):
            m = machined[iy, ix]
            z = design[iy, ix]
            hit = not ti.math.isnan(m) and m < empty
            machined_out[iy, ix] = m if hit else nan32
            inner = interior[iy, ix] != 0
            if inner and not hit:
                uncut += 1
            s = nan32
            nv = -ti.cast(ti.math.inf, ti.f64)
            if hit and mask[iy, ix] != 0 and ti.abs(z) < ti.math.inf:
                gap = m - z
                g_min = ti.cast(gap, ti.f64) if n_reached == 0 else ti.min(g_min, ti.cast(gap, ti.f64))
                n_reached += 1
                s = m - reference[iy, ix]
                if inner:
                    gxv = gx[iy, ix]
                    gyv = gy[iy, ix]
                    if ti.math.isnan(s):
                        nan_v = 1
                    v_max = ti.cast(s, ti.f64) if n_inner == 0 else ti.max(v_max, ti.cast(s, ti.f64))
                    # s * cos(theta) <= s for s >= 0 (cos <= 1, rounded too): a pixel whose s is not above the
                    # row's largest normal scallop so far (>= 0) cannot raise it, and needs no cos unless its
                    # inputs could make the product NaN, or its normal scallop image value is wanted
                    need = n_inner == 0 or not (n_max >= 0.0 and ti.cast(s, ti.f64) <= n_max)
                    need = need or not (ti.abs(gxv) < ti.math.inf and ti.abs(gyv) < ti.math.inf
                                        and ti.abs(s) < ti.math.inf)
                    want = want_normal != 0 and ti.cast(gap, ti.f64) > normal_from
                    if need or want:
                        a = ti.cast(gxv, ti.f64)
                        b = ti.cast(gyv, ti.f64)
                        cos_t = 1.0 / ti.sqrt(1.0 + a * a + b * b)
                        sn = ti.cast(s, ti.f64) * cos_t
                        if ti.math.isnan(sn):
                            nan_n = 1
                        n_max = sn if n_inner == 0 else ti.max(n_max, sn)
                        if want:
                            nv = ti.cast(gap, ti.f64) * cos_t
                    n_inner += 1
            scallop[iy, ix] = s
            if want_normal != 0:
                normal[iy, ix] = nv
        stats[iy, 0] = g_min
        stats[iy, 1] = v_max
        stats[iy, 2] = n_max
        stats[iy, 3] = ti.cast(nan_v, ti.f64)
        stats[iy, 4] = ti.cast(nan_n, ti.f64)
        stats[iy, 5] = ti.cast(uncut, ti.f64)
        stats[iy, 6] = ti.cast(n_reached, ti.f64)
        stats[iy, 7] = ti.cast(n_inner, ti.f64)
