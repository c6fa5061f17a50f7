"""3 x 3 stencils on a masked Z-map: Sobel gradient, inclination, mean curvature (SPEC 2.4).

For each pixel inside the mask the 3 x 3 neighbourhood is gathered; a
neighbour outside the mask is filled by linear extrapolation through the
centre from its mirror neighbour (z[p + d] = 2 z[p] - z[p - d]); a diagonal
neighbour whose mirror is missing too is the sum of its two axis steps
(z[p + (a, b)] = z[p + (a, 0)] + z[p + (0, b)] - z[p]), and an axis
neighbour with no mirror takes the centre value (a one-pixel-wide strip). Background pixels therefore
never enter a derivative, and a tilted plane has its exact slope on every
pixel up to its border.

Derivatives along WCS +X (columns) and +Y (rows; row 0 is the lowest Y):

    gx = (Sx * z) sigma / 8,  Sx = [[-1 0 1], [-2 0 2], [-1 0 1]]
    gy = (Sy * z) sigma / 8,  Sy = Sx transposed, +1 on the row above (+Y)

theta = atan(|grad z|) (paper Eq. 4). Second derivatives by central
differences (zxx, zyy, zxy), mean curvature of the graph

    H = ((1 + zy^2) zxx - 2 zx zy zxy + (1 + zx^2) zyy) / (2 (1 + zx^2 + zy^2)^1.5),

i.e. half the Laplacian where the surface is level; H > 0 where the
surface bends upwards (a bowl), in 1/mm. Precision float32 in, float32 out
(float32 arithmetic). The same kernel also flags the C0 creases
(``tpath.regions.creases``, one pass over the neighbourhoods for both).
Checked on x64 (CPU).

Two kernels, one formula (:func:`_values`, written once for scalars and
vectors alike):

- :func:`derivatives`: one pixel at a time, any arch and any image.
- :func:`derivatives_lanes`: the CPU's interior in SIMD vectors of 4, 8 or
  16 pixels along a row (``lanes`` must divide W), the border pixels then
  by :func:`derivatives` (``interior=False``). Taichi's CPU code is scalar
  unless its vectors stay LLVM vectors, so this kernel must be compiled
  with ``real_matrix_scalarize`` off (``tpath.runtime.kernel_settings(lanes=True)``).

Both are compiled without fast math (``kernel_settings``): each difference
is taken before it is scaled, in the order written, so the two kernels give
the same bits and the derivatives keep float32's accuracy (a Sobel sum of
heights of 20 mm loses about 1e-5 mm/mm when reassociated).
"""

import functools

import taichi as ti

from . import lanes as ln


@ti.func
def _atan_pos(x):
    """atan(x) for x >= 0 to float32 accuracy (Cephes atanf: range reduction + degree-9 odd polynomial).

    x : a float32 scalar or vector (lane-wise, by selects instead of branches).
    An inline polynomial instead of a libm call: ~3x faster on the CPU.
    """
    big = x > 2.414213562373095
    mid = x > 0.4142135623730950
    y = ti.select(big, 1.5707963267948966, ti.select(mid, 0.7853981633974483, 0.0))
    num = ti.select(big, -1.0, ti.select(mid, x - 1.0, x))
    den = ti.select(big, x, ti.select(mid, x + 1.0, 1.0))
    t = num / den
    z2 = t * t
    return y + ((((8.05374449538e-2 * z2 - 1.38776856032e-1) * z2 + 1.99777106478e-1) * z2 - 3.33329491539e-1) * z2 * t + t)


@ti.func
def _inside(mask: ti.template(), a: ti.i32, b: ti.i32) -> ti.i32:
    return 0 <= a < mask.shape[0] and 0 <= b < mask.shape[1] and mask[a, b] != 0


