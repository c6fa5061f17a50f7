"""Masked box filters on a Z-map-sized image: tool-scale smoothing and curvature.

Both kernels are separable running-sum box filters (O(1) per pixel for any
width) with zero padding, the same as ``scipy.ndimage.uniform_filter(...,
mode="constant")`` but as window *sums* accumulated in float64 (the
normalisation by the mask's own window sum cancels the box area):

- ``smooth_masked``: normalised convolution of theta over ``support`` with
  two passes of a box of half-width ``half`` (``tpath.regions.smooth_theta``);
- ``convex_curvature``: the gradient averaged over the ball's footprint,
  differenced over ``d`` pixels, and the convex normal curvature from the
  Hessian's smallest eigenvalue (``tpath.stepover.convex_curvature``).

Rows run in parallel for the horizontal pass and columns for the vertical
one; pixel loops are nested range loops (a struct-for over an ndarray
decomposes every index and is several times slower on the CPU). numpy twins: ``tpath._reference.smooth_theta_reference`` and
``convex_curvature_reference``. Checked on x64 (CPU).
"""

import taichi as ti


@ti.func
def _box(src: ti.template(), dst: ti.template(), n_ch: ti.i32, half: ti.i32, transpose: ti.template()):
    """One box pass along rows: (H, W * C) -> (H, W * C), or written transposed -> (W, H * C).

    dst[i, j * C + c] (or dst[j, i * C + c]) = sum of src[i, (j - half ..
    j + half) * C + c] (zero outside), accumulated in float64. Two
    transposed calls give the 2-D box sum in the original orientation with
    every read contiguous (a pass down the columns would stride through
    memory); the writes of a transposed call stride, so passes that can
    stay in their orientation do.
    """
    h = src.shape[0]
    w = src.shape[1] // n_ch
    for i in range(h):  # rows in parallel
        for c in range(n_ch):
            acc = ti.f64(0.0)
            for j in range(w + half):
                if j < w:
                    acc += ti.cast(src[i, j * n_ch + c], ti.f64)
                k = j - 2 * half - 1
                if k >= 0:
                    acc -= ti.cast(src[i, k * n_ch + c], ti.f64)
                o = j - half
                if o >= 0:
                    if ti.static(transpose):
                        dst[o, i * n_ch + c] = ti.cast(acc, ti.f32)
                    else:
                        dst[i, o * n_ch + c] = ti.cast(acc, ti.f32)


@ti.kernel
def smooth_masked(
    theta: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    support: ti.types.ndarray(dtype=ti.u8, ndim=2),
    half: ti.i32,
    a: ti.types.ndarray(dtype=ti.f32, ndim=2),
    a_t: ti.types.ndarray(dtype=ti.f32, ndim=2),
    b: ti.types.ndarray(dtype=ti.f32, ndim=2),
    b_t: ti.types.ndarray(dtype=ti.f32, ndim=2),
    out: ti.types.ndarray(dtype=ti.f32, ndim=2),
):
    """out = box2(theta * support) / box2(support) on support, theta elsewhere in the mask, NaN outside.

    a : (H, 2 W) float32 scratch (theta and support interleaved) and a_t :
    (W, 2 H) the same memory; b, b_t a second such buffer. box2 is two
    passes of a (2 half + 1) box along each axis: both along the rows, one
    transposing pass, both along the columns (as rows), one transposing back.
    """
    for i in range(theta.shape[0]):  # rows in parallel
        for j in range(theta.shape[1]):
            on = support[i, j] != 0
            a[i, 2 * j] = ti.select(on, theta[i, j], 0.0)
            a[i, 2 * j + 1] = ti.select(on, 1.0, 0.0)
    _box(a, b, 2, half, False)
    _box(b, a_t, 2, half, True)
    _box(a_t, b_t, 2, half, False)
    _box(b_t, a, 2, half, True)
    for i in range(theta.shape[0]):  # rows in parallel
        for j in range(theta.shape[1]):
            v = ti.math.nan
            if mask[i, j] != 0:
                v = theta[i, j]
                den = a[i, 2 * j + 1]
                if support[i, j] != 0 and den > 0.5:  # den counts pixels
                    v = a[i, 2 * j] / den
            out[i, j] = v


@ti.kernel
def convex_curvature(
    gx: ti.types.ndarray(dtype=ti.f32, ndim=2),
    gy: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    half: ti.i32,
    d: ti.i32,
    span: ti.f32,
    min_count: ti.f32,
    a: ti.types.ndarray(dtype=ti.f32, ndim=2),
    b: ti.types.ndarray(dtype=ti.f32, ndim=2),
    out: ti.types.ndarray(dtype=ti.f32, ndim=2),
):
    """Largest convex normal curvature (1/mm, >= 0) at the box's scale; 0 outside the mask.

    a : (H, 3 W) and b : (W, 3 H) float32 scratch. The mean gradient (sx, sy) over the
    box is kept where more than ``min_count`` box pixels are on the surface; zxx, zyy and
    zxy are central differences of it over d pixels (span = 2 d / sigma mm);
    kappa = -lambda_min / sqrt(1 + sx^2 + sy^2), where every difference has
    both ends defined, else 0.
    """
    h = gx.shape[0]
    w = gx.shape[1]
    for i in range(gx.shape[0]):  # rows in parallel
        for j in range(gx.shape[1]):
            on = mask[i, j] != 0
            a[i, 3 * j] = ti.select(on, 1.0, 0.0)
            a[i, 3 * j + 1] = ti.select(on, gx[i, j], 0.0)
            a[i, 3 * j + 2] = ti.select(on, gy[i, j], 0.0)
    _box(a, b, 3, half, True)
    _box(b, a, 3, half, True)
    # channel 0 := 1 where the mean is defined; channels 1, 2 := the mean gradient
    for i in range(gx.shape[0]):  # rows in parallel
        for j in range(gx.shape[1]):
            wt = a[i, 3 * j]
            if wt > min_count:
                a[i, 3 * j + 1] = a[i, 3 * j + 1] / wt
                a[i, 3 * j + 2] = a[i, 3 * j + 2] / wt
                a[i, 3 * j] = 1.0
            else:
                a[i, 3 * j] = 0.0
    for i in range(gx.shape[0]):  # rows in parallel
        for j in range(gx.shape[1]):
            k = ti.f32(0.0)
            if (mask[i, j] != 0 and a[i, 3 * j] > 0.0 and d <= i < h - d and d <= j < w - d
                    and a[i, 3 * (j - d)] > 0.0 and a[i, 3 * (j + d)] > 0.0 and a[i - d, 3 * j] > 0.0 and a[i + d, 3 * j] > 0.0):
                zxx = (a[i, 3 * (j + d) + 1] - a[i, 3 * (j - d) + 1]) / span
                zyy = (a[i + d, 3 * j + 2] - a[i - d, 3 * j + 2]) / span
                zxy = 0.5 * ((a[i + d, 3 * j + 1] - a[i - d, 3 * j + 1]) / span + (a[i, 3 * (j + d) + 2] - a[i, 3 * (j - d) + 2]) / span)
                lam = 0.5 * (zxx + zyy) - ti.sqrt(0.25 * (zxx - zyy) ** 2 + zxy * zxy)
                sx = a[i, 3 * j + 1]
                sy = a[i, 3 * j + 2]
                k = ti.max(-lam / ti.sqrt(1.0 + sx * sx + sy * sy), 0.0)
            out[i, j] = k
