"""Per-label statistics and value binning over label images.

``label_stats`` gives, per label, the pixel count, the sum, the minimum and
the maximum of a value image, without atomics: the rows are cut into
``partial.shape[0]`` bands, one thread per band keeps its own partial
results, and the host folds the bands (a few dozen rows of n values) in a
fixed order, so the sums do not depend on thread timing. Along a row, a
run of one label is summed in registers and added to the band's partial
result when the label changes.

``bin_values`` puts every pixel of a mask into one of k equal-width windows
of its value (the inclination groups of ``tpath.regions.groups``).

numpy twins: ``np.bincount`` and ``np.minimum.at`` / ``np.maximum.at``
(``tests/test_regions.py``). Checked on x64 (CPU).
"""

import functools

import taichi as ti

from . import lanes as ln


@ti.func
def _flush(count: ti.template(), total: ti.template(), lo: ti.template(), hi: ti.template(),
           band: ti.i32, lab: ti.i32, n: ti.i64, s: ti.f64, a: ti.f64, b: ti.f64):
    count[band, lab] += n
    total[band, lab] += s
    lo[band, lab] = ti.min(lo[band, lab], a)
    hi[band, lab] = ti.max(hi[band, lab], b)


@ti.func
def run_max(hi: ti.template(), band: ti.i32, lab: ti.i32, v: ti.f64, cur: ti.template(), m: ti.template()):
    """Take value v of a pixel of label lab into a row's run (label cur, maximum m, both in registers):
    a new label first folds the run's maximum into hi[band, cur]. ``run_max_end`` folds the last run.
    (The per-label maxima of ``kernels.blocks.label_block_max`` and ``kernels.boxfilter.convex_curvature``.)"""
    if lab != cur:
        if cur >= 0:
            hi[band, cur] = ti.max(hi[band, cur], m)
        cur = lab
        m = -ti.math.inf
    m = ti.max(m, v)


@ti.func
def run_max_end(hi: ti.template(), band: ti.i32, cur: ti.i32, m: ti.f64):
    """Fold a row's last run (see ``run_max``) into hi[band, cur]."""
    if cur >= 0:
        hi[band, cur] = ti.max(hi[band, cur], m)


@ti.kernel
def label_stats(
    labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
    values: ti.types.ndarray(dtype=ti.f32, ndim=2),
    exclude: ti.types.ndarray(dtype=ti.u8, ndim=2),
    count: ti.types.ndarray(dtype=ti.i64, ndim=2),
    total: ti.types.ndarray(dtype=ti.f64, ndim=2),
    lo: ti.types.ndarray(dtype=ti.f64, ndim=2),
    hi: ti.types.ndarray(dtype=ti.f64, ndim=2),
    rep: ti.i32,
):
    """Partial statistics (n_bands, n_labels) of ``values`` over pixels with label >= 0 and no ``exclude``.

    count/total must come in as 0 and lo/hi as +inf/-inf. Labels >= n_labels are ignored.
    rep : ``tpath.runtime.loop_rep()`` (one band per task).
    """
    h = labels.shape[0]
    w = labels.shape[1]
    n_bands = count.shape[0]
    n = count.shape[1]
    rows = (h + n_bands - 1) // n_bands
    for t_b in range(n_bands * rep):  # bands in parallel, each with its own partial results
        if t_b % rep != 0:
            continue
        band = t_b // rep
        for i in range(band * rows, ti.min(h, band * rows + rows)):
            # runs of one label along the row are summed in registers, then flushed
            cur = -1
            c_n = ti.i64(0)
            c_sum = ti.f64(0.0)
            c_lo = ti.f64(ti.math.inf)
            c_hi = ti.f64(-ti.math.inf)
            for j in range(w):
                lab = labels[i, j]
                if 0 <= lab < n and exclude[i, j] == 0:
                    if lab != cur:
                        if cur >= 0:
                            _flush(count, total, lo, hi, band, cur, c_n, c_sum, c_lo, c_hi)
                        cur = lab
                        c_n = 0
                        c_sum = 0.0
                        c_lo = ti.math.inf
                        c_hi = -ti.math.inf
                    v = ti.cast(values[i, j], ti.f64)
                    c_n += 1
                    c_sum += v
                    c_lo = ti.min(c_lo, v)
                    c_hi = ti.max(c_hi, v)
            if cur >= 0:
                _flush(count, total, lo, hi, band, cur, c_n, c_sum, c_lo, c_hi)


@ti.kernel
def bin_values(
    values: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    lo: ti.f64,
    width: ti.f64,
    k: ti.i32,
    out: ti.types.ndarray(dtype=ti.i32, ndim=2),
):
    """out = clip(floor((v - lo) / width), 0, k - 1) inside the mask, -1 outside."""
    for i in range(values.shape[0]):  # rows in parallel
        for j in range(values.shape[1]):
            g = -1
            if mask[i, j] != 0:
                q = ti.min(ti.max((ti.cast(values[i, j], ti.f64) - lo) / width, -1.0), ti.cast(k, ti.f64))
                g = ti.max(ti.min(ti.cast(ti.floor(q), ti.i32), k - 1), 0)  # clamped first: no int32 overflow
            out[i, j] = g



@functools.cache
def bin_values_lanes():
    """:func:`bin_values` 16 pixels at a time in SIMD vectors (CPU): the same bins.

    values (H, W / 4) 4-vectors of float32, mask (H, W / 4) 4-vectors of
    uint8, lo, width, k, out (H, W / 4) 4-vectors of int32 (W a multiple of
    4). floor((v - lo) / width), clamped to [-1, k] first, is taken as
    the float64 to int32 truncation lane by lane: the same as floor where
    it is >= 0, and any negative index is clipped to 0 either way. The last
    block of a row writes only its groups inside the image. Compile and call it inside
    ``tpath.runtime.kernel_settings(lanes=True)``.
    """

    @ti.kernel
    def kernel(values: ti.types.ndarray(dtype=ln.F4, ndim=2), mask: ti.types.ndarray(dtype=ln.U4, ndim=2), lo: ti.f64,
               width: ti.f64, k: ti.i32, out: ti.types.ndarray(dtype=ln.I4, ndim=2)):
        n4 = values.shape[1]
        for i in range(values.shape[0]):  # rows in parallel
            for jb in range((n4 + 3) // 4):
                g0 = 4 * jb
                x = ln.f64(ln.load(values, i, g0, 4), 16) - lo
                q = ti.min(ti.max(x / width, -1.0), ti.cast(k, ti.f64))  # clamped first: no int32 overflow
                b = ti.Vector([ti.cast(q[t], ti.i32) for t in ti.static(range(16))])
                b = ti.max(ti.min(b, k - 1), 0)
                on = ti.cast(ln.load(mask, i, g0, 4), ti.i32)
                ln.store(out, i, g0, ti.select(on != 0, b, -1), 4)

    return kernel