@ti.func
def _axis(z: ti.template(), mask: ti.template(), i: ti.i32, j: ti.i32, di: ti.i32, dj: ti.i32) -> ti.f32:
    """z at p + d for an axis step d; mirror extrapolation, else the centre value."""
    c = z[i, j]
    v = c
    if _inside(mask, i + di, j + dj):
        v = z[i + di, j + dj]
    elif _inside(mask, i - di, j - dj):
        v = 2.0 * c - z[i - di, j - dj]
    return v


@ti.func
def _neighbour(z: ti.template(), mask: ti.template(), i: ti.i32, j: ti.i32, di: ti.i32, dj: ti.i32) -> ti.f32:
    """z at p + (di, dj): the pixel, else the mirror extrapolation; else, for a diagonal step, the sum of
    the two axis steps (:func:`_axis`), and for an axis step the centre value."""
    c = z[i, j]
    v = c
    if _inside(mask, i + di, j + dj):
        v = z[i + di, j + dj]
    elif _inside(mask, i - di, j - dj):
        v = 2.0 * c - z[i - di, j - dj]
    elif di != 0 and dj != 0:
        v = _axis(z, mask, i, j, di, 0) + _axis(z, mask, i, j, 0, dj) - c
    return v


@ti.func
def _jump(a, b, tan_angle: ti.f32):
    """1 when the slope angles atan(a) and atan(b) differ by more than atan(tan_angle) (< 90 degrees).

    |atan a - atan b| > angle  <=>  1 + ab <= 0 (a jump of 90 degrees or more)
    or |a - b| > tan(angle) (1 + ab): the tangent of the difference, no atan per pixel.
    a, b : float32 scalars or vectors; the flag is int32 of the same shape.
    """
    d = 1.0 + a * b
    t = tan_angle * d
    # |a - b| > t as two comparisons: Taichi has no abs of a vector on the CPU
    return ti.cast(d <= 0.0, ti.i32) | ti.cast(a - b > t, ti.i32) | ti.cast(b - a > t, ti.i32)


@ti.func
def _crease_at(z: ti.template(), mask: ti.template(), i: ti.i32, j: ti.i32, res: ti.f32, tan_a: ti.f32) -> ti.i32:
    """1 when pixel (i, j) (inside the mask) is a C0 crease: the slope angle towards its two neighbours
    along X or along Y differs by more than atan(tan_a).

    Only an axis whose two neighbours are inside the mask is tested; the
    image border is never a crease (``tpath.regions.creases``).
    """
    h = z.shape[0]
    w = z.shape[1]
    flag = 0
    c = z[i, j]
    if 0 < j < w - 1 and mask[i, j - 1] != 0 and mask[i, j + 1] != 0:
        flag |= _jump((z[i, j + 1] - c) * res, (c - z[i, j - 1]) * res, tan_a)
    if 0 < i < h - 1 and mask[i - 1, j] != 0 and mask[i + 1, j] != 0:
        flag |= _jump((z[i + 1, j] - c) * res, (c - z[i - 1, j]) * res, tan_a)
    return flag


@ti.func
def _values(c, zmm, zm0, zmp, z0m, z0p, zpm, zp0, zpp, res: ti.f32):
    """(gx, gy, theta, curvature) from the 3 x 3 heights (mm) of a pixel, scalars or lane vectors alike.

    z<r><c>: r the row step (m = -1, 0, p = +1; rows along +Y), c the column
    step (+X). Every difference is taken before it is scaled.
    """
    sx = (zmp - zmm) + 2.0 * (z0p - z0m) + (zpp - zpm)
    sy = (zpm - zmm) + 2.0 * (zp0 - zm0) + (zpp - zmp)
    k1 = res / 8.0
    dx = sx * k1
    dy = sy * k1
    theta = _atan_pos(ti.sqrt(dx * dx + dy * dy))  # atan |grad|
    r2 = res * res
    zxx = ((z0p - c) - (c - z0m)) * r2
    zyy = ((zp0 - c) - (c - zm0)) * r2
    zxy = ((zpp - zpm) - (zmp - zmm)) * (r2 / 4.0)
    g2 = 1.0 + dx * dx + dy * dy
    num = (1.0 + dy * dy) * zxx - 2.0 * dx * dy * zxy + (1.0 + dx * dx) * zyy
    return dx, dy, theta, num / (2.0 * g2 * ti.sqrt(g2))


