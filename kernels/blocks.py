"""Block averages of a masked gradient and their spread back to the image (``tpath.stepover.convex_curvature``).

The curvature at the ball's scale needs no more than about 20 pixels across
that scale, so finer images are averaged over f x f blocks first, the
curvature taken on the small image, and each block's value given back to
its pixels:

- ``block_means``: per block, the mean of gx and gy over its mask pixels
  (sums in float64), the mask pixel count, and whether at least half the
  block is on the mask;
- ``spread_blocks``: out[i, j] = small[i // f, j // f] on the mask, 0
  elsewhere;
- ``label_block_max``: the largest small[i // f, j // f] over the pixels of
  each label, as ``spread_blocks`` then a per-label maximum would give it,
  without the full-size image.

Blocks past the image's last row or column are cut short (they count only
the pixels inside). numpy twin: ``tpath._reference.block_means_reference``.
Checked on x64 (CPU).
"""

import taichi as ti

from . import labels as lb


@ti.kernel
def block_means(
    gx: ti.types.ndarray(dtype=ti.f32, ndim=2),
    gy: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    f: ti.i32,
    gxs: ti.types.ndarray(dtype=ti.f32, ndim=2),
    gys: ti.types.ndarray(dtype=ti.f32, ndim=2),
    on: ti.types.ndarray(dtype=ti.u8, ndim=2),
):
    """gxs, gys = block means of gx, gy over the mask (NaN for a block with none); on = count >= f^2 / 2.

    gx, gy, mask : (H, W); gxs, gys, on : (ceil(H / f), ceil(W / f)). One
    thread per row of blocks.
    """
    h = gx.shape[0]
    w = gx.shape[1]
    ws = gxs.shape[1]
    for bi in range(gxs.shape[0]):
        for bj in range(ws):
            c = ti.f64(0.0)
            sx = ti.f64(0.0)
            sy = ti.f64(0.0)
            for a in range(f):
                i = bi * f + a
                if i < h:
                    for b in range(f):
                        j = bj * f + b
                        if j < w:
                            if mask[i, j] != 0:
                                c += 1.0
                                sx += ti.cast(gx[i, j], ti.f64)
                                sy += ti.cast(gy[i, j], ti.f64)
            mx = ti.math.nan
            my = ti.math.nan
            if c > 0.0:
                mx = ti.cast(sx / c, ti.f32)
                my = ti.cast(sy / c, ti.f32)
            gxs[bi, bj] = mx
            gys[bi, bj] = my
            on[bi, bj] = ti.u8(0)
            if c >= 0.5 * ti.cast(f * f, ti.f64):
                on[bi, bj] = ti.u8(1)


@ti.kernel
def spread_blocks(
    small: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    f: ti.i32,
    out: ti.types.ndarray(dtype=ti.f32, ndim=2),
):
    """out[i, j] = small[i // f, j // f] where mask[i, j], else 0; out, mask : (H, W). Rows in parallel."""
    w = out.shape[1]
    ws = small.shape[1]
    for i in range(out.shape[0]):
        r = i // f
        for bj in range(ws):
            v = small[r, bj]
            for b in range(f):
                j = bj * f + b
                if j < w:
                    o = ti.f32(0.0)
                    if mask[i, j] != 0:
                        o = v
                    out[i, j] = o


@ti.kernel
def label_block_max(
    labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
    small: ti.types.ndarray(dtype=ti.f32, ndim=2),
    f: ti.i32,
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    exclude: ti.types.ndarray(dtype=ti.u8, ndim=2),
    hi: ti.types.ndarray(dtype=ti.f64, ndim=2),
    rep: ti.i32,
):
    """hi[band, l] = max over the pixels of label l (0 <= l < n) in the band, not excluded, of
    small[i // f, j // f] on the mask and 0 off it (the values of ``spread_blocks``).

    labels, mask, exclude : (H, W); hi : (n_bands, n) float64, -inf on entry (the
    host takes the maximum over the bands). Rows are cut into n_bands bands,
    one task each (``rep``: ``tpath.runtime.loop_rep()``); along a row a run
    of one label keeps its maximum in a register.
    """
    h = labels.shape[0]
    w = labels.shape[1]
    n_bands = hi.shape[0]
    n = hi.shape[1]
    rows = (h + n_bands - 1) // n_bands
    for t_b in range(n_bands * rep):
        if t_b % rep != 0:
            continue
        band = t_b // rep
        for i in range(band * rows, ti.min(h, band * rows + rows)):
            r = i // f
            cur = -1
            m = ti.f64(-ti.math.inf)
            for bj in range(small.shape[1]):  # block by block: no division per pixel
                sv = ti.cast(small[r, bj], ti.f64)
                for b in range(f):
                    j = bj * f + b
                    if j < w:
                        lab = labels[i, j]
                        if 0 <= lab < n and exclude[i, j] == 0:
                            v = ti.f64(0.0)
                            if mask[i, j] != 0:
                                v = sv
                            lb.run_max(hi, band, lab, v, cur, m)
            lb.run_max_end(hi, band, cur, m)
