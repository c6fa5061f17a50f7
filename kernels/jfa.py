"""Jump flooding distance field and Roberts boundary pixels (SPEC 2.6).

Jump flooding (Rong & Tan 2006): every pixel keeps the nearest seed found so
far, packed as ``(row << 16) | col`` (-1 = none yet); only the edge seeds
start (see :func:`jfa_init`), seed pixels get distance 0 at the end. A pass of step ``k``
offers each pixel the seeds held by its 8 neighbours at offsets
``(+-k | 0, +-k | 0)`` and keeps the nearest (ties: the smaller packed
value, so the result does not depend on thread order). Passes read one
buffer and write the other (ping-pong), never the one they read. The host
runs the steps N/2, N/4, ..., 1 (N = the smallest power of two >= the
larger side), then a correction: the steps 2 and 1 again (JFA+2) and then
more steps of 1 until no pixel changes. After the first of those, the
steps of 1 run on a work list (the pixels next to the last changes): the
same result as full passes. Lists are filled in thread order, but every
listed pixel is computed from the same state, so the result is not.

Precision: the packed seed is exact and the distance is float32 ``sqrt`` of
the exact squared distance (correctly rounded below 2**24 px^2, i.e. 4096
px; beyond, the integer is rounded to float32 first, 3e-8 relative); what
jump flooding can get wrong is which seed is nearest: the error bound the
tests measure is stated in tests/test_distance.py (at most 0.5 px). Checked on
x64 (CPU); written for CUDA and Vulkan (int32 and float32 only).

Roberts boundary: a region pixel (label >= 0) is a boundary pixel when any
of its four diagonal neighbours (the other pixel of each Roberts-cross 2x2
diagonal pair that contains it) has another label (-1, outside, included),
or when it lies on the border of the image.
"""

import functools

import taichi as ti

from . import lanes as ln

NO_SEED = -1
BIG = 2147483647


@ti.func
def _d2(p: ti.i32, i: ti.i32, j: ti.i32) -> ti.i32:
    dy = (p >> 16) - i
    dx = (p & 0xFFFF) - j
    return dy * dy + dx * dx


@ti.kernel
def jfa_init(seeds: ti.types.ndarray(dtype=ti.u8, ndim=2), near: ti.types.ndarray(dtype=ti.i32, ndim=2)):
    """Start buffer: near[i, j] = (i << 16) | j on edge seeds, -1 elsewhere. (H, W), H, W < 32768.

    seeds : (H, W) uint8, nonzero = seed. An edge seed is a seed with a
    non-seed 4-neighbour inside the image. Only edge seeds are flooded: the
    nearest seed of a non-seed pixel p is always one (from any other seed,
    the 4-neighbour one step towards p is nearer to p, so it is not a seed),
    and leaving the interior seeds out removes most of jump flooding's
    wrong picks (measured on filled disks: 9 px worst error down to 0.3 px
    before the correction passes).
    """
    h = seeds.shape[0]
    w = seeds.shape[1]
    for i, j in near:
        p = NO_SEED
        if seeds[i, j] != 0:
            edge = 0
            if i > 0 and seeds[i - 1, j] == 0:
                edge = 1
            if i < h - 1 and seeds[i + 1, j] == 0:
                edge = 1
            if j > 0 and seeds[i, j - 1] == 0:
                edge = 1
            if j < w - 1 and seeds[i, j + 1] == 0:
                edge = 1
            if edge == 1:
                p = (i << 16) | j
        near[i, j] = p


@ti.func
def _jfa_pixel(src: ti.template(), i: ti.i32, j: ti.i32, h: ti.i32, w: ti.i32, step: ti.i32) -> ti.i32:
    """Nearest of the seeds src holds at (i, j) and its 8 neighbours at offset step."""
    p0 = src[i, j]
    best = p0
    bd = BIG
    if p0 >= 0:
        bd = _d2(p0, i, j)
    for di in ti.static(range(-1, 2)):
        y = i + di * step
        if 0 <= y < h:
            for dj in ti.static(range(-1, 2)):
                if ti.static(di != 0 or dj != 0):
                    x = j + dj * step
                    if 0 <= x < w:
                        p = src[y, x]
                        if p >= 0:
                            d = _d2(p, i, j)
                            if d < bd or (d == bd and p < best):
                                best = p
                                bd = d
    return best


@ti.func
def _note_change(i: ti.i32, j: ti.i32, w: ti.i32, n_changed: ti.template(), changed: ti.template()):
    slot = ti.atomic_add(n_changed[0], 1)
    if slot < changed.shape[0]:
        changed[slot] = i * w + j


