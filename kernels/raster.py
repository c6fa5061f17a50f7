"""Triangle rasterisation into a Z-map (SPEC 2.3), binned by bands of image rows.

Algorithm: the image is cut into bands of ``band_rows`` consecutive rows.
``bin_count`` and ``bin_fill`` list, for every band, the faces whose
bounding box reaches one of its pixel-centre rows: a counting sort over
chunks of faces, one task per chunk, so there are no atomics and each band
lists its faces in face order. ``scan_bands`` then draws band after band,
each in one thread (on a CPU every thread takes an interleaved share of the
bands): it fills the band's rows with NaN, scans every listed face on the
band's rows and keeps the highest height per pixel centre (the first hit of
a ray cast along -Z). A band is owned by one thread, so the maximum needs
no atomics, and its rows stay in cache while its faces are drawn. The host
reads the mask off the result (``z == z``). In its occlusion mode the same
kernel walks the same bins to count, per upward face, the centres it covers
and those where the Z-map lies above it.

On each row the centres a face covers form one run of columns (each
computed edge function is monotone along a row). The run is bracketed by
turning each edge's half-plane into a column interval, widened by a bound on
the rounding of the edge function and one column; its two ends are then
found with the exact test, walking inwards, and the centres between them
are written without testing. Heights come from the face's plane in float64,
``z0 + (nx (x - x0) + ny (y - y0)) / nz`` with the numerator summed before
the one division (as well conditioned as barycentric interpolation), clamped
to the face's z range.

Fill rule: an edge function is always evaluated with the edge's lower-index
vertex as its origin, ``e = P (py - ly) - Q (px - lx)`` with ``(P, Q)`` the
edge's direction in the counter-clockwise triangle; the two triangles that
share an edge compute bit-identical values of opposite sign (IEEE rounding
is symmetric in sign, and both run the same instructions). A centre exactly
on a shared edge is given to one of them by a top-left rule, so there are no
holes and no double hits. Pixel centres come from host tables ``xs`` (W,)
and ``ys`` (H,) (``x0 + (i + 0.5) / sigma`` in float64), the same numbers
for every face. Bounding boxes are widened by 1e-6 px so that a centre
exactly on a vertex or a horizontal edge is always tested.

Precision: edge functions and heights in float64, heights stored as
float32; the result equals ``tpath._reference.rasterise_reference`` (mask
bit for bit, heights to float32 rounding). Checked on x64 (CPU); CUDA uses
the same code (float64 there too).
"""

import taichi as ti

#: bounding boxes are widened by this many px before rounding to centres
BOX_SLACK_PX = 1.0e-6
#: relative bound on the rounding of an edge function (thousands of ulps)
EDGE_SLACK = 1.0e-12
#: rows of a triangle narrower than this (columns) are scanned over the whole box
SPAN_MIN_COLS = 6