@ti.func
def _store(gx: ti.template(), gy: ti.template(), theta: ti.template(), curv: ti.template(), crease: ti.template(),
           i: ti.i32, j: ti.i32, c: ti.f32, zmm: ti.f32, zm0: ti.f32, zmp: ti.f32, z0m: ti.f32, z0p: ti.f32,
           zpm: ti.f32, zp0: ti.f32, zpp: ti.f32, res: ti.f32, cf: ti.i32, want_crease: ti.template()):
    """Gradient, inclination, curvature (and crease flag cf) of pixel (i, j) from its 3 x 3 values, stored."""
    dx, dy, th, cv = _values(c, zmm, zm0, zmp, z0m, z0p, zpm, zp0, zpp, res)
    gx[i, j] = dx
    gy[i, j] = dy
    theta[i, j] = th
    curv[i, j] = cv
    if ti.static(want_crease):
        crease[i, j] = ti.cast(cf, ti.u8)


@ti.kernel
def derivatives(
    z: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    res: ti.f32,
    gx: ti.types.ndarray(dtype=ti.f32, ndim=2),
    gy: ti.types.ndarray(dtype=ti.f32, ndim=2),
    theta: ti.types.ndarray(dtype=ti.f32, ndim=2),
    curv: ti.types.ndarray(dtype=ti.f32, ndim=2),
    angle: ti.f32,
    crease: ti.types.ndarray(dtype=ti.u8, ndim=2),
    want_crease: ti.template(),
    border: ti.types.ndarray(dtype=ti.i32, ndim=1),
    n_border: ti.types.ndarray(dtype=ti.i32, ndim=1),
    interior: ti.template(),
):
    """Gradient (mm/mm), inclination (rad) and mean curvature (1/mm), NaN outside the mask; and, when
    ``want_crease``, the C0 creases (:func:`_crease_at`) for ``angle`` (rad) from the same neighbourhood
    reads (else ``crease`` is not touched: pass any (1, 1) array).

    The first loop does every pixel whose 3 x 3 neighbourhood is on the
    surface and lists the others of the mask in ``border`` ((H W,) int32
    scratch, row-major indices; ``n_border`` (1,) int32, zero on entry,
    counts them); the second loop does those, each neighbour by the
    extrapolation rule. Apart, the first loop's body stays small, and the
    rule is translated once. With ``interior`` False only the second loop
    runs, on the border pixels that :func:`derivatives_lanes` listed.
    """
    tan_a = ti.tan(angle)
    h = z.shape[0]
    w = z.shape[1]
    if ti.static(interior):
        for i in range(h):  # rows in parallel, columns in order (no index division)
            for j in range(w):
                if mask[i, j] == 0:
                    gx[i, j] = ti.math.nan
                    gy[i, j] = ti.math.nan
                    theta[i, j] = ti.math.nan
                    curv[i, j] = ti.math.nan
                    if ti.static(want_crease):
                        crease[i, j] = ti.u8(0)
                else:
                    full = 0
                    if 0 < i < h - 1 and 0 < j < w - 1:
                        if (mask[i - 1, j - 1] & mask[i - 1, j] & mask[i - 1, j + 1] & mask[i, j - 1] & mask[i, j + 1]
                                & mask[i + 1, j - 1] & mask[i + 1, j] & mask[i + 1, j + 1]) != 0:
                            full = 1
                    if full == 1:  # the whole 3 x 3 neighbourhood is on the surface
                        c = z[i, j]
                        # z[di, dj] with di along rows (+Y), dj along columns (+X)
                        zmm = z[i - 1, j - 1]
                        zm0 = z[i - 1, j]
                        zmp = z[i - 1, j + 1]
                        z0m = z[i, j - 1]
                        z0p = z[i, j + 1]
                        zpm = z[i + 1, j - 1]
                        zp0 = z[i + 1, j]
                        zpp = z[i + 1, j + 1]
                        cf = 0
                        if ti.static(want_crease):  # both axes have both neighbours: _crease_at on the values read
                            cf = _jump((z0p - c) * res, (c - z0m) * res, tan_a) | _jump((zp0 - c) * res, (c - zm0) * res, tan_a)
                        _store(gx, gy, theta, curv, crease, i, j, c, zmm, zm0, zmp, z0m, z0p, zpm, zp0, zpp, res, cf,
                               want_crease)
                    else:
                        border[ti.atomic_add(n_border[0], 1)] = i * w + j
    for t in range(n_border[0]):  # the mask's border pixels (a few per thousand), in any order
        p = border[t]
        i = p // w
        j = p - i * w
        c = z[i, j]
        cf = 0
        if ti.static(want_crease):
            cf = _crease_at(z, mask, i, j, res, tan_a)
        # the eight neighbours in row-major order, by one (runtime) loop over one copy of the rule
        nb = ti.Vector([c, c, c, c, c, c, c, c], dt=ti.f32)
        for k in range(8):
            q = k + k // 4  # skip the centre (index 4 of the 3 x 3)
            nb[k] = _neighbour(z, mask, i, j, q // 3 - 1, q % 3 - 1)
        _store(gx, gy, theta, curv, crease, i, j, c, nb[0], nb[1], nb[2], nb[3], nb[4], nb[5], nb[6], nb[7], res, cf,
               want_crease)


# --------------------------------------------------------------------------- the interior in SIMD lanes (CPU)

#: lane counts that :func:`derivatives_lanes` is built for (AVX-512, AVX2 and SSE widths of float32)
LANES = (16, 8, 4)

@functools.cache
def derivatives_lanes(lanes: int):
    """The kernel that does :func:`derivatives`' first loop ``lanes`` pixels at a time (4, 8 or 16).

    Arguments: z (H, W / 4) 4-vectors of float32 (the (H, W) image viewed
    as such), mask (H, W / 4) 4-vectors of uint8, res (px/mm); gx, gy,
    theta, curv (H, W / lanes) ``lanes``-vectors of float32, aligned to
    4 ``lanes`` bytes; angle (rad), crease (H, W / lanes) ``lanes``-vectors
    of uint8 (any (1, 1) one when not ``want_crease``), border (H W,) int32
    and n_border (1,) int32 as in :func:`derivatives`. W must be a multiple
    of ``lanes``.

    A row is swept by blocks of ``lanes`` pixels; the blocks before and
    after are kept for the neighbours across the block's edges, so each
    step reads one block of each of the three rows. A pixel whose 3 x 3
    neighbourhood is all inside the mask gets its values, a background
    pixel NaN, and any other mask pixel is listed in ``border`` for
    :func:`derivatives` to do (its values here are NaN until then).
    Compile and call it inside ``tpath.runtime.kernel_settings(lanes=True)``.
    """
    if lanes not in LANES:
        raise ValueError(f"lanes: expected one of {LANES}, got {lanes}")
    groups = lanes // 4  # 4-vectors per block
    FL = ti.types.vector(lanes, ti.f32)
    UL = ti.types.vector(lanes, ti.u8)
    IL = ti.types.vector(lanes, ti.i32)

    @ti.kernel
    def kernel(
        z: ti.types.ndarray(dtype=ln.F4, ndim=2),
        mask: ti.types.ndarray(dtype=ln.U4, ndim=2),
        res: ti.f32,
        gx: ti.types.ndarray(dtype=FL, ndim=2),
        gy: ti.types.ndarray(dtype=FL, ndim=2),
        theta: ti.types.ndarray(dtype=FL, ndim=2),
        curv: ti.types.ndarray(dtype=FL, ndim=2),
        angle: ti.f32,
        crease: ti.types.ndarray(dtype=UL, ndim=2),
        want_crease: ti.template(),
        border: ti.types.ndarray(dtype=ti.i32, ndim=1),
        n_border: ti.types.ndarray(dtype=ti.i32, ndim=1),
    ):
        h = z.shape[0]
        nb = gx.shape[1]
        w = nb * lanes
        for i in range(h):  # rows in parallel, blocks in order
            tan_a = ti.tan(angle)
            nan = FL(ti.math.nan)
            dn = ti.max(i - 1, 0)  # rows i - 1 and i + 1, clamped: an edge row has no full neighbourhood
            up = ti.min(i + 1, h - 1)
            row_ok = ti.select(0 < i < h - 1, 1, 0)
            # blocks jb - 1 (p), jb (c), jb + 1 (n) of rows i - 1 (m), i (0), i + 1 (p); m*: the column's three
            # mask bytes all on (zero left of the image and right of it); s*: the pixel's own mask byte
            pm = ln.load(z, dn, 0, groups)
            p0 = ln.load(z, i, 0, groups)
            pp = ln.load(z, up, 0, groups)
            cm = pm
            c0 = p0
            cp = pp
            mp = IL(0)
            sc = ti.cast(ln.load(mask, i, 0, groups), ti.i32)
            mc = (ti.cast(ln.load(mask, dn, 0, groups), ti.i32) * sc * ti.cast(ln.load(mask, up, 0, groups), ti.i32)
                  * row_ok)
            for jb in range(nb):
                jn = ti.min(jb + 1, nb - 1)
                nm = ln.load(z, dn, jn * groups, groups)
                n0 = ln.load(z, i, jn * groups, groups)
                np_ = ln.load(z, up, jn * groups, groups)
                sn = ti.cast(ln.load(mask, i, jn * groups, groups), ti.i32)
                mn = (ti.cast(ln.load(mask, dn, jn * groups, groups), ti.i32) * sn * ti.cast(ln.load(mask, up, jn * groups, groups), ti.i32)
                      * row_ok * ti.select(jb + 1 < nb, 1, 0))
                full = ln.left(mp, mc, lanes) * mc * ln.right(mc, mn, lanes)
                zmm = ln.left(pm, cm, lanes)
                zmp = ln.right(cm, nm, lanes)
                z0m = ln.left(p0, c0, lanes)
                z0p = ln.right(c0, n0, lanes)
                zpm = ln.left(pp, cp, lanes)
                zpp = ln.right(cp, np_, lanes)
                dx, dy, th, cv = _values(c0, zmm, cm, zmp, z0m, z0p, zpm, cp, zpp, res)
                keep = full != 0
                gx[i, jb] = ti.select(keep, dx, nan)
                gy[i, jb] = ti.select(keep, dy, nan)
                theta[i, jb] = ti.select(keep, th, nan)
                curv[i, jb] = ti.select(keep, cv, nan)
                if ti.static(want_crease):  # both axes have both neighbours where full: _crease_at on these values
                    cf = _jump((z0p - c0) * res, (c0 - z0m) * res, tan_a) | _jump((cp - c0) * res, (c0 - cm) * res, tan_a)
                    crease[i, jb] = ti.cast(cf * full, ti.u8)
                listed = sc * (1 - full)  # on the surface, its neighbourhood not: a border pixel
                if listed.sum() != 0:
                    for k in ti.static(range(lanes)):
                        if listed[k] != 0:
                            border[ti.atomic_add(n_border[0], 1)] = i * w + jb * lanes + k
                pm, p0, pp, mp = cm, c0, cp, mc
                cm, c0, cp, mc, sc = nm, n0, np_, mn, sn

    return kernel