@ti.kernel
def jfa_step(
    src: ti.types.ndarray(dtype=ti.i32, ndim=2),
    dst: ti.types.ndarray(dtype=ti.i32, ndim=2),
    step: ti.i32,
    n_changed: ti.types.ndarray(dtype=ti.i32, ndim=1),
    changed: ti.types.ndarray(dtype=ti.i32, ndim=1),
    count: ti.template(),
):
    """One jump-flooding pass of offset ``step`` px from src into dst, (H, W) int32 packed seeds.

    Parallel over pixels (the GPU layout). When ``count``: n_changed (1,)
    int32 (zeroed by the caller) is raised by the number of pixels whose
    seed differs between src and dst, and the first ``len(changed)`` of
    them are listed in changed (flat ``i * W + j``, in no fixed order).
    """
    h = src.shape[0]
    w = src.shape[1]
    for i, j in src:
        best = _jfa_pixel(src, i, j, h, w, step)
        dst[i, j] = best
        if ti.static(count):
            if best != src[i, j]:
                _note_change(i, j, w, n_changed, changed)


@ti.kernel
def jfa_step_rows(
    src: ti.types.ndarray(dtype=ti.i32, ndim=2),
    dst: ti.types.ndarray(dtype=ti.i32, ndim=2),
    step: ti.i32,
    n_changed: ti.types.ndarray(dtype=ti.i32, ndim=1),
    changed: ti.types.ndarray(dtype=ti.i32, ndim=1),
    count: ti.template(),
):
    """:func:`jfa_step` parallel over rows, a row scanned by one thread (the CPU layout; same result)."""
    h = src.shape[0]
    w = src.shape[1]
    for i in range(h):
        for j in range(w):
            best = _jfa_pixel(src, i, j, h, w, step)
            dst[i, j] = best
            if ti.static(count):
                if best != src[i, j]:
                    _note_change(i, j, w, n_changed, changed)


# Correction passes of step 1 on a work list. A pass of step 1 can change a
# pixel only if the pass before changed it or one of its 8 neighbours, so
# evaluating just those pixels (the "active" ones) gives the very result of
# full passes, at the cost of the changes instead of the image.


@ti.kernel
def jfa_clear(a: ti.types.ndarray(dtype=ti.i32, ndim=2)):
    """a[...] = 0."""
    for i, j in a:
        a[i, j] = 0


@ti.kernel
def jfa_expand(
    changed: ti.types.ndarray(dtype=ti.i32, ndim=1),
    n_changed: ti.i32,
    mark: ti.types.ndarray(dtype=ti.i32, ndim=2),
    active: ti.types.ndarray(dtype=ti.i32, ndim=1),
    n_active: ti.types.ndarray(dtype=ti.i32, ndim=1),
):
    """List once (mark: (H, W) int32, 0 = unlisted) each pixel of the 3x3 blocks around changed[:n_changed].

    n_active (1,) int32, zeroed by the caller, ends as the number listed;
    active must hold 9 * n_changed entries.
    """
    h = mark.shape[0]
    w = mark.shape[1]
    for t in range(n_changed):
        p = changed[t]
        i = p // w
        j = p - i * w
        for di in ti.static(range(-1, 2)):
            for dj in ti.static(range(-1, 2)):
                y = i + di
                x = j + dj
                if 0 <= y < h and 0 <= x < w:
                    if ti.atomic_or(mark[y, x], 1) == 0:
                        active[ti.atomic_add(n_active[0], 1)] = y * w + x


@ti.kernel
def jfa_relax(
    near: ti.types.ndarray(dtype=ti.i32, ndim=2),
    active: ti.types.ndarray(dtype=ti.i32, ndim=1),
    n_active: ti.i32,
    value: ti.types.ndarray(dtype=ti.i32, ndim=1),
):
    """value[t] = the step-1 pass result at pixel active[t] (near is only read)."""
    h = near.shape[0]
    w = near.shape[1]
    for t in range(n_active):
        p = active[t]
        i = p // w
        j = p - i * w
        value[t] = _jfa_pixel(near, i, j, h, w, 1)


@ti.kernel
def jfa_commit(
    near: ti.types.ndarray(dtype=ti.i32, ndim=2),
    active: ti.types.ndarray(dtype=ti.i32, ndim=1),
    n_active: ti.i32,
    value: ti.types.ndarray(dtype=ti.i32, ndim=1),
    mark: ti.types.ndarray(dtype=ti.i32, ndim=2),
    n_changed: ti.types.ndarray(dtype=ti.i32, ndim=1),
    changed: ti.types.ndarray(dtype=ti.i32, ndim=1),
):
    """Write value back to near at the active pixels, unmark them and list those that changed.

    n_changed (1,) int32 is zeroed by the caller; changed must hold n_active entries.
    """
    w = near.shape[1]
    for t in range(n_active):
        p = active[t]
        i = p // w
        j = p - i * w
        mark[i, j] = 0
        if value[t] != near[i, j]:
            near[i, j] = value[t]
            changed[ti.atomic_add(n_changed[0], 1)] = p