@ti.func
def _chunk(c: ti.i32, n: ti.i32, n_chunks: ti.i32):
    """Faces [f0, f1) of chunk c of n_chunks (products in int64: c * n overflows int32 past ~2**31)."""
    f0 = ti.cast(ti.cast(c, ti.i64) * n // n_chunks, ti.i32)
    f1 = ti.cast(ti.cast(c + 1, ti.i64) * n // n_chunks, ti.i32)
    return f0, f1


@ti.func
def _edge(ax: ti.f64, ay: ti.f64, bx: ti.f64, by: ti.f64, px: ti.f64, py: ti.f64) -> ti.f64:
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


@ti.func
def _box(verts: ti.template(), i0: ti.i32, i1: ti.i32, i2: ti.i32, o: ti.f64, res: ti.f64, n: ti.i32, axis: ti.template()):
    """First and last pixel-centre index (clamped to [0, n-1]) inside the triangle's extent along ``axis``."""
    lo = ti.min(verts[i0, axis], verts[i1, axis], verts[i2, axis])
    hi = ti.max(verts[i0, axis], verts[i1, axis], verts[i2, axis])
    a = ti.max(0, ti.cast(ti.ceil((lo - o) * res - 0.5 - BOX_SLACK_PX), ti.i32))
    b = ti.min(n - 1, ti.cast(ti.floor((hi - o) * res - 0.5 + BOX_SLACK_PX), ti.i32))
    return a, b


@ti.func
def _face_rows(verts: ti.template(), faces: ti.template(), f: ti.i32, x0: ti.f64, y0: ti.f64, res: ti.f64,
               height: ti.i32, width: ti.i32):
    """First and last centre row face f may cover (last < first: none)."""
    i0 = faces[f, 0]
    i1 = faces[f, 1]
    i2 = faces[f, 2]
    a2 = _edge(verts[i0, 0], verts[i0, 1], verts[i1, 0], verts[i1, 1], verts[i2, 0], verts[i2, 1])
    r0, r1 = _box(verts, i0, i1, i2, y0, res, height, 1)
    c0, c1 = _box(verts, i0, i1, i2, x0, res, width, 0)
    if a2 == 0.0 or c1 < c0:
        r1 = r0 - 1
    return r0, r1


@ti.kernel
def bin_count(
    verts: ti.types.ndarray(dtype=ti.f64, ndim=2),
    faces: ti.types.ndarray(dtype=ti.i32, ndim=2),
    x0: ti.f64,
    y0: ti.f64,
    res: ti.f64,
    height: ti.i32,
    width: ti.i32,
    band_rows: ti.i32,
    count: ti.types.ndarray(dtype=ti.i32, ndim=2),
    tri_r0: ti.types.ndarray(dtype=ti.i32, ndim=1),
    tri_r1: ti.types.ndarray(dtype=ti.i32, ndim=1),
    rep: ti.i32,
):
    """Per face: first/last centre row it may cover (tri_r1 < tri_r0: none).

    count (C, n_bands), zero on entry: count[c, b] = faces of chunk c (the
    faces c F / C .. (c + 1) F / C - 1) listed in band b. One task per
    chunk, so no atomics. Faces with a zero projected area or no centre
    column in the image cover nothing. rep: see ``tpath.runtime.FEW_ITEMS_REP`` (1 on a GPU).
    """
    n = faces.shape[0]
    n_chunks = count.shape[0]
    for t in range(n_chunks * rep):
        if t % rep != 0:
            continue
        c = t // rep
        f0, f1 = _chunk(c, n, n_chunks)
        for f in range(f0, f1):
            r0, r1 = _face_rows(verts, faces, f, x0, y0, res, height, width)
            tri_r0[f] = r0
            tri_r1[f] = r1
            if r1 >= r0:
                for b in range(r0 // band_rows, r1 // band_rows + 1):
                    count[c, b] += 1


@ti.kernel
def bin_fill(
    tri_r0: ti.types.ndarray(dtype=ti.i32, ndim=1),
    tri_r1: ti.types.ndarray(dtype=ti.i32, ndim=1),
    band_rows: ti.i32,
    offset: ti.types.ndarray(dtype=ti.i64, ndim=2),
    band_tris: ti.types.ndarray(dtype=ti.i32, ndim=1),
    rep: ti.i32,
):
    """Counting sort of the faces into bands, in face order within each band.

    offset (C, n_bands): where chunk c writes its first face of band b (the
    host's prefix sums of ``bin_count``'s counts); advanced in place.
    """
    n = tri_r0.shape[0]
    n_chunks = offset.shape[0]
    for t in range(n_chunks * rep):
        if t % rep != 0:
            continue
        c = t // rep
        f0, f1 = _chunk(c, n, n_chunks)
        for f in range(f0, f1):
            r0 = tri_r0[f]
            r1 = tri_r1[f]
            if r1 >= r0:
                for b in range(r0 // band_rows, r1 // band_rows + 1):
                    band_tris[offset[c, b]] = f
                    offset[c, b] += 1


@ti.func
def _edge_setup(verts: ti.template(), ia: ti.i32, ib: ti.i32):
    """(lx, ly, P, Q, tl) of the CCW edge a -> b: origin at the lower-index vertex, direction b - a.

    tl = 1 when a centre exactly on the edge belongs to this triangle (top-left rule:
    a top edge is horizontal going left, a left edge goes down).
    """
    lo = ti.min(ia, ib)
    hi = ti.max(ia, ib)
    lx = verts[lo, 0]
    ly = verts[lo, 1]
    dx = verts[hi, 0] - lx
    dy = verts[hi, 1] - ly
    if ia > ib:
        dx = -dx
        dy = -dy
    tl = 0
    if (dy == 0.0 and dx < 0.0) or dy < 0.0:
        tl = 1
    return lx, ly, dx, dy, tl


@ti.func
def _owns(e: ti.f64, tl: ti.i32) -> ti.i32:
    r = 0
    if e > 0.0 or (e == 0.0 and tl == 1):
        r = 1
    return r


@ti.func
def _narrow(e0: ti.f64, q: ti.f64, p: ti.f64, py: ti.f64, ly: ti.f64, xabs: ti.f64, lx: ti.f64, res: ti.f64,
            t_lo: ti.i32, t_hi: ti.i32, n: ti.i32):
    """Columns t (offsets from the first box column) where e0 - q t / res may reach >= 0, given rounding."""
    d = -q / res  # change of the edge function per column
    slack = EDGE_SLACK * (ti.abs(p) * (ti.abs(py) + ti.abs(ly)) + ti.abs(q) * (xabs + ti.abs(lx))) + 1.0e-300
    lim = ti.cast(n + 2, ti.f64)
    if d > 0.0:
        t = ti.max(ti.min(-(e0 + slack) / d, lim), -2.0)
        t_lo = ti.max(t_lo, ti.cast(ti.ceil(t), ti.i32) - 1)
    elif d < 0.0:
        t = ti.max(ti.min((e0 + slack) / (-d), lim), -2.0)
        t_hi = ti.min(t_hi, ti.cast(ti.floor(t), ti.i32) + 1)
    elif e0 + slack < 0.0:
        t_hi = -1
    return t_lo, t_hi


@ti.func
def _inside(px: ti.f64, a0: ti.f64, q0: ti.f64, lx0: ti.f64, tl0: ti.i32, a1: ti.f64, q1: ti.f64, lx1: ti.f64,
            tl1: ti.i32, a2: ti.f64, q2: ti.f64, lx2: ti.f64, tl2: ti.i32) -> ti.i32:
    """The exact test of one centre (row constants a_k = P_k (py - ly_k) given)."""
    return _owns(a0 - q0 * (px - lx0), tl0) & _owns(a1 - q1 * (px - lx1), tl1) & _owns(a2 - q2 * (px - lx2), tl2)


@ti.func
def _is_nan(v: ti.f32) -> ti.i32:
    """NaN by its bits (immune to fast-math)."""
    return (ti.bit_cast(v, ti.i32) & 0x7FFFFFFF) > 0x7F800000


@ti.func
def _scan(
    verts: ti.template(),
    faces: ti.template(),
    f: ti.i32,
    xs: ti.template(),
    ys: ti.template(),
    r_lo: ti.i32,
    r_hi: ti.i32,
    x0: ti.f64,
    res: ti.f64,
    zmap: ti.template(),
    mask: ti.template(),
    tol: ti.f64,
    occl: ti.i32,
):
    """Scan face f on rows r_lo..r_hi (inclusive).

    On each row the covered centres form one run of columns (each computed
    edge function is monotone along the row): its two ends are found by the
    exact test, walking inwards from the predicted interval, and the run
    in between is written without testing. Heights come from the plane of
    the triangle in float64, clamped to the triangle's z range.

    occl = 0: keep the highest height per covered centre in zmap (NaN = none yet);
    occl = 2: the same, and ``cov`` counts the centres f covers.
    occl = 1: count (covered, hidden) centres of f if it faces up in the file's
    winding, zmap being read only (hidden: mask set and zmap > z + tol).
    """
    width = zmap.shape[1]
    cov = 0
    hid = 0
    i0 = faces[f, 0]
    i1 = faces[f, 1]
    i2 = faces[f, 2]
    a2 = _edge(verts[i0, 0], verts[i0, 1], verts[i1, 0], verts[i1, 1], verts[i2, 0], verts[i2, 1])
    up = a2 > 0.0
    if a2 < 0.0:  # make the projected triangle counter-clockwise
        i1, i2 = i2, i1
    go = a2 != 0.0
    if occl == 1:
        go = up
    if go:
        c0, c1 = _box(verts, i0, i1, i2, x0, res, width, 0)
        vx0 = verts[i0, 0]
        vy0 = verts[i0, 1]
        vz0 = verts[i0, 2]
        ux = verts[i1, 0] - vx0
        uy = verts[i1, 1] - vy0
        uz = verts[i1, 2] - vz0
        wx = verts[i2, 0] - vx0
        wy = verts[i2, 1] - vy0
        wz = verts[i2, 2] - vz0
        # z = z0 + (nx (x - x0) + ny (y - y0)) / nz: the numerator is summed before the one
        # division, so a sliver's ill-conditioned nz scales the (small) height step only
        nz = ux * wy - uy * wx
        nx = uz * wy - uy * wz
        ny = ux * wz - uz * wx
        inv = ti.cast(0.0, ti.f64)
        if nz != 0.0:
            inv = 1.0 / nz
        zlo = ti.min(vz0, verts[i1, 2], verts[i2, 2])
        zhi = ti.max(vz0, verts[i1, 2], verts[i2, 2])
        # e0: edge i1 -> i2 (opposite v0), e1: i2 -> i0, e2: i0 -> i1
        lx0, ly0, p0, q0, tl0 = _edge_setup(verts, i1, i2)
        lx1, ly1, p1, q1, tl1 = _edge_setup(verts, i2, i0)
        lx2, ly2, p2, q2, tl2 = _edge_setup(verts, i0, i1)
        xa = xs[c0]
        xabs = ti.max(ti.abs(xa), ti.abs(xs[c1]))
        narrow = c1 - c0 + 1 >= SPAN_MIN_COLS
        for iy in range(r_lo, r_hi + 1):
            py = ys[iy]
            a0 = p0 * (py - ly0)
            a1 = p1 * (py - ly1)
            a2r = p2 * (py - ly2)
            ca = c0
            cb = c1
            if narrow:
                n = c1 - c0
                t_lo = 0
                t_hi = n
                t_lo, t_hi = _narrow(a0 - q0 * (xa - lx0), q0, p0, py, ly0, xabs, lx0, res, t_lo, t_hi, n)
                t_lo, t_hi = _narrow(a1 - q1 * (xa - lx1), q1, p1, py, ly1, xabs, lx1, res, t_lo, t_hi, n)
                t_lo, t_hi = _narrow(a2r - q2 * (xa - lx2), q2, p2, py, ly2, xabs, lx2, res, t_lo, t_hi, n)
                ca = c0 + ti.max(t_lo, 0)
                cb = c0 + ti.min(t_hi, n)
            # first covered column of the run
            while ca <= cb:
                if _inside(xs[ca], a0, q0, lx0, tl0, a1, q1, lx1, tl1, a2r, q2, lx2, tl2):
                    break
                ca += 1
            if ca <= cb:
                while cb > ca:
                    if _inside(xs[cb], a0, q0, lx0, tl0, a1, q1, lx1, tl1, a2r, q2, lx2, tl2):
                        break
                    cb -= 1
                zr = ny * (py - vy0)
                if occl == 1:
                    cov += cb - ca + 1
                    for ix in range(ca, cb + 1):
                        z = ti.min(ti.max(vz0 + (zr + nx * (xs[ix] - vx0)) * inv, zlo), zhi)
                        if mask[iy, ix] != 0 and ti.cast(zmap[iy, ix], ti.f64) > z + tol:
                            hid += 1
                else:
                    if occl == 2:
                        cov += cb - ca + 1
                    for ix in range(ca, cb + 1):
                        zf = ti.cast(ti.min(ti.max(vz0 + (zr + nx * (xs[ix] - vx0)) * inv, zlo), zhi), ti.f32)
                        cur = zmap[iy, ix]
                        if _is_nan(cur) or zf > cur:
                            zmap[iy, ix] = zf
    return cov, hid


@ti.kernel
def scan_bands(
    verts: ti.types.ndarray(dtype=ti.f64, ndim=2),
    faces: ti.types.ndarray(dtype=ti.i32, ndim=2),
    xs: ti.types.ndarray(dtype=ti.f64, ndim=1),
    ys: ti.types.ndarray(dtype=ti.f64, ndim=1),
    band_start: ti.types.ndarray(dtype=ti.i64, ndim=1),
    band_tris: ti.types.ndarray(dtype=ti.i32, ndim=1),
    tri_r0: ti.types.ndarray(dtype=ti.i32, ndim=1),
    tri_r1: ti.types.ndarray(dtype=ti.i32, ndim=1),
    band_rows: ti.i32,
    x0: ti.f64,
    res: ti.f64,
    mode: ti.i32,
    tol: ti.f64,
    zmap: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    covered: ti.types.ndarray(dtype=ti.i32, ndim=1),
    hidden: ti.types.ndarray(dtype=ti.i32, ndim=1),
    slots: ti.i32,
    rep: ti.i32,
):
    """Bands b = s, s + slots, s + 2 slots, ... per slot s (each band in one thread);
    xs (W,), ys (H,) float64: pixel-centre coordinates (mm). tpath passes slots =
    the bands, so each band is a slot of its own, and rep = ``tpath.runtime.loop_rep()``
    (on a CPU one band per task, the threads taking them in turn; 1 on a GPU).

    mode 0 (raster): the Z-map (H, W) float32 mm, NaN where no face covers the
    centre; zmap needs no initialisation (the host derives the mask as
    ``zmap == zmap``); mask, covered, hidden are not used (pass any small
    arrays). mode 2: the same, and covered (F,) int32, zero on entry, gets
    the pixel centres each face covers (any orientation: their sum is the
    number of (face, centre) pairs).

    mode 1 (occlusion): per face, the pixel centres it covers (covered) and
    those where the Z-map lies more than tol above it (hidden), counted only
    for faces whose normal points up (n_z > 0 from the vertex order): those
    are the ones that would have to be machined from +Z. zmap and mask
    (H, W) uint8 are read only; covered, hidden (F,) int32 must be zero on
    entry (integer sums, so the result does not depend on thread order).

    One kernel for both, so a process compiles (or loads) it once.
    """
    h = zmap.shape[0]
    w = zmap.shape[1]
    n_bands = band_start.shape[0] - 1
    for t in range(slots * rep):
        if t % rep != 0:
            continue
        b = t // rep
        while b < n_bands:
            ra = b * band_rows
            rb = ti.min(ra + band_rows, h) - 1
            if mode != 1:
                for iy in range(ra, rb + 1):
                    for ix in range(w):
                        zmap[iy, ix] = ti.math.nan
            k = band_start[b]
            while k < band_start[b + 1]:  # int64 index (a while loop: range() would be int32)
                f = band_tris[k]
                cov, hid = _scan(verts, faces, f, xs, ys, ti.max(tri_r0[f], ra), ti.min(tri_r1[f], rb), x0, res, zmap,
                                 mask, tol, mode)
                if cov > 0:
                    ti.atomic_add(covered[f], cov)
                if hid > 0:
                    ti.atomic_add(hidden[f], hid)
                k += 1
            b += slots
