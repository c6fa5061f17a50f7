"""Exact Euclidean distance transform of a seed image (SPEC 2.6), separable.

Algorithm (Felzenszwalb & Huttenlocher 2012, "Distance transforms of sampled
functions", specialised to a binary image):

1. Column pass, parallel over blocks of ``block`` adjacent columns: a
   forward and a backward sweep down each column give ``out[i, j]``, the
   row of the nearest seed in column ``j`` (ties to the lower row), or
   ``NONE`` when the column holds no seed. A block of adjacent columns is
   swept together, one image row at a time, so the sweeps read and write
   whole cache lines (``block=1`` is the layout for a GPU).
2. Row pass, parallel over chunks of rows: for each row ``i`` the lower
   envelope of the parabolas ``f_q(x) = (i - out[i, q])**2 + (x - q)**2``
   of the columns ``q`` that hold a seed, built left to right with a stack
   (``v`` columns, ``z`` breakpoints), then read back left to right.

Each chunk of rows owns one row of the scratch arrays ``v``, ``rv``, ``fv``,
``z`` (shape ``(n_chunks, W + 1)``), so no two threads share memory and the
result does not depend on thread order. The result is written over the
column pass's output row by row, as float32 bit patterns (no second image).

Precision: squared distances are integers, exact in float64, and the
parabola intersections are float64 quotients of exact integers. A rounded
intersection can only change which of two parabolas is taken at a pixel
where their squared distances differ by less than 1, i.e. where they are
equal (sides below 2**25 px; tpath allows 32767), so the envelope's values
are exact. The distance is ``sqrt`` in float64 rounded once to float32:
bit for bit ``np.float32(scipy.ndimage.distance_transform_edt(~seeds))``.
Checked on x64 (CPU). CUDA runs the same code (float64 there too); Vulkan
needs a device with shaderFloat64.
"""

import functools

import taichi as ti

from . import lanes as ln

NONE = -(1 << 30)  # column pass value of a column without a seed


@ti.func
def column_nearest(seeds: ti.template(), out: ti.template(), block: ti.i32, rep: ti.i32):
    """The column pass: out[i, j] = row of the nearest seed in column j (ties to the lower row), NONE without one.

    Blocks of ``block`` adjacent columns are swept together, one image row
    at a time (whole cache lines); ``rep`` as in :func:`edt_exact`.
    """
    h = seeds.shape[0]
    w = seeds.shape[1]
    n_blocks = (w + block - 1) // block
    for t_b in range(n_blocks * rep):  # every rep-th iteration works: blocks spread over the threads
        if t_b % rep != 0:
            continue
        b = t_b // rep
        j0 = b * block
        j1 = ti.min(j0 + block, w)
        for j in range(j0, j1):
            out[0, j] = 0 if seeds[0, j] != 0 else NONE
        for i in range(1, h):
            for j in range(j0, j1):
                r = out[i - 1, j]
                if seeds[i, j] != 0:
                    r = i
                out[i, j] = r
        for t in range(h - 1):
            i = h - 2 - t
            for j in range(j0, j1):
                above = out[i, j]
                below = out[i + 1, j]
                # below == NONE only if the column has no seed at all
                if below - i < i - above:
                    out[i, j] = below


