"""Per-pixel and per-point steps of the CC-curve stage (``tpath.curves``).

- ``uncovered_near``: region pixels farther from every curve vertex than
  the coverage rule allows (half a step, or step/sqrt(2) in the outer
  half-step band, plus a pixel), from the vertex pixels themselves;
- ``still_uncovered``: the same rule for a list of pixels against a few
  vertex pixels binned into a grid (the re-check after the coverage
  contours: a few thousand pixels, no image-sized pass);
- ``blob_reach``: the neighbourhood of each uncovered blob (pixels of the
  blob's region within ``reach`` of it, nearest blob first);
- ``bilinear3``: z, gx and gy of the Z-map at fractional pixel positions,
  never reading a neighbour of zero weight (so NaN beyond the mask stays out).

numpy twins: ``tpath._reference.uncovered_reference`` (on the exact EDT's distances),
``blob_reach_reference`` and ``bilinear_reference``. Checked on x64 (CPU).
"""

import taichi as ti

from .edt import NONE, column_nearest


@ti.func
def _limit(field: ti.template(), step_px: ti.template(), d2_narrow: ti.template(), d2_wide: ti.template(),
           lab: ti.i32, i: ti.i32, j: ti.i32) -> ti.i64:
    """The rule's squared-distance limit at pixel (i, j) of region lab: the wide one in the outer band (field < s/2)."""
    lim = d2_narrow[lab]
    if ti.cast(field[i, j], ti.f64) < 0.5 * step_px[lab]:
        lim = d2_wide[lab]
    return lim


@ti.kernel
def uncovered_near(
    seeds: ti.types.ndarray(dtype=ti.u8, ndim=2),
    near: ti.types.ndarray(dtype=ti.i32, ndim=2),
    block: ti.i32,
    labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
    field: ti.types.ndarray(dtype=ti.f32, ndim=2),
    step_px: ti.types.ndarray(dtype=ti.f64, ndim=1),
    d2_narrow: ti.types.ndarray(dtype=ti.i64, ndim=1),
    d2_wide: ti.types.ndarray(dtype=ti.i64, ndim=1),
    rep: ti.i32,
    out: ti.types.ndarray(dtype=ti.u8, ndim=2),
    columns: ti.template(),
) -> ti.i32:
    """The coverage rule, straight from the seed image (vertices rounded to pixels).

    The column pass of the exact EDT (``kernels.edt.column_nearest``) leaves
    in ``near`` the row of the nearest seed of every column. A pixel of
    region r then looks at the columns 0, 1, 2, ... away from its own for a
    seed whose exact squared distance (an integer) is at most r's limit:
    ``d2_wide[r]`` in the outer band (field < s/2), else ``d2_narrow[r]``,
    the largest squared distances that the rule's s/sqrt(2) + 1 and s/2 + 1
    take (``tpath.curves._d2_limits``). A seed dx columns away is at least
    dx away, so the search stops once dx^2 passes the limit, or at the first
    seed within it: a covered pixel reads a few columns, a pixel that stays
    uncovered at most 2 sqrt(limit) + 1.

    near : (H, W) int32 scratch; pixels with labels < 0 are never
    uncovered. columns : True to run the column pass here, False when
    ``near`` already holds it (``tpath.distance.column_pass``). Returns the
    count.
    """
    h = labels.shape[0]
    w = labels.shape[1]
    if ti.static(columns):
        column_nearest(seeds, near, block, rep)
    n = 0
    for i in range(h):  # rows in parallel
        for j in range(w):
            flag = 0
            lab = labels[i, j]
            if lab >= 0:
                lim = _limit(field, step_px, d2_narrow, d2_wide, lab, i, j)
                ok = False
                dx = 0
                while not ok and ti.cast(dx * dx, ti.i64) <= lim:
                    q = j - dx
                    if q >= 0:
                        r = near[i, q]
                        if r != NONE and ti.cast((i - r) * (i - r) + dx * dx, ti.i64) <= lim:
                            ok = True
                    q = j + dx
                    if dx > 0 and q < w and not ok:
                        r = near[i, q]
                        if r != NONE and ti.cast((i - r) * (i - r) + dx * dx, ti.i64) <= lim:
                            ok = True
                    dx += 1
                if not ok:
                    flag = 1
                    n += 1
            out[i, j] = flag
    return n