@ti.kernel
def jfa_finish(
    seeds: ti.types.ndarray(dtype=ti.u8, ndim=2),
    near: ti.types.ndarray(dtype=ti.i32, ndim=2),
    dist: ti.types.ndarray(dtype=ti.f32, ndim=2),
    index: ti.types.ndarray(dtype=ti.i32, ndim=2),
    want_index: ti.template(),
):
    """dist (H, W) float32 px: 0 on seeds, else to the packed seed in near (inf if none).

    index (H, W) int32 = row * W + col of that seed (a seed's own index on
    seeds, -1 if none), written only when ``want_index``.
    """
    w = near.shape[1]
    for i, j in near:
        p = near[i, j]
        d = ti.math.inf
        if seeds[i, j] != 0:
            p = (i << 16) | j
            d = 0.0
        elif p >= 0:
            d = ti.sqrt(ti.cast(_d2(p, i, j), ti.f32))
        dist[i, j] = d
        if ti.static(want_index):
            seed = -1
            if p >= 0:
                seed = (p >> 16) * w + (p & 0xFFFF)
            index[i, j] = seed


@ti.kernel
def roberts_boundary(labels: ti.types.ndarray(dtype=ti.i32, ndim=2), out: ti.types.ndarray(dtype=ti.u8, ndim=2)):
    """out[i, j] = 1 on boundary pixels of the label image (int32, -1 = outside), else 0. (H, W) both."""
    h = labels.shape[0]
    w = labels.shape[1]
    for i in range(h):  # rows in parallel (a struct-for over an ndarray is slower on the CPU)
        for j in range(w):
            lab = labels[i, j]
            b = 0
            if lab >= 0:
                if i == 0 or j == 0 or i == h - 1 or j == w - 1:
                    b = 1
                elif (
                    labels[i - 1, j - 1] != lab
                    or labels[i - 1, j + 1] != lab
                    or labels[i + 1, j - 1] != lab
                    or labels[i + 1, j + 1] != lab
                ):
                    b = 1
            out[i, j] = ti.cast(b, ti.u8)




@functools.cache
def roberts_boundary_lanes():
    """:func:`roberts_boundary` 16 pixels at a time in SIMD vectors (CPU): the same image.

    labels (H, W / 4) 4-vectors of int32, out (H, W / 4) 4-vectors of uint8
    (W a multiple of 4). A row is swept by blocks of 16 with the blocks
    before and after for the diagonal neighbours; the last block of a row
    reads the last group again where it runs past the image, and writes only
    the groups inside. Compile and call it inside
    ``tpath.runtime.kernel_settings(lanes=True)``.
    """

    @ti.kernel
    def kernel(labels: ti.types.ndarray(dtype=ln.I4, ndim=2), out: ti.types.ndarray(dtype=ln.U4, ndim=2)):
        h = labels.shape[0]
        n4 = labels.shape[1]
        w = 4 * n4
        for i in range(h):  # rows in parallel, blocks in order
            lane = ti.Vector([k for k in ti.static(range(16))])
            up = ti.min(i + 1, h - 1)
            dn = ti.max(i - 1, 0)
            edge_row = ti.select(i == 0 or i == h - 1, 1, 0)
            for jb in range((n4 + 3) // 4):
                g0 = 4 * jb
                c = ln.load(labels, i, g0, 4)
                # the rows above and below, one column left and right (their own values at the image's edge,
                # where the edge rule decides anyway)
                am = ln.load(labels, dn, g0 - 4, 4)
                a0 = ln.load(labels, dn, g0, 4)
                ap = ln.load(labels, dn, g0 + 4, 4)
                bm = ln.load(labels, up, g0 - 4, 4)
                b0 = ln.load(labels, up, g0, 4)
                bp = ln.load(labels, up, g0 + 4, 4)
                dl = ln.left(am, a0, 16)  # (i - 1, j - 1)
                dr = ln.right(a0, ap, 16)  # (i - 1, j + 1)
                ul = ln.left(bm, b0, 16)  # (i + 1, j - 1)
                ur = ln.right(b0, bp, 16)  # (i + 1, j + 1)
                col = lane + g0 * 4
                edge = ln.i32(col == 0) | ln.i32(col == w - 1) | edge_row
                differ = ln.i32(dl != c) | ln.i32(dr != c) | ln.i32(ul != c) | ln.i32(ur != c)
                b = ln.i32(c >= 0) & (edge | differ)
                ln.store(out, i, g0, ti.cast(b, ti.u8), 4)  # the groups inside only: a repeated one has other columns

    return kernel