@ti.kernel
def edt_exact(
    seeds: ti.types.ndarray(dtype=ti.u8, ndim=2),
    out: ti.types.ndarray(dtype=ti.i32, ndim=2),
    v: ti.types.ndarray(dtype=ti.i32, ndim=2),
    rv: ti.types.ndarray(dtype=ti.i32, ndim=2),
    fv: ti.types.ndarray(dtype=ti.f64, ndim=2),
    z: ti.types.ndarray(dtype=ti.f64, ndim=2),
    block: ti.i32,
    index: ti.types.ndarray(dtype=ti.i32, ndim=2),
    want_index: ti.template(),
    rep: ti.i32,
    columns: ti.template(),
    far2: ti.i64,
    bounded: ti.template(),
):
    """Exact distance in px from every pixel to its nearest seed.

    seeds : (H, W) uint8, nonzero = seed; the image must hold at least one.
    out : (H, W) int32. The column pass leaves the nearest seed row of each
        column there; the row pass overwrites row ``i`` with the float32 bit
        patterns of the distances (px) once it has read it, so the caller
        views ``out`` as float32.
    v, rv : (C, W + 1) int32, fv, z : (C, W + 1) float64 scratch, C >= 1
        chunks of rows.
    block : columns swept together by one thread in the column pass.
    index : (H, W) int32 out, flat index ``row * W + col`` of the nearest
        seed (ties: the one the envelope meets first); written only when
        ``want_index`` (else pass any (1, 1) array).
    rep : ``tpath.runtime.loop_rep()``: the block and chunk loops run
        ``items * rep`` iterations, every rep-th working, so that they spread
        over the CPU threads.
    columns : True to run the column pass here; False when ``out`` already
        holds it (:func:`column_nearest_lanes`).
    far2, bounded : with ``bounded``, only seeds within sqrt(far2) px count:
        a column whose nearest seed lies farther than that from the row
        gives no parabola, and a pixel with no seed that near gets +inf (and
        index -1). Every pixel within the bound gets the distance and seed
        of the whole transform: its nearest seeds all give parabolas, and a
        dropped parabola never lies between two that tie at a pixel.
    """
    h = seeds.shape[0]
    w = seeds.shape[1]
    if ti.static(columns):
        column_nearest(seeds, out, block, rep)
    # ---- row pass: lower envelope of the parabolas of row i --------------
    n_chunks = v.shape[0]
    for t_c in range(n_chunks * rep):
        if t_c % rep != 0:
            continue
        c = t_c // rep
        i0 = (c * h) // n_chunks
        i1 = ((c + 1) * h) // n_chunks
        for i in range(i0, i1):
            k = -1
            for q in range(w):
                r = out[i, q]
                keep = r != NONE
                if ti.static(bounded):
                    if keep:
                        keep = ti.cast(i - r, ti.i64) * ti.cast(i - r, ti.i64) <= far2
                if keep:
                    dy = ti.cast(i - r, ti.f64)
                    fq = dy * dy
                    qf = ti.cast(q, ti.f64)
                    if k < 0:
                        k = 0
                        v[c, 0] = q
                        rv[c, 0] = r
                        fv[c, 0] = fq
                        z[c, 0] = -ti.math.inf
                    else:
                        hq = fq + qf * qf
                        vk = ti.cast(v[c, k], ti.f64)
                        s = (hq - (fv[c, k] + vk * vk)) / (2.0 * (qf - vk))
                        while s <= z[c, k]:
                            k -= 1
                            vk = ti.cast(v[c, k], ti.f64)
                            s = (hq - (fv[c, k] + vk * vk)) / (2.0 * (qf - vk))
                        k += 1
                        v[c, k] = q
                        rv[c, k] = r
                        fv[c, k] = fq
                        z[c, k] = s
            # parabola kk owns the columns q with z[kk] < q <= z[kk + 1]
            qa = 0
            for kk in range(k + 1):
                qb = w
                if kk < k:
                    if z[c, kk + 1] < w - 1:
                        qb = ti.cast(ti.floor(z[c, kk + 1]), ti.i32) + 1
                vq = v[c, kk]
                f = fv[c, kk]
                if ti.static(bounded):
                    seed = rv[c, kk] * w + vq
                    far = ti.cast(far2, ti.f64)
                    for q in range(qa, qb):
                        dx = ti.cast(q - vq, ti.f64)
                        d2 = f + dx * dx
                        if d2 <= far:
                            out[i, q] = ti.bit_cast(ti.cast(ti.sqrt(d2), ti.f32), ti.i32)
                            if ti.static(want_index):
                                index[i, q] = seed
                        else:
                            out[i, q] = ti.bit_cast(ti.cast(ti.math.inf, ti.f32), ti.i32)
                            if ti.static(want_index):
                                index[i, q] = -1
                else:
                    for q in range(qa, qb):
                        dx = ti.cast(q - vq, ti.f64)
                        out[i, q] = ti.bit_cast(ti.cast(ti.sqrt(f + dx * dx), ti.f32), ti.i32)
                    if ti.static(want_index):
                        seed = rv[c, kk] * w + vq
                        for q in range(qa, qb):
                            index[i, q] = seed
                qa = ti.max(qa, qb)
            if ti.static(bounded):  # a row with no parabola at all: nothing within the bound
                if k < 0:
                    for q in range(w):
                        out[i, q] = ti.bit_cast(ti.cast(ti.math.inf, ti.f32), ti.i32)
                        if ti.static(want_index):
                            index[i, q] = -1


#: 4-column groups one task of :func:`column_nearest_lanes` sweeps together (32 int32 columns, 128 bytes)
LANE_GROUPS = 8

@functools.cache
def column_nearest_lanes(groups: int = LANE_GROUPS):
    """The kernel that does :func:`column_nearest` in SIMD vectors of 4 ``groups`` columns (CPU).

    Arguments: seeds (H, W / 4) 4-vectors of uint8 and out (H, W / 4)
    4-vectors of int32 (the (H, W) images viewed as such; W a multiple of
    4), rep as in :func:`edt_exact`. A task sweeps ``groups`` adjacent
    4-column groups as one vector down the rows and back up, with the
    previous row's values in registers; the last block of a row reads the
    last group again where it runs past the image and writes only the groups
    inside. The same integer rules as :func:`column_nearest`, so
    the same result. Compile and call it inside
    ``tpath.runtime.kernel_settings(lanes=True)``.
    """
    lanes = 4 * groups
    IL = ti.types.vector(lanes, ti.i32)

    @ti.kernel
    def kernel(seeds: ti.types.ndarray(dtype=ln.U4, ndim=2), out: ti.types.ndarray(dtype=ln.I4, ndim=2), rep: ti.i32):
        h = seeds.shape[0]
        n4 = seeds.shape[1]
        n_blocks = (n4 + groups - 1) // groups
        for t_b in range(n_blocks * rep):  # every rep-th iteration works: blocks spread over the threads
            if t_b % rep != 0:
                continue
            g0 = (t_b // rep) * groups
            none = IL(NONE)
            r = ti.select(ti.cast(ln.load(seeds, 0, g0, groups), ti.i32) != 0, 0, none)
            ln.store(out, 0, g0, r, groups)
            for i in range(1, h):  # down: the row of the nearest seed at or above
                r = ti.select(ti.cast(ln.load(seeds, i, g0, groups), ti.i32) != 0, i, r)
                ln.store(out, i, g0, r, groups)
            below = r
            for t in range(h - 1):  # up: the nearer of that and the one below (ties to the lower row)
                i = h - 2 - t
                above = ln.load(out, i, g0, groups)
                below = ti.select(below - i < i - above, below, above)
                ln.store(out, i, g0, below, groups)

    return kernel