@ti.kernel
def still_uncovered(
    qr: ti.types.ndarray(dtype=ti.i32, ndim=1),
    qc: ti.types.ndarray(dtype=ti.i32, ndim=1),
    labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
    field: ti.types.ndarray(dtype=ti.f32, ndim=2),
    step_px: ti.types.ndarray(dtype=ti.f64, ndim=1),
    d2_narrow: ti.types.ndarray(dtype=ti.i64, ndim=1),
    d2_wide: ti.types.ndarray(dtype=ti.i64, ndim=1),
    seed_r: ti.types.ndarray(dtype=ti.i32, ndim=1),
    seed_c: ti.types.ndarray(dtype=ti.i32, ndim=1),
    cell_start: ti.types.ndarray(dtype=ti.i32, ndim=1),
    cell: ti.i32,
    n_cell_cols: ti.i32,
    out: ti.types.ndarray(dtype=ti.u8, ndim=1),
):
    """out[q] = 1 where pixel (qr[q], qc[q]) has no seed within the coverage rule's limit (as ``uncovered_near``).

    The seeds (S,) are pixel (seed_r, seed_c), sorted by their grid cell
    (cell x cell pixels, row-major over rows of ``n_cell_cols`` cells); the
    seeds of cell k are cell_start[k] .. cell_start[k + 1] - 1. ``cell`` must
    be at least the square root of the largest limit, so that the 3 x 3
    cells around a pixel hold every seed that can cover it.
    """
    n_cell_rows = (cell_start.shape[0] - 1) // n_cell_cols
    ti.loop_config(block_dim=64)
    for q in range(qr.shape[0]):
        i = qr[q]
        j = qc[q]
        lab = labels[i, j]
        flag = 0
        if lab >= 0:
            lim = _limit(field, step_px, d2_narrow, d2_wide, lab, i, j)
            ci = i // cell
            cj = j // cell
            ok = 0
            for a in range(ti.max(ci - 1, 0), ti.min(ci + 2, n_cell_rows)):
                for b in range(ti.max(cj - 1, 0), ti.min(cj + 2, n_cell_cols)):
                    k = a * n_cell_cols + b
                    for t in range(cell_start[k], cell_start[k + 1]):
                        di = i - seed_r[t]
                        dj = j - seed_c[t]
                        if ti.cast(di * di + dj * dj, ti.i64) <= lim:
                            ok = 1
            if ok == 0:
                flag = 1
        out[q] = ti.cast(flag, ti.u8)


@ti.kernel
def blob_reach(
    dist: ti.types.ndarray(dtype=ti.f32, ndim=2),
    nearest: ti.types.ndarray(dtype=ti.i32, ndim=2),
    blobs: ti.types.ndarray(dtype=ti.i32, ndim=2),
    labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
    blob_region: ti.types.ndarray(dtype=ti.i32, ndim=1),
    reach: ti.types.ndarray(dtype=ti.f64, ndim=1),
    far: ti.f64,
    out: ti.types.ndarray(dtype=ti.i32, ndim=2),
):
    """out = b (0-based) where the nearest blob pixel (flat index ``nearest``) is blob b,
    dist <= reach[b] and the pixel lies in blob b's region; -1 elsewhere.

    blobs : (H, W) int32, 0-based blob ids (-1: none), as from ``tpath.islands.islands``;
    far : the largest reach (a pixel farther than it from every blob is -1 without looking its blob up).
    """
    w = labels.shape[1]
    for i in range(labels.shape[0]):  # rows in parallel
        for j in range(w):
            v = -1
            d = ti.cast(dist[i, j], ti.f64)
            if d <= far:
                f = nearest[i, j]
                if f >= 0:
                    b = blobs[f // w, f % w]
                    if b >= 0 and d <= reach[b] and labels[i, j] == blob_region[b]:
                        v = b
            out[i, j] = v


@ti.kernel
def bilinear3(
    z: ti.types.ndarray(dtype=ti.f32, ndim=2),
    gx: ti.types.ndarray(dtype=ti.f32, ndim=2),
    gy: ti.types.ndarray(dtype=ti.f32, ndim=2),
    rows: ti.types.ndarray(dtype=ti.f64, ndim=1),
    cols: ti.types.ndarray(dtype=ti.f64, ndim=1),
    out: ti.types.ndarray(dtype=ti.f64, ndim=2),
):
    """out[:, p] = (z, gx, gy) at (rows[p], cols[p]), bilinear; positions clipped to the image.

    out : (3, N) float64, one row per image, so each is a contiguous array.
    """
    h = z.shape[0]
    w = z.shape[1]
    ti.loop_config(block_dim=512)  # CPU tasks of 512 points, not 32 (150,000 points 3.4 -> 2.9 ms); a valid GPU block
    for p in range(rows.shape[0]):
        r = ti.min(ti.max(rows[p], 0.0), ti.cast(h - 1, ti.f64))
        c = ti.min(ti.max(cols[p], 0.0), ti.cast(w - 1, ti.f64))
        r0 = ti.min(ti.cast(ti.floor(r), ti.i32), h - 1)
        c0 = ti.min(ti.cast(ti.floor(c), ti.i32), w - 1)
        fr = r - ti.cast(r0, ti.f64)
        fc = c - ti.cast(c0, ti.f64)
        r1 = ti.min(r0 + 1, h - 1)
        c1 = ti.min(c0 + 1, w - 1)
        acc = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
        for k in ti.static(range(4)):
            rr = r0 if k < 2 else r1
            cc = c0 if k % 2 == 0 else c1
            wr = (1.0 - fr) if k < 2 else fr
            wc = (1.0 - fc) if k % 2 == 0 else fc
            wt = wr * wc
            if wt > 0.0:
                acc += wt * ti.Vector([ti.cast(z[rr, cc], ti.f64), ti.cast(gx[rr, cc], ti.f64), ti.cast(gy[rr, cc], ti.f64)])
        out[0, p] = acc[0]
        out[1, p] = acc[1]
        out[2, p] = acc[2]
