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

Channels are interleaved per pixel, (H, W * C). A pass along the rows runs
the rows in parallel; a pass down the columns runs strips of ``STRIP``
adjacent columns in parallel, each keeping its STRIP running sums in
registers while it walks down the rows, so every read and write is a
contiguous stretch of a row and no pass needs a transposed copy. The
strips are few (a 1000-pixel row of 2 channels makes 84), so their loops
take ``rep`` (``tpath.runtime.loop_rep``) and run one strip per task. The
first row pass reads the inputs directly and the last column pass writes
the result. The smoothing's two boxes along an axis share one walk: the
second box's running sum takes the first's values as they are made, and
reads back the one that leaves its window from the scratch image while it
is still in the cache (two walks over the image instead of four, with the
same float32 roundings, so the same bits).
Pixel loops are nested range loops (a struct-for over an ndarray
decomposes every index and is several times slower on the CPU). numpy
twins: ``tpath._reference.smooth_theta_reference`` and
``convex_curvature_reference``. Checked on x64 (CPU).
"""

import numpy as np
import taichi as ti

from . import labels as lb

STRIP = 24  # columns per strip of a column pass: 12 pixels of 2 channels, 8 of 3


def strips(a: np.ndarray) -> np.ndarray:
    """A (H, Wp) scratch image (Wp a multiple of STRIP) as (H, Wp / STRIP, STRIP): its strips, no copy."""
    return a.reshape(a.shape[0], a.shape[1] // STRIP, STRIP)


STRIP_F32 = ti.types.vector(STRIP, ti.f32)  # one strip's values on one row: a scratch image seen as (H, Wp / STRIP)


@ti.func
def _column_sums(src: ti.template(), acc: ti.template(), i: ti.i32, s: ti.i32, half: ti.i32):
    """Advance the running sums of strip s (``src`` the strip view) to row i: add row i, drop row i - 2 half - 1.

    Whole-strip vector operations: Taichi expands them into the STRIP
    scalar operations in C++, not in its Python front end, so the kernel
    stays quick to translate in every process.
    """
    h = src.shape[0]
    k = i - 2 * half - 1
    if i < h:
        acc += ti.cast(src[i, s], ti.f64)
    if k >= 0:
        acc -= ti.cast(src[k, s], ti.f64)


@ti.func
def _holds(cond, checked: ti.template()) -> ti.i32:
    """cond where ``checked``, else 1 (a bound known to hold: the branch on it folds away)."""
    r = 1
    if ti.static(checked):
        r = ti.cast(cond, ti.i32)
    return r


@ti.func
def _row_step(theta: ti.template(), support: ti.template(), a: ti.template(), b: ti.template(), i: ti.i32, j: ti.i32,
              half: ti.i32, w: ti.i32, w2: ti.i32, w_img: ti.i32, acc0: ti.template(), acc1: ti.template(),
              bcc0: ti.template(), bcc1: ti.template(), checked: ti.template()):
    """Step j of ``smooth_masked``'s row walk on row i: the first box's running sums (acc) take pixel j and
    drop pixel j - 2 half - 1; its output o = j - half goes to ``a`` and into the second box (bcc), which
    drops o - 2 half - 1 and writes o - half to ``b``. ``checked`` False: every bound is known to hold
    (3 half + 1 <= j < min(W, w_img + half)), so none is tested."""
    if _holds(j < w, checked):
        if support[i, j] != 0:
            acc0 += ti.cast(theta[i, j], ti.f64)
            acc1 += 1.0
    k = j - 2 * half - 1
    if _holds(0 <= k < w, checked):
        if support[i, k] != 0:
            acc0 -= ti.cast(theta[i, k], ti.f64)
            acc1 -= 1.0
    o = j - half  # first box's output, the second box's input
    if _holds(0 <= o < w2, checked):
        v0 = ti.f32(0.0)
        v1 = ti.f32(0.0)
        if _holds(o < w_img, checked):
            v0 = ti.cast(acc0, ti.f32)
            v1 = ti.cast(acc1, ti.f32)
        a[i, 2 * o] = v0
        a[i, 2 * o + 1] = v1
        bcc0 += ti.cast(v0, ti.f64)
        bcc1 += ti.cast(v1, ti.f64)
    k2 = o - 2 * half - 1
    if _holds(k2 >= 0, checked):
        bcc0 -= ti.cast(a[i, 2 * k2], ti.f64)
        bcc1 -= ti.cast(a[i, 2 * k2 + 1], ti.f64)
    o2 = o - half
    if _holds(o2 >= 0, checked):
        b[i, 2 * o2] = ti.cast(bcc0, ti.f32)
        b[i, 2 * o2 + 1] = ti.cast(bcc1, ti.f32)


@ti.kernel
def smooth_masked(
    theta: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    support: ti.types.ndarray(dtype=ti.u8, ndim=2),
    half: ti.i32,
    a: ti.types.ndarray(dtype=ti.f32, ndim=2),
    b: ti.types.ndarray(dtype=ti.f32, ndim=2),
    a_s: ti.types.ndarray(dtype=STRIP_F32, ndim=2),
    b_s: ti.types.ndarray(dtype=STRIP_F32, ndim=2),
    out: ti.types.ndarray(dtype=ti.f32, ndim=2),
    rep: ti.i32,
    w_img: ti.i32,
):
    """out = box2(theta * support) / box2(support) on support, theta elsewhere in the mask, NaN outside.

    a, b : (H, Wp) float32 scratch, Wp >= 2 W a multiple of STRIP (theta
    and support interleaved); a_s, b_s : the same buffers as (H, Wp / STRIP)
    strips (``strips``). box2 is two passes of a (2 half + 1) box
    along each axis. Each axis takes one walk: the first box's running sum
    is written to ``a`` and, rounded to float32 as a separate pass would
    have read it, fed straight into the second box's running sum, which
    takes back the value 2 half + 1 places behind from ``a`` (still in the
    cache). The rows go theta -> a -> b, the columns b -> a -> ``out``.
    rep : ``tpath.runtime.loop_rep()`` (the strips are few). w_img : the
    image's own width (<= W): the first box is 0 from column w_img on, as
    past the edge of an image of that width, so an image widened with
    background columns (``tpath.zmap.widened``) smooths as the original.
    (The curvature needs no such width: a box mean is kept only where more
    than half the box is on the surface, which no box centred past the
    image's edge is.)
    """
    h = theta.shape[0]
    w = theta.shape[1]
    w2 = a.shape[1] // 2  # padded pixels per row (the padding's first box is 0)
    for i in range(h):  # rows in parallel: both row boxes in one walk, reading theta and support
        acc0 = ti.f64(0.0)
        acc1 = ti.f64(0.0)
        bcc0 = ti.f64(0.0)
        bcc1 = ti.f64(0.0)
        # the walk's middle, where every bound holds, runs without the checks of its two ends
        j0 = ti.min(3 * half + 1, w2 + 2 * half)
        j1 = ti.max(j0, ti.min(w, w_img + half))
        for j in range(0, j0):
            _row_step(theta, support, a, b, i, j, half, w, w2, w_img, acc0, acc1, bcc0, bcc1, True)
        for j in range(j0, j1):
            _row_step(theta, support, a, b, i, j, half, w, w2, w_img, acc0, acc1, bcc0, bcc1, False)
        for j in range(j1, w2 + 2 * half):
            _row_step(theta, support, a, b, i, j, half, w, w2, w_img, acc0, acc1, bcc0, bcc1, True)
    for t_s in range(a_s.shape[1] * rep):  # both column boxes in one walk per strip, writing out
        if t_s % rep != 0:
            continue
        s = t_s // rep
        j0 = s * STRIP
        acc = ti.Vector([0.0] * STRIP, dt=ti.f64)
        bcc = ti.Vector([0.0] * STRIP, dt=ti.f64)
        for i in range(h + 2 * half):
            _column_sums(b_s, acc, i, s, half)
            o = i - half  # first box's output row, the second box's input row
            if 0 <= o < h:
                x = ti.cast(acc, ti.f32)
                a_s[o, s] = x
                bcc += ti.cast(x, ti.f64)
            k2 = o - 2 * half - 1
            if k2 >= 0:
                bcc -= ti.cast(a_s[k2, s], ti.f64)
            o2 = o - half
            if o2 >= 0:
                for t in ti.static(range(STRIP // 2)):
                    j = j0 // 2 + t
                    if j < w:
                        val = ti.math.nan
                        if mask[o2, j] != 0:
                            val = theta[o2, j]
                            den = ti.cast(bcc[2 * t + 1], ti.f32)
                            if support[o2, j] != 0 and den > 0.5:  # den counts pixels
                                val = ti.cast(bcc[2 * t], ti.f32) / den
                        out[o2, j] = val


@ti.func
def _kappa(b: ti.template(), mask: ti.template(), i: ti.i32, j: ti.i32, d: ti.i32, span: ti.f32, h: ti.i32,
           w: ti.i32) -> ti.f32:
    """``convex_curvature``'s value at pixel (i, j) from the mean-gradient image b; 0 where undefined."""
    k = ti.f32(0.0)
    if (mask[i, j] != 0 and b[i, 3 * j] > 0.0 and d <= i < h - d and d <= j < w - d
            and b[i, 3 * (j - d)] > 0.0 and b[i, 3 * (j + d)] > 0.0 and b[i - d, 3 * j] > 0.0 and b[i + d, 3 * j] > 0.0):
        zxx = (b[i, 3 * (j + d) + 1] - b[i, 3 * (j - d) + 1]) / span
        zyy = (b[i + d, 3 * j + 2] - b[i - d, 3 * j + 2]) / span
        zxy = 0.5 * ((b[i + d, 3 * j + 1] - b[i - d, 3 * j + 1]) / span + (b[i, 3 * (j + d) + 2] - b[i, 3 * (j - d) + 2]) / span)
        lam = 0.5 * (zxx + zyy) - ti.sqrt(0.25 * (zxx - zyy) ** 2 + zxy * zxy)
        sx = b[i, 3 * j + 1]
        sy = b[i, 3 * j + 2]
        k = ti.max(-lam / ti.sqrt(1.0 + sx * sx + sy * sy), 0.0)
    return k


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
    a_s: ti.types.ndarray(dtype=STRIP_F32, ndim=2),
    b: ti.types.ndarray(dtype=ti.f32, ndim=2),
    out: ti.types.ndarray(dtype=ti.f32, ndim=2),
    rep: ti.i32,
    labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
    exclude: ti.types.ndarray(dtype=ti.u8, ndim=2),
    hi: ti.types.ndarray(dtype=ti.f64, ndim=2),
    reduce: ti.template(),
):
    """Largest convex normal curvature (1/mm, >= 0) at the box's scale; 0 outside the mask.

    With ``reduce``, no image: hi[band, l] (-inf on entry, (n_bands, n)) gets
    the largest value over the pixels of label l (0 <= l < n, labels
    (H, W)) not in ``exclude`` (H, W) in each band of rows, the maxima the
    image would give (out is not used); without it, labels, exclude and hi
    are not used (pass any small arrays).

    a, b : (H, Wp) float32 scratch, Wp >= 3 W a multiple of STRIP; a_s : a
    as (H, Wp / STRIP) strips (``strips``). The mean
    gradient (sx, sy) over the box is kept where more than ``min_count`` box
    pixels are on the surface; zxx, zyy and zxy are central differences of
    it over d pixels (span = 2 d / sigma mm); kappa = -lambda_min /
    sqrt(1 + sx^2 + sy^2), where every difference has both ends defined,
    else 0. rep : ``tpath.runtime.loop_rep()`` (the strips are few).
    """
    h = gx.shape[0]
    w = gx.shape[1]
    for i in range(h):  # rows in parallel: the row pass, reading the mask and the gradient
        c0 = ti.f64(0.0)
        c1 = ti.f64(0.0)
        c2 = ti.f64(0.0)
        for j in range(w + half):
            if j < w:
                if mask[i, j] != 0:
                    c0 += 1.0
                    c1 += ti.cast(gx[i, j], ti.f64)
                    c2 += ti.cast(gy[i, j], ti.f64)
            k = j - 2 * half - 1
            if k >= 0:
                if mask[i, k] != 0:
                    c0 -= 1.0
                    c1 -= ti.cast(gx[i, k], ti.f64)
                    c2 -= ti.cast(gy[i, k], ti.f64)
            o = j - half
            if o >= 0:
                a[i, 3 * o] = ti.cast(c0, ti.f32)
                a[i, 3 * o + 1] = ti.cast(c1, ti.f32)
                a[i, 3 * o + 2] = ti.cast(c2, ti.f32)
        for j in range(3 * w, a.shape[1]):
            a[i, j] = 0.0
    # the column pass; channel 0 := 1 where the mean is defined, channels 1, 2 := the mean gradient
    for t_s in range(a_s.shape[1] * rep):  # strips of columns in parallel, one per task
        if t_s % rep != 0:
            continue
        s = t_s // rep
        j0 = s * STRIP
        acc = ti.Vector([0.0] * STRIP, dt=ti.f64)
        for i in range(h + half):
            _column_sums(a_s, acc, i, s, half)
            o = i - half
            if o >= 0:
                for t in ti.static(range(STRIP // 3)):
                    wt = ti.cast(acc[3 * t], ti.f32)
                    if wt > min_count:
                        b[o, j0 + 3 * t] = 1.0
                        b[o, j0 + 3 * t + 1] = ti.cast(acc[3 * t + 1], ti.f32) / wt
                        b[o, j0 + 3 * t + 2] = ti.cast(acc[3 * t + 2], ti.f32) / wt
                    else:
                        b[o, j0 + 3 * t] = 0.0
                        b[o, j0 + 3 * t + 1] = ti.cast(acc[3 * t + 1], ti.f32)
                        b[o, j0 + 3 * t + 2] = ti.cast(acc[3 * t + 2], ti.f32)
    if ti.static(not reduce):
        for i in range(h):  # rows in parallel
            for j in range(w):
                out[i, j] = _kappa(b, mask, i, j, d, span, h, w)
    else:  # each label's maximum over its pixels, per band of rows (one task each, as kernels/labels.py)
        n_bands = hi.shape[0]
        n = hi.shape[1]
        rows = (h + n_bands - 1) // n_bands
        for t_b in range(n_bands * rep):
            if t_b % rep != 0:
                continue
            band = t_b // rep
            for i in range(band * rows, ti.min(h, band * rows + rows)):
                cur = -1
                m = ti.f64(-ti.math.inf)
                for j in range(w):
                    lab = labels[i, j]
                    if 0 <= lab < n and exclude[i, j] == 0:
                        lb.run_max(hi, band, lab, ti.cast(_kappa(b, mask, i, j, d, span, h, w), ti.f64), cur, m)
                lb.run_max_end(hi, band, cur, m)
