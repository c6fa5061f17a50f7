"""Per-label statistics and value binning over label images.

``label_stats`` gives, per label, the pixel count, the sum, the minimum and
the maximum of a value image, without atomics: the rows are cut into
``partial.shape[0]`` bands, one thread per band keeps its own partial
results, and the host folds the bands (a few dozen rows of n values) in a
fixed order, so the sums do not depend on thread timing.

``bin_values`` puts every pixel of a mask into one of k equal-width windows
of its value (the inclination groups of ``tpath.regions.groups``).

numpy twins: ``np.bincount`` and ``np.minimum.at`` / ``np.maximum.at``
(``tests/test_regions.py``). Checked on x64 (CPU).
"""

import taichi as ti


@ti.kernel
def label_stats(
    labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
    values: ti.types.ndarray(dtype=ti.f32, ndim=2),
    exclude: ti.types.ndarray(dtype=ti.u8, ndim=2),
    count: ti.types.ndarray(dtype=ti.i64, ndim=2),
    total: ti.types.ndarray(dtype=ti.f64, ndim=2),
    lo: ti.types.ndarray(dtype=ti.f64, ndim=2),
    hi: ti.types.ndarray(dtype=ti.f64, ndim=2),
):
    """Partial statistics (n_bands, n_labels) of ``values`` over pixels with label >= 0 and no ``exclude``.

    count/total must come in as 0 and lo/hi as +inf/-inf. Labels >= n_labels are ignored.
    """
    h = labels.shape[0]
    w = labels.shape[1]
    n_bands = count.shape[0]
    n = count.shape[1]
    rows = (h + n_bands - 1) // n_bands
    for band in range(n_bands):  # bands in parallel, each with its own partial results
        for i in range(band * rows, ti.min(h, band * rows + rows)):
            for j in range(w):
                lab = labels[i, j]
                if 0 <= lab < n and exclude[i, j] == 0:
                    v = ti.cast(values[i, j], ti.f64)
                    count[band, lab] += 1
                    total[band, lab] += v
                    lo[band, lab] = ti.min(lo[band, lab], v)
                    hi[band, lab] = ti.max(hi[band, lab], v)


@ti.kernel
def bin_values(
    values: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    lo: ti.f64,
    width: ti.f64,
    k: ti.i32,
    out: ti.types.ndarray(dtype=ti.i32, ndim=2),
):
    """out = min(floor((v - lo) / width), k - 1) inside the mask, -1 outside."""
    for i in range(values.shape[0]):  # rows in parallel
        for j in range(values.shape[1]):
            g = -1
            if mask[i, j] != 0:
                g = ti.min(ti.cast(ti.floor((ti.cast(values[i, j], ti.f64) - lo) / width), ti.i32), k - 1)
                g = ti.max(g, 0)
            out[i, j] = g
