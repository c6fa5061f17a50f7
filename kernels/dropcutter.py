"""Drop-cutter for a ball end on the Z-map: a thread per tool position or per group of neighbouring ones.

For each ball centre (x, y, z) the kernel finds the lowest centre height at
which the ball touches but does not enter the Z-map, when that is above the
given z: max over pixels p with horizontal distance d <= R of
z_p + sqrt(R^2 - d^2), with the pixel that attains it (the first in
row-major order on ties, so the result does not depend on thread order).
Pixels outside the mask carry a height below -1e30 (the host passes -3e38).

Blocks of B x B pixels whose highest pixel could not reach above the
current height (block max + sqrt(R^2 - d_min^2) <= best, d_min the
distance from the centre to the block) are skipped, and so are the
B/2 x B/2 quarters of a block that passes, each on its own maximum: a
ball that sits clear of the surface costs a few block tests instead of
pi (R sigma)^2 pixel tests, and a ball tangent to a slope scans only the
quarters near its contact (B even; ``quarter_max`` holds the quarters'
maxima, ``block_max`` the blocks'). The blocks are visited by super blocks
of SUPER x SUPER blocks, each first tested on its own maximum the same way.

Planes. Each ball comes with a hint, a unit normal n (the normal at its
contact point, where the caller knows one). The ball's lower surface f is
strongly convex (its Hessian is at least I / R), so at x0 = centre - R n
it lies at least |x - x0|^2 / 2R above its tangent plane P there. Every
tile (quarter, block, super block) keeps a plane L and the height dev that
its surface pixels rise above L at most (``tile_planes``); since L - P is
linear, its largest value on the tile is at a corner, and a tile where
max(L - P) + dev stays below min |x - x0|^2 / 2R (plus the ball's rise so
far) has no pixel that could lift the ball: it is skipped. The test only
skips tiles that the pixel test would not take, so the result is the same
bits for any hint (a hint with n_z below MIN_HINT_NZ, or NaN, turns it
off); for a ball tangent to a smooth surface it leaves only the tiles
around the contact.

Groups. ``tangent_touch`` drops the balls of GROUP x GROUP neighbouring
pixels in one thread, ``chord_drop`` those of CHUNK consecutive samples of
a move, ``drop`` DROP_GROUP consecutive balls (a path's neighbours): their
centres lie in a small box and their tangent planes nearly agree. The
group walks the tiles once (``_candidates``) with tests that hold for all
its balls at once (the box's distance to a tile, the lowest start, and one
plane below every ball's tangent plane for the normal the group shares)
and keeps the quarters that may lift one of them (for the tangent balls
and the chord samples, which mostly stay clear, a quarter near the contact
also goes when each of its pixels lies below the group's bound); each ball
then runs its own tests over those quarters alone (``_drop_listed``). A
tile the group drops is one every ball's own test would drop, so each ball
gets the same bits; a group with more than CAP quarters (rough ground) or
a ball with no finite place drops each ball over all tiles. A tangent or
chord group with no quarter left needs no ball drop: none is lifted.
float64 arithmetic; checked on x64 (CPU).
"""

import taichi as ti

from . import lanes as ln
from .ball import fill_centres, may_exceed

F16 = ti.types.vector(16, ti.f32)  # a 4 x 4 quarter's tile
SUPER = 4  # blocks per side of a super block
MIN_HINT_NZ = 0.05  # a hint normal flatter than this (or NaN) gives no tangent plane
GROUP = 4  # tangent_touch: pixels per side of the group of balls one thread drops
CHUNK = 16  # chord_drop: consecutive samples of a move dropped as one group
DROP_GROUP = 4  # drop: consecutive balls (neighbours along a path) dropped as one group
CAP = 32  # quarters a group's candidate list holds (a group with more drops each ball over all tiles)


@ti.func
def _may_reach(a0: ti.i32, b0: ti.i32, n: ti.i32, zmax: ti.f32, cx: ti.f64, cy: ti.f64, best: ti.f64,
               xs: ti.template(), ys: ti.template(), r2: ti.f64) -> ti.i32:
    """1 when the n x n pixels from (a0, b0), highest zmax, could lift the ball centred at (cx, cy) above best."""
    dy = ti.max(0.0, ti.max(ys[a0] - cy, cy - ys[a0 + n - 1]))
    dx = ti.max(0.0, ti.max(xs[b0] - cx, cx - xs[b0 + n - 1]))
    d2 = dx * dx + dy * dy
    z = ti.cast(zmax, ti.f64)
    out = 0
    if d2 <= r2 and z > -1.0e30:
        if may_exceed(z, r2 - d2, best):  # z + sqrt(r2 - d2) > best, erring towards 1
            out = 1
    return out


@ti.func
def _pixel(zp32: ti.f32, xs: ti.template(), a: ti.i32, b: ti.i32, cx: ti.f64, cy: ti.f64, dy2: ti.f64,
           r2: ti.f64, best: ti.template(), bi: ti.template(), bj: ti.template()):
    """Pixel (a, b) of height zp32 against the ball at (cx, cy): raise best to its height and take it as
    (bi, bj) when higher (or as high and first in row-major order). dy2 : (ys[a] - cy)^2."""
    zp = ti.cast(zp32, ti.f64)
    if zp > -1.0e30:
        px = xs[b]
        d2 = (px - cx) * (px - cx) + dy2
        # the sqrt only for pixels that may reach best
        if d2 <= r2 and may_exceed(zp, r2 - d2, best):
            zc = zp + ti.sqrt(r2 - d2)
            if zc > best or (zc == best and bi >= 0 and (a < bi or (a == bi and b < bj))):
                best = zc
                bi = a
                bj = b


@ti.func
def _tile_may_reach(zv, xs: ti.template(), ys: ti.template(), a0: ti.i32, b0: ti.i32, cx: ti.f64, cy: ti.f64,
                    r2: ti.f64, best: ti.f64) -> ti.i32:
    """1 when a pixel of the 4 x 4 quarter at (a0, b0), heights ``zv`` (its tile as one 16-vector, row-major),
    may pass ``_pixel``'s test: the 16 pixels in SIMD lanes.

    A looser test than ``_pixel``'s (twice its margin on the gap, a 1e-12
    relative slack on the reach), so a quarter it drops has no pixel that
    ``_pixel`` would take, at this best or any higher one. Tile entries past
    the image hold the fill height (below -1e30), which no lane takes.
    """
    z = ti.Vector([ti.cast(zv[k], ti.f64) for k in ti.static(range(16))])
    pxs = [xs[b0 + k] for k in ti.static(range(4))]
    pys = [ys[a0 + t] for t in ti.static(range(4))]
    dx = ti.Vector([pxs[k] for t in ti.static(range(4)) for k in ti.static(range(4))]) - cx
    dy = ti.Vector([pys[t] for t in ti.static(range(4)) for k in ti.static(range(4))]) - cy
    d2 = dx * dx + dy * dy
    q = r2 - d2
    gap = best - z - 2.0e-9 * (1.0 + ti.abs(best))
    clear = ln.i32(gap > 0.0) * ln.i32(q < gap * gap * (1.0 - 2.0e-9))
    cand = ln.i32(z > -1.0e30) * ln.i32(d2 <= r2 * (1.0 + 1.0e-12)) * (1 - clear)
    return cand.max()


@ti.func
def _tile_box(xs: ti.template(), ys: ti.template(), a0: ti.i32, b0: ti.i32, n: ti.i32):
    """The n x n tile at (a0, b0): its centre and half extents (xc, hx, yc, hy), mm, a float64 4-vector."""
    return ti.Vector([0.5 * (xs[b0] + xs[b0 + n - 1]), 0.5 * (xs[b0 + n - 1] - xs[b0]),
                      0.5 * (ys[a0] + ys[a0 + n - 1]), 0.5 * (ys[a0 + n - 1] - ys[a0])], ti.f64)


@ti.func
def _plane_clear(plane: ti.template(), pi: ti.i32, pj: ti.i32, a0: ti.i32, b0: ti.i32, n: ti.i32, xs: ti.template(),
                 ys: ti.template(), px: ti.f64, py: ti.f64, pz: ti.f64, gx: ti.f64, gy: ti.f64, inv2r: ti.f64,
                 lift: ti.f64, eps: ti.f64) -> ti.i32:
    """1 when no pixel of the n x n tile at (a0, b0) can reach the ball, by the tile's plane and the ball's
    tangent plane (see the module docstring's "planes"): the tile's heights lie at most dev above its plane
    L (``plane[pi, pj]`` = zc, a, b, dev at the tile's centre), the ball's lower surface at least
    |x - x0|^2 / 2R above its tangent plane P at x0 = (px, py) (height pz, slopes gx, gy), raised by
    ``lift`` (the ball's rise so far); L - P is linear, so its largest value on the tile is at a corner."""
    box_ = _tile_box(xs, ys, a0, b0, n)
    xc, hx, yc, hy = box_[0], box_[1], box_[2], box_[3]
    zc = plane[pi, pj, 0]
    out = 0
    if zc > -1.0e30:
        top = (zc - (pz + gx * (xc - px) + gy * (yc - py)) + ti.abs(plane[pi, pj, 1] - gx) * hx
               + ti.abs(plane[pi, pj, 2] - gy) * hy + plane[pi, pj, 3])
        dx = ti.max(0.0, ti.abs(px - xc) - hx)
        dy = ti.max(0.0, ti.abs(py - yc) - hy)
        if top + eps < (dx * dx + dy * dy) * inv2r + lift:
            out = 1
    else:
        out = 1  # a tile with no surface pixel
    return out


@ti.func
def _ball_plane(cx: ti.f64, cy: ti.f64, best0: ti.f64, hx_: ti.f64, hy_: ti.f64, nz: ti.f64, radius: ti.f64):
    """The ball's tangent plane at x0 = centre - R n (n the hint (hx_, hy_, nz)) when the hint is a usable normal:
    (use, x0 x, x0 y, height there, slopes gx, gy, rounding margin) as a float64 7-vector, use 0 (the rest 0)
    otherwise."""
    out = ti.Vector([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], ti.f64)
    if nz >= MIN_HINT_NZ:
        pz = best0 - radius * nz
        gx = -hx_ / nz
        gy = -hy_ / nz
        out = ti.Vector([1.0, cx - radius * hx_, cy - radius * hy_, pz, gx, gy,
                         1.0e-9 * (1.0 + ti.abs(pz) + (ti.abs(gx) + ti.abs(gy)) * radius)], ti.f64)
    return out


@ti.func
def _drop_one(cx: ti.f64, cy: ti.f64, best0: ti.f64, hx_: ti.f64, hy_: ti.f64, nz: ti.f64, zt: ti.template(),
              zt16: ti.template(), h: ti.i32, w: ti.i32, block_max: ti.template(), quarter_max: ti.template(),
              super_max: ti.template(), qplane: ti.template(), bplane: ti.template(), splane: ti.template(),
              block: ti.i32, x0: ti.f64, y0: ti.f64, res: ti.f64, radius: ti.f64, xs: ti.template(),
              ys: ti.template(), lanes: ti.template()):
    """One ball centred at (cx, cy, best0), hint normal (hx_, hy_, nz): (best, row, col) as a float64
    3-vector, best the drop height when higher than best0 (row, col the touched pixel), else best0 and -1."""
    bh = block_max.shape[0]
    bw = block_max.shape[1]
    k = ti.cast(radius * res, ti.i32) + 1
    half = block // 2
    sup = SUPER * block
    r2 = radius * radius
    inv2r = 0.5 / radius
    best = best0
    bi = -1
    bj = -1
    pl = _ball_plane(cx, cy, best0, hx_, hy_, nz, radius)
    use = ti.cast(pl[0], ti.i32)
    px, py, pz, gx, gy, eps = pl[1], pl[2], pl[3], pl[4], pl[5], pl[6]
    ci = ti.cast(ti.round((cy - y0) * res - 0.5), ti.i32)
    cj = ti.cast(ti.round((cx - x0) * res - 0.5), ti.i32)
    a0 = ti.max(0, ci - k) // block
    a1 = ti.min(h - 1, ci + k) // block
    b0 = ti.max(0, cj - k) // block
    b1 = ti.min(w - 1, cj + k) // block
    for sa in range(a0 // SUPER, a1 // SUPER + 1):
        for sb in range(b0 // SUPER, b1 // SUPER + 1):
            go_s = _may_reach(sa * sup, sb * sup, sup, super_max[sa, sb], cx, cy, best, xs, ys, r2)
            if go_s != 0 and use != 0:
                if _plane_clear(splane, sa, sb, sa * sup, sb * sup, sup, xs, ys, px, py, pz, gx, gy, inv2r,
                                best - best0, eps):
                    go_s = 0
            if go_s != 0:
                for ba in range(ti.max(a0, sa * SUPER), ti.min(ti.min(a1, sa * SUPER + SUPER - 1), bh - 1) + 1):
                    for bb in range(ti.max(b0, sb * SUPER), ti.min(ti.min(b1, sb * SUPER + SUPER - 1), bw - 1) + 1):
                        go_b = _may_reach(ba * block, bb * block, block, block_max[ba, bb], cx, cy, best, xs, ys,
                                          r2)
                        if go_b != 0 and use != 0:
                            if _plane_clear(bplane, ba, bb, ba * block, bb * block, block, xs, ys, px, py, pz,
                                            gx, gy, inv2r, best - best0, eps):
                                go_b = 0
                        if go_b != 0:
                            # the block's four B/2 x B/2 quarters, each tested on its own maximum
                            for q in range(4):
                                _quarter(ba * 2 + q // 2, bb * 2 + q % 2, zt, zt16, h, w, quarter_max, qplane, half,
                                         cx, cy, r2, xs, ys, pl, inv2r, best0, best, bi, bj, lanes)
    return ti.Vector([best, ti.cast(bi, ti.f64), ti.cast(bj, ti.f64)], ti.f64)


@ti.func
def _quarter(qa: ti.i32, qb: ti.i32, zt: ti.template(), zt16: ti.template(), h: ti.i32, w: ti.i32,
             quarter_max: ti.template(), qplane: ti.template(), half: ti.i32, cx: ti.f64, cy: ti.f64, r2: ti.f64,
             xs: ti.template(), ys: ti.template(), pl, inv2r: ti.f64, best0: ti.f64, best: ti.template(),
             bi: ti.template(), bj: ti.template(), lanes: ti.template()):
    """Quarter (qa, qb) against the ball at (cx, cy) started at best0 (tangent plane ``pl``, ``_ball_plane``):
    its maximum, its plane, with ``lanes`` its tile in SIMD lanes, then its pixels in row-major order, raising
    (best, bi, bj) as ``_pixel`` does."""
    a0_ = qa * half
    b0_ = qb * half
    go = 0
    if a0_ < h and b0_ < w and _may_reach(a0_, b0_, half, quarter_max[qa, qb], cx, cy, best, xs, ys, r2):
        go = 1
        if pl[0] != 0.0:
            if _plane_clear(qplane, qa, qb, a0_, b0_, half, xs, ys, pl[1], pl[2], pl[3], pl[4], pl[5], inv2r,
                            best - best0, pl[6]):
                go = 0
    if ti.static(lanes):
        if go != 0:
            go = _tile_may_reach(zt16[qa, qb], xs, ys, a0_, b0_, cx, cy, r2, best)
    if go != 0:  # the quarter's pixels in row-major order, from its tile
        for ta in range(half):
            a = a0_ + ta
            if a < h:
                py_ = ys[a]
                dy2 = (py_ - cy) * (py_ - cy)
                for tb in range(half):
                    b = b0_ + tb
                    if b < w:
                        _pixel(zt[qa, qb, ta * half + tb], xs, a, b, cx, cy, dy2, r2, best, bi, bj)


@ti.func
def _box_may_reach(a0: ti.i32, b0: ti.i32, n: ti.i32, zmax: ti.f32, box, top: ti.f64, xs: ti.template(),
                   ys: ti.template(), r2: ti.f64) -> ti.i32:
    """``_may_reach`` for every ball whose centre lies in box = (x lo, x hi, y lo, y hi) and starts at or above
    top: 0 only when the tile's ``_may_reach`` is 0 for each of them (the box's distance to the tile is at most
    each centre's, the same float operations on the same pixel centres)."""
    dy = ti.max(0.0, ti.max(ys[a0] - box[3], box[2] - ys[a0 + n - 1]))
    dx = ti.max(0.0, ti.max(xs[b0] - box[1], box[0] - xs[b0 + n - 1]))
    d2 = dx * dx + dy * dy
    z = ti.cast(zmax, ti.f64)
    out = 0
    if d2 <= r2 and z > -1.0e30:
        if may_exceed(z, r2 - d2, top):
            out = 1
    return out


@ti.func
def _box_plane_clear(plane: ti.template(), pi: ti.i32, pj: ti.i32, a0: ti.i32, b0: ti.i32, n: ti.i32,
                     xs: ti.template(), ys: ti.template(), box, gp, inv2r: ti.f64) -> ti.i32:
    """``_plane_clear`` for a group of balls at once: 1 when no pixel of the tile can reach any of them.

    gp = (use, q, gx, gy, ox, oy, eps) (``_group_plane``): every ball of the
    group lies at least |x - x0|^2 / 2R above its tangent plane for the one
    normal n the group shares, x0 = its centre - R n, and every such plane
    at least as high as the plane q + gx x + gy y; the x0 fill the box of the
    centres (``box``) moved by (ox, oy). So a tile whose largest height above
    that plane stays below its distance to the moved box squared over 2R is
    clear of all the balls."""
    box_ = _tile_box(xs, ys, a0, b0, n)
    xc, hx, yc, hy = box_[0], box_[1], box_[2], box_[3]
    zc = plane[pi, pj, 0]
    out = 0
    if zc > -1.0e30:
        top = (zc - (gp[1] + gp[2] * xc + gp[3] * yc) + ti.abs(plane[pi, pj, 1] - gp[2]) * hx
               + ti.abs(plane[pi, pj, 2] - gp[3]) * hy + plane[pi, pj, 3])
        dx = ti.max(0.0, ti.max((box[0] + gp[4]) - (xc + hx), (xc - hx) - (box[1] + gp[4])))
        dy = ti.max(0.0, ti.max((box[2] + gp[5]) - (yc + hy), (yc - hy) - (box[3] + gp[5])))
        if top + gp[6] < (dx * dx + dy * dy) * inv2r:
            out = 1
    else:
        out = 1  # a tile with no surface pixel
    return out


@ti.func
def _group_normal(sx: ti.f64, sy: ti.f64, sz: ti.f64):
    """The unit normal a group's plane test uses, from the sum (sx, sy, sz) of its balls' hints (or one ball's):
    (nx, ny, nz, use), use 0 when the sum is no usable normal (n_z below MIN_HINT_NZ, or none)."""
    ln_ = ti.sqrt(sx * sx + sy * sy + sz * sz)
    out = ti.Vector([0.0, 0.0, 1.0, 0.0], ti.f64)
    if ln_ > 1.0e-12:
        if sz / ln_ >= MIN_HINT_NZ:
            out = ti.Vector([sx / ln_, sy / ln_, sz / ln_, 1.0], ti.f64)
    return out


@ti.func
def _group_plane(gn, qmin: ti.f64, box, radius: ti.f64):
    """(use, q, gx, gy, ox, oy, eps) for ``_box_plane_clear`` from the group normal gn (``_group_normal``) and
    qmin = the least of start - gx cx - gy cy over its balls (centre (cx, cy), start height), box the box of
    the centres. Ball s's tangent plane for n is start_s - R n_z + g . (x - c_s + R n_xy) = (start_s - g . c_s)
    + g . x - R / n_z (g = -n_xy / n_z), so q = qmin - R / n_z; eps covers the rounding of every term."""
    out = ti.Vector([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], ti.f64)
    if gn[3] != 0.0:
        gx = -gn[0] / gn[2]
        gy = -gn[1] / gn[2]
        q = qmin - radius / gn[2]
        span = ti.abs(box[0]) + ti.abs(box[1]) + ti.abs(box[2]) + ti.abs(box[3]) + 2.0 * radius
        out = ti.Vector([1.0, q, gx, gy, -radius * gn[0], -radius * gn[1],
                         1.0e-8 * (1.0 + ti.abs(q) + ti.abs(qmin) + (ti.abs(gx) + ti.abs(gy)) * span)], ti.f64)
    return out


@ti.func
def _not_finite(b) -> ti.i32:
    """1 when a ball's centre or start height (b[0], b[1], b[2]) is NaN or beyond 1e300 in size."""
    out = 0
    if not (ti.abs(b[0]) < 1.0e300 and ti.abs(b[1]) < 1.0e300 and ti.abs(b[2]) < 1.0e300):
        out = 1
    return out


@ti.func
def _box_pixels_clear(zt: ti.template(), qa: ti.i32, qb: ti.i32, a0: ti.i32, b0: ti.i32, half: ti.i32, h: ti.i32,
                      w: ti.i32, xs: ti.template(), ys: ti.template(), box, gp, inv2r: ti.f64) -> ti.i32:
    """1 when every surface pixel of quarter (qa, qb) lies below the group's bound, the plane
    q + gx x + gy y (``_box_plane_clear``) plus its distance to the moved box of centres squared over 2R, by
    more than the rounding margin: no ball of the group can reach it."""
    out = 1
    for ta in range(half):
        a = a0 + ta
        if a < h:
            py = ys[a]
            dy = ti.max(0.0, ti.max((box[2] + gp[5]) - py, py - (box[3] + gp[5])))
            for tb in range(half):
                b = b0 + tb
                if b < w:
                    zp = ti.cast(zt[qa, qb, ta * half + tb], ti.f64)
                    if zp > -1.0e30:
                        px = xs[b]
                        dx = ti.max(0.0, ti.max((box[0] + gp[4]) - px, px - (box[1] + gp[4])))
                        if not (zp + gp[6] < gp[1] + gp[2] * px + gp[3] * py + (dx * dx + dy * dy) * inv2r):
                            out = 0
    return out


@ti.func
def _candidates(box, top: ti.f64, gp, lst: ti.template(), zt: ti.template(), h: ti.i32, w: ti.i32,
                block_max: ti.template(), quarter_max: ti.template(), super_max: ti.template(), qplane: ti.template(),
                bplane: ti.template(), splane: ti.template(), block: ti.i32, x0: ti.f64, y0: ti.f64, res: ti.f64,
                radius: ti.f64, xs: ti.template(), ys: ti.template(), pixels: ti.template()) -> ti.i32:
    """The quarters that may lift some ball of a group (centres in ``box``, starts at or above ``top``, the
    group's plane ``gp``): walked as ``_drop_one`` walks a ball's tiles, by super blocks, blocks and quarters,
    with the group's tests (``_box_may_reach``, ``_box_plane_clear``), which drop a tile only where every
    ball's own tests would; with ``pixels`` (balls that mostly stay clear) a quarter also goes when each of its
    pixels is clear of the group's bound (``_box_pixels_clear``). lst[k] = qa * QW + qb for the first CAP of
    them; returns how many there are."""
    bh = block_max.shape[0]
    bw = block_max.shape[1]
    qw = quarter_max.shape[1]
    k = ti.cast(radius * res, ti.i32) + 1
    half = block // 2
    sup = SUPER * block
    r2 = radius * radius
    inv2r = 0.5 / radius
    use = gp[0] != 0.0
    # each ball's pixel range (``_drop_one``) lies in the box's, its rows and columns rounded the same way
    a0 = ti.max(0, ti.cast(ti.round((box[2] - y0) * res - 0.5), ti.i32) - k) // block
    a1 = ti.min(h - 1, ti.cast(ti.round((box[3] - y0) * res - 0.5), ti.i32) + k) // block
    b0 = ti.max(0, ti.cast(ti.round((box[0] - x0) * res - 0.5), ti.i32) - k) // block
    b1 = ti.min(w - 1, ti.cast(ti.round((box[1] - x0) * res - 0.5), ti.i32) + k) // block
    cnt = 0
    for sa in range(a0 // SUPER, a1 // SUPER + 1):
        for sb in range(b0 // SUPER, b1 // SUPER + 1):
            go_s = _box_may_reach(sa * sup, sb * sup, sup, super_max[sa, sb], box, top, xs, ys, r2)
            if go_s != 0 and use:
                if _box_plane_clear(splane, sa, sb, sa * sup, sb * sup, sup, xs, ys, box, gp, inv2r):
                    go_s = 0
            if go_s != 0:
                for ba in range(ti.max(a0, sa * SUPER), ti.min(ti.min(a1, sa * SUPER + SUPER - 1), bh - 1) + 1):
                    for bb in range(ti.max(b0, sb * SUPER), ti.min(ti.min(b1, sb * SUPER + SUPER - 1), bw - 1) + 1):
                        go_b = _box_may_reach(ba * block, bb * block, block, block_max[ba, bb], box, top, xs, ys,
                                              r2)
                        if go_b != 0 and use:
                            if _box_plane_clear(bplane, ba, bb, ba * block, bb * block, block, xs, ys, box, gp,
                                                inv2r):
                                go_b = 0
                        if go_b != 0:
                            for q in range(4):
                                qa = ba * 2 + q // 2
                                qb = bb * 2 + q % 2
                                a0_ = qa * half
                                b0_ = qb * half
                                if (a0_ < h and b0_ < w
                                        and _box_may_reach(a0_, b0_, half, quarter_max[qa, qb], box, top, xs, ys,
                                                           r2)):
                                    keep = 1
                                    if use:
                                        if _box_plane_clear(qplane, qa, qb, a0_, b0_, half, xs, ys, box, gp, inv2r):
                                            keep = 0
                                        if ti.static(pixels):
                                            if keep != 0:
                                                if _box_pixels_clear(zt, qa, qb, a0_, b0_, half, h, w, xs, ys, box,
                                                                     gp, inv2r):
                                                    keep = 0
                                    if keep != 0:
                                        if cnt < CAP:
                                            lst[cnt] = qa * qw + qb
                                        cnt += 1
    return cnt


@ti.func
def _drop_listed(cx: ti.f64, cy: ti.f64, best0: ti.f64, hx_: ti.f64, hy_: ti.f64, nz: ti.f64, lst: ti.template(),
                 cnt: ti.i32, zt: ti.template(), zt16: ti.template(), h: ti.i32, w: ti.i32, quarter_max: ti.template(),
                 qplane: ti.template(), block: ti.i32, radius: ti.f64, xs: ti.template(), ys: ti.template(),
                 lanes: ti.template()):
    """``_drop_one`` over the quarters of a candidate list alone (``_candidates``, cnt <= CAP): the same
    (best, row, col), since no pixel outside them can lift the ball (ties go to the first pixel in row-major
    order whatever the order the quarters come in)."""
    qw = quarter_max.shape[1]
    half = block // 2
    r2 = radius * radius
    inv2r = 0.5 / radius
    best = best0
    bi = -1
    bj = -1
    pl = _ball_plane(cx, cy, best0, hx_, hy_, nz, radius)
    for c in range(cnt):
        _quarter(lst[c] // qw, lst[c] % qw, zt, zt16, h, w, quarter_max, qplane, half, cx, cy, r2, xs, ys, pl,
                 inv2r, best0, best, bi, bj, lanes)
    return ti.Vector([best, ti.cast(bi, ti.f64), ti.cast(bj, ti.f64)], ti.f64)


#: a group's bounds before its first ball (``_group_add``)
GROUP_EMPTY = (1.0e300, -1.0e300, 1.0e300, -1.0e300, 1.0e300, 1.0e300, 0.0)


@ti.func
def _group_add(acc, b, gn):
    """A group's bounds with one more ball b = (cx, cy, start, ...): acc = (x lo, x hi, y lo, y hi, the lowest
    start, the least start - g . c when the group normal gn (``_group_normal``) is usable, 1 when some ball is
    not finite) as a float64 7-vector, ``GROUP_EMPTY`` to begin; g = -n_xy / n_z."""
    q = acc[5]
    if gn[3] != 0.0:
        q = ti.min(q, b[2] - (-gn[0] / gn[2]) * b[0] - (-gn[1] / gn[2]) * b[1])
    return ti.Vector([ti.min(acc[0], b[0]), ti.max(acc[1], b[0]), ti.min(acc[2], b[1]), ti.max(acc[3], b[1]),
                      ti.min(acc[4], b[2]), q, ti.max(acc[6], ti.cast(_not_finite(b), ti.f64))], ti.f64)


@ti.func
def _group_candidates(acc, gn, lst: ti.template(), zt: ti.template(), h: ti.i32, w: ti.i32, block_max: ti.template(),
                      quarter_max: ti.template(), super_max: ti.template(), qplane: ti.template(),
                      bplane: ti.template(), splane: ti.template(), block: ti.i32, x0: ti.f64, y0: ti.f64,
                      res: ti.f64, radius: ti.f64, xs: ti.template(), ys: ti.template(),
                      pixels: ti.template()) -> ti.i32:
    """The candidate list of a group from its bounds acc (``_group_add``) and normal gn: its count, the
    quarters in ``lst`` (``_candidates``); CAP + 1 when some ball is not finite (each ball then walks all
    tiles, as alone)."""
    box = ti.Vector([acc[0], acc[1], acc[2], acc[3]], ti.f64)
    gp = _group_plane(gn, acc[5], box, radius)
    cnt = CAP + 1
    if acc[6] == 0.0:
        cnt = _candidates(box, acc[4], gp, lst, zt, h, w, block_max, quarter_max, super_max, qplane, bplane,
                          splane, block, x0, y0, res, radius, xs, ys, pixels)
    return cnt


@ti.func
def _drop_any(b, lst: ti.template(), cnt: ti.i32, zt: ti.template(), zt16: ti.template(), h: ti.i32, w: ti.i32,
              block_max: ti.template(), quarter_max: ti.template(), super_max: ti.template(), qplane: ti.template(),
              bplane: ti.template(), splane: ti.template(), block: ti.i32, x0: ti.f64, y0: ti.f64, res: ti.f64,
              radius: ti.f64, xs: ti.template(), ys: ti.template(), lanes: ti.template()):
    """Ball b = (cx, cy, start, hint x, y, z, ...) dropped over its group's candidate list (``_drop_listed``,
    cnt <= CAP), or over all tiles (``_drop_one``) when the group has none: (best, row, col)."""
    v = ti.Vector([0.0, -1.0, -1.0], ti.f64)
    if cnt <= CAP:
        v = _drop_listed(b[0], b[1], b[2], b[3], b[4], b[5], lst, cnt, zt, zt16, h, w, quarter_max, qplane, block,
                         radius, xs, ys, lanes)
    else:
        v = _drop_one(b[0], b[1], b[2], b[3], b[4], b[5], zt, zt16, h, w, block_max, quarter_max, super_max, qplane,
                      bplane, splane, block, x0, y0, res, radius, xs, ys, lanes)
    return v


@ti.func
def _drop(xyz: ti.template(), hint: ti.template(), zt: ti.template(), zt16: ti.template(), h: ti.i32, w: ti.i32,
          block_max: ti.template(), quarter_max: ti.template(), super_max: ti.template(), qplane: ti.template(),
          bplane: ti.template(), splane: ti.template(), block: ti.i32, x0: ti.f64, y0: ti.f64, res: ti.f64,
          radius: ti.f64, z_out: ti.template(), pixel_out: ti.template(), xs: ti.template(), ys: ti.template(),
          lanes: ti.template()):
    """The body of ``drop``: with ``lanes``, each quarter's tile (block 8: 4 x 4, one
    16-vector of ``zt16``) is tested in lanes before its pixels are."""
    fill_centres(xs, ys, x0, y0, res)
    nball = xyz.shape[0]
    for g in range((nball + DROP_GROUP - 1) // DROP_GROUP):  # consecutive balls (a path's neighbours) a group
        i0 = g * DROP_GROUP
        i1 = ti.min(nball, i0 + DROP_GROUP)
        sx = ti.f64(0.0)
        sy = ti.f64(0.0)
        sz = ti.f64(0.0)
        for i in range(i0, i1):
            sx += hint[i, 0]
            sy += hint[i, 1]
            sz += hint[i, 2]
        gn = _group_normal(sx, sy, sz)
        acc = ti.Vector(GROUP_EMPTY, ti.f64)
        for i in range(i0, i1):
            acc = _group_add(acc, ti.Vector([xyz[i, 0], xyz[i, 1], xyz[i, 2]], ti.f64), gn)
        lst = ti.Vector([0] * CAP, ti.i32)
        cnt = _group_candidates(acc, gn, lst, zt, h, w, block_max, quarter_max, super_max, qplane, bplane, splane,
                                block, x0, y0, res, radius, xs, ys, False)
        for i in range(i0, i1):
            b = ti.Vector([xyz[i, 0], xyz[i, 1], xyz[i, 2], hint[i, 0], hint[i, 1], hint[i, 2]], ti.f64)
            v = _drop_any(b, lst, cnt, zt, zt16, h, w, block_max, quarter_max, super_max, qplane, bplane, splane, block, x0, y0, res, radius, xs, ys, lanes)
            z_out[i] = v[0]
            pixel_out[i, 0] = ti.cast(v[1], ti.i32)
            pixel_out[i, 1] = ti.cast(v[2], ti.i32)


@ti.func
def _chord_ball(a: ti.template(), d: ti.template(), na: ti.template(), nb: ti.template(), m: ti.i32, s: ti.i32,
                n: ti.i32, tol: ti.f64, radius: ti.f64):
    """Sample s of move m's n (``chord_drop``): (cx, cy, start, hint x, y, z, cz, t) as a float64 8-vector, the
    ball as tpath.gouge.lift_gouges places it (centre = (c - R up) + R up, raised by tol) and its hint the
    normal interpolated between the move's ends."""
    t = ti.cast(s + 1, ti.f64) / (ti.cast(n, ti.f64) + 1.0)
    cx = a[m, 0] + t * d[m, 0]
    cy = a[m, 1] + t * d[m, 1]
    cz = a[m, 2] + t * d[m, 2]
    start = ((cz - radius) + radius * 1.0) + tol
    hx_ = na[m, 0] + t * (nb[m, 0] - na[m, 0])
    hy_ = na[m, 1] + t * (nb[m, 1] - na[m, 1])
    hz_ = na[m, 2] + t * (nb[m, 2] - na[m, 2])
    ln_ = ti.sqrt(hx_ * hx_ + hy_ * hy_ + hz_ * hz_)
    if ln_ > 1.0e-6:
        hx_ /= ln_
        hy_ /= ln_
        hz_ /= ln_
    else:
        hx_ = 0.0
        hy_ = 0.0
        hz_ = 1.0
    return ti.Vector([cx, cy, start, hx_, hy_, hz_, cz, t], ti.f64)


@ti.func
def _chords(a: ti.template(), d: ti.template(), na: ti.template(), nb: ti.template(), nsamp: ti.template(),
            tol: ti.f64, zt: ti.template(), zt16: ti.template(), h: ti.i32, w: ti.i32, block_max: ti.template(),
            quarter_max: ti.template(), super_max: ti.template(), qplane: ti.template(), bplane: ti.template(),
            splane: ti.template(), block: ti.i32, x0: ti.f64, y0: ti.f64, res: ti.f64, radius: ti.f64,
            out: ti.template(), pixel_out: ti.template(), xs: ti.template(), ys: ti.template(), lanes: ti.template()):
    """The body of ``chord_drop``."""
    fill_centres(xs, ys, x0, y0, res)
    for m in range(a.shape[0]):
        n = ti.cast(nsamp[m], ti.i32)
        deepest = ti.f64(-1.0)
        t_best = ti.f64(0.0)
        z_best = ti.f64(0.0)
        pi = -1
        pj = -1
        lst = ti.Vector([0] * CAP, ti.i32)
        for c0 in range((n + CHUNK - 1) // CHUNK):  # CHUNK samples at a time share one candidate list
            s0 = c0 * CHUNK
            s1 = ti.min(n, s0 + CHUNK)
            mid = _chord_ball(a, d, na, nb, m, (s0 + s1) // 2, n, tol, radius)
            gn = _group_normal(mid[3], mid[4], mid[5])  # the middle sample's hint
            acc = ti.Vector(GROUP_EMPTY, ti.f64)
            for s in range(s0, s1):
                acc = _group_add(acc, _chord_ball(a, d, na, nb, m, s, n, tol, radius), gn)
            cnt = _group_candidates(acc, gn, lst, zt, h, w, block_max, quarter_max, super_max, qplane, bplane,
                                    splane, block, x0, y0, res, radius, xs, ys, True)
            s_end = s1
            if cnt == 0:
                s_end = s0  # no quarter left: no sample of the group is lifted
            for s in range(s0, s_end):
                b = _chord_ball(a, d, na, nb, m, s, n, tol, radius)
                cx = b[0]
                cy = b[1]
                v = _drop_any(b, lst, cnt, zt, zt16, h, w, block_max, quarter_max, super_max, qplane, bplane, splane, block, x0, y0, res, radius, xs, ys, lanes)
                if v[1] >= 0.0:
                    # the lifted ball's contact and normal exactly as lift_gouges makes them, and its depth
                    bi = ti.cast(v[1], ti.i32)
                    bj = ti.cast(v[2], ti.i32)
                    ex = (cx - xs[bj]) / radius
                    ey = (cy - ys[bi]) / radius
                    ez = (v[0] - ti.cast(zt[bi // (block // 2), bj // (block // 2), (bi % (block // 2)) * (block // 2)
                                            + bj % (block // 2)], ti.f64)) / radius
                    nrm = ti.sqrt(ex * ex + ey * ey + ez * ez)
                    ez /= nrm
                    ccz = v[0] - radius * ez
                    dep = (ccz + radius * ez) - b[6]
                    if dep > deepest:
                        deepest = dep
                        t_best = b[7]
                        z_best = v[0]
                        pi = bi
                        pj = bj
        out[m, 0] = deepest
        out[m, 1] = t_best
        out[m, 2] = z_best
        pixel_out[m, 0] = pi
        pixel_out[m, 1] = pj


@ti.kernel
def drop(
    xyz: ti.types.ndarray(dtype=ti.f64, ndim=2),
    hint: ti.types.ndarray(dtype=ti.f64, ndim=2),
    zt: ti.types.ndarray(dtype=ti.f32, ndim=3),
    zt16: ti.types.ndarray(dtype=F16, ndim=2),
    h: ti.i32,
    w: ti.i32,
    block_max: ti.types.ndarray(dtype=ti.f32, ndim=2),
    quarter_max: ti.types.ndarray(dtype=ti.f32, ndim=2),
    super_max: ti.types.ndarray(dtype=ti.f32, ndim=2),
    qplane: ti.types.ndarray(dtype=ti.f64, ndim=3),
    bplane: ti.types.ndarray(dtype=ti.f64, ndim=3),
    splane: ti.types.ndarray(dtype=ti.f64, ndim=3),
    block: ti.i32,
    x0: ti.f64,
    y0: ti.f64,
    res: ti.f64,
    radius: ti.f64,
    z_out: ti.types.ndarray(dtype=ti.f64, ndim=1),
    pixel_out: ti.types.ndarray(dtype=ti.i32, ndim=2),
    xs: ti.types.ndarray(dtype=ti.f64, ndim=1),
    ys: ti.types.ndarray(dtype=ti.f64, ndim=1),
    lanes: ti.template(),
):
    """z_out[i] = max(xyz[i, 2], drop height); pixel_out[i] = touched (row, col) when higher, else -1.

    hint : (N, 3) each ball's hint normal (see "Planes" above); zt : the
    (H, W) Z-map in quarter tiles, as ``drop_grid`` writes it, and zt16 the
    same buffer as (QH, QW) 16-vectors; xs, ys : float64 scratch as long as
    the super blocks reach, filled here with the pixel centres (mm) of every
    column and row (``ball.fill_centres``). With ``lanes`` (block 8, the
    buffer 64-byte aligned, the CPU) each quarter's tile is tested in SIMD
    lanes before its pixels, inside ``tpath.runtime.kernel_settings(lanes=True)``;
    without, one pixel at a time, inside ``kernel_settings()``: the same
    results, bit for bit. ``tpath.gouge.launch_drop`` makes the choice.
    """
    _drop(xyz, hint, zt, zt16, h, w, block_max, quarter_max, super_max, qplane, bplane, splane, block, x0, y0, res, radius, z_out, pixel_out, xs, ys, lanes)


@ti.kernel
def drop_grid(
    z: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    fill: ti.f32,
    q: ti.i32,
    z_out: ti.types.ndarray(dtype=ti.f32, ndim=3),
    quarter_max: ti.types.ndarray(dtype=ti.f32, ndim=2),
    block_max: ti.types.ndarray(dtype=ti.f32, ndim=2),
):
    """z_out = z on the mask, ``fill`` elsewhere, in quarter tiles; the maxima of its q x q quarters and
    2q x 2q blocks.

    z, mask : (H, W); z_out : (QH, QW, q q), quarter (qi, qj)'s pixels in
    row-major order (the drop-cutter reads a quarter from one stretch of
    memory: 64 bytes for q = 4), entries past the image ``fill``;
    quarter_max : (QH, QW) = (2 ceil(H/2q), 2 ceil(W/2q)); block_max :
    (ceil(H/2q), ceil(W/2q)); pixels past the image count as ``fill``. One
    pass over the image, quarter rows in parallel.
    """
    h = z.shape[0]
    w = z.shape[1]
    nqj = quarter_max.shape[1]
    for qi in range(quarter_max.shape[0]):  # quarter rows in parallel
        for qj in range(nqj):
            m = fill
            for a in range(q):
                i = qi * q + a
                for b in range(q):
                    j = qj * q + b
                    v = fill
                    if i < h and j < w:
                        if mask[i, j] != 0:
                            v = z[i, j]
                    z_out[qi, qj, a * q + b] = v
                    m = ti.max(m, v)
            quarter_max[qi, qj] = m
    for bi in range(block_max.shape[0]):
        for bj in range(block_max.shape[1]):
            block_max[bi, bj] = ti.max(
                ti.max(quarter_max[2 * bi, 2 * bj], quarter_max[2 * bi, 2 * bj + 1]),
                ti.max(quarter_max[2 * bi + 1, 2 * bj], quarter_max[2 * bi + 1, 2 * bj + 1]),
            )


@ti.kernel
def tile_planes(
    z: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    t: ti.i32,
    res: ti.f64,
    out: ti.types.ndarray(dtype=ti.f64, ndim=3),
):
    """Each t x t tile's plane for the drop-cutter's plane test: out[ti, tj] = (zc, a, b, dev).

    A tile whose t^2 pixels are all on the mask (and inside the image) gets
    its least-squares plane L = zc + a (x - xc) + b (y - yc) about the
    centre (xc, yc) of its pixel centres (mm, mm/mm) and dev = the largest
    z - L on it plus 1e-12 (1 + |zc|) mm; a tile with some surface pixels
    the constant plane at its highest height (a = b = dev = 0); a tile with
    none zc = -3e38. So every surface pixel of a tile lies at most dev above
    its plane. z, mask : (H, W); out : (ceil(H/t), ceil(W/t), 4) float64.
    """
    h = z.shape[0]
    w = z.shape[1]
    half = 0.5 * ti.cast(t - 1, ti.f64)
    s2 = ti.f64(0.0)
    for k in range(t):
        s2 += (ti.cast(k, ti.f64) - half) * (ti.cast(k, ti.f64) - half)
    for p, q in ti.ndrange(out.shape[0], out.shape[1]):
        n = 0
        s = ti.f64(0.0)
        su = ti.f64(0.0)
        sv = ti.f64(0.0)
        top = ti.f64(-3.0e38)
        for a in range(t):
            i = p * t + a
            for b in range(t):
                j = q * t + b
                if i < h and j < w:
                    if mask[i, j] != 0:
                        zz = ti.cast(z[i, j], ti.f64)
                        n += 1
                        s += zz
                        su += zz * (ti.cast(b, ti.f64) - half)
                        sv += zz * (ti.cast(a, ti.f64) - half)
                        top = ti.max(top, zz)
        zc = ti.f64(-3.0e38)
        ga = ti.f64(0.0)
        gb = ti.f64(0.0)
        dev = ti.f64(0.0)
        if n == t * t:
            zc = s / ti.cast(n, ti.f64)
            ga = su / (ti.cast(t, ti.f64) * s2) * res
            gb = sv / (ti.cast(t, ti.f64) * s2) * res
            dev = -3.0e38
            for a in range(t):
                for b in range(t):
                    zz = ti.cast(z[p * t + a, q * t + b], ti.f64)
                    lin = zc + ga * (ti.cast(b, ti.f64) - half) / res + gb * (ti.cast(a, ti.f64) - half) / res
                    dev = ti.max(dev, zz - lin)
            dev += 1.0e-12 * (1.0 + ti.abs(zc))
        elif n > 0:
            zc = top
        out[p, q, 0] = zc
        out[p, q, 1] = ga
        out[p, q, 2] = gb
        out[p, q, 3] = dev


@ti.kernel
def chord_drop(
    a: ti.types.ndarray(dtype=ti.f64, ndim=2),
    d: ti.types.ndarray(dtype=ti.f64, ndim=2),
    na: ti.types.ndarray(dtype=ti.f64, ndim=2),
    nb: ti.types.ndarray(dtype=ti.f64, ndim=2),
    nsamp: ti.types.ndarray(dtype=ti.i64, ndim=1),
    tol: ti.f64,
    zt: ti.types.ndarray(dtype=ti.f32, ndim=3),
    zt16: ti.types.ndarray(dtype=F16, ndim=2),
    h: ti.i32,
    w: ti.i32,
    block_max: ti.types.ndarray(dtype=ti.f32, ndim=2),
    quarter_max: ti.types.ndarray(dtype=ti.f32, ndim=2),
    super_max: ti.types.ndarray(dtype=ti.f32, ndim=2),
    qplane: ti.types.ndarray(dtype=ti.f64, ndim=3),
    bplane: ti.types.ndarray(dtype=ti.f64, ndim=3),
    splane: ti.types.ndarray(dtype=ti.f64, ndim=3),
    block: ti.i32,
    x0: ti.f64,
    y0: ti.f64,
    res: ti.f64,
    radius: ti.f64,
    out: ti.types.ndarray(dtype=ti.f64, ndim=2),
    pixel_out: ti.types.ndarray(dtype=ti.i32, ndim=2),
    xs: ti.types.ndarray(dtype=ti.f64, ndim=1),
    ys: ti.types.ndarray(dtype=ti.f64, ndim=1),
    lanes: ti.template(),
):
    """The deepest drop along each of M moves (``tpath.chords.chord_gouges``), one thread per move.

    a, d : (M, 3) float64 mm, each move's start centre and its vector to its end; na, nb : (M, 3) the
    normals at its ends (the samples' hints, interpolated); nsamp : (M,) int64 samples strictly inside
    the move, at t = (s + 1) / (nsamp + 1). Each sample's ball is dropped as ``drop`` drops it (raised
    by tol first); out[m] = (depth, t, centre z) of the deepest lifted sample (depth as lift_gouges'
    contact and normal give it, -1 when no sample is lifted), pixel_out[m] its touched pixel (-1 none).
    ``lanes`` as ``drop``'s (``tpath.gouge.launch_drop`` chooses).
    """
    _chords(a, d, na, nb, nsamp, tol, zt, zt16, h, w, block_max, quarter_max, super_max, qplane, bplane, splane,
            block, x0, y0, res, radius, out, pixel_out, xs, ys, lanes)


@ti.func
def _tangent(z: ti.template(), gx: ti.template(), gy: ti.template(), mask: ti.template(), tol: ti.f64,
             zt: ti.template(), zt16: ti.template(), h: ti.i32, w: ti.i32, block_max: ti.template(),
             quarter_max: ti.template(), super_max: ti.template(), qplane: ti.template(), bplane: ti.template(),
             splane: ti.template(), block: ti.i32, x0: ti.f64, y0: ti.f64, res: ti.f64, radius: ti.f64,
             out: ti.template(), xs: ti.template(), ys: ti.template(), lanes: ti.template()):
    """The body of ``tangent_touch``: a thread per GROUP x GROUP pixels, whose balls share one candidate list."""
    fill_centres(xs, ys, x0, y0, res)
    for gi, gj in ti.ndrange((h + GROUP - 1) // GROUP, (w + GROUP - 1) // GROUP):
        sx = ti.f64(0.0)
        sy = ti.f64(0.0)
        sz = ti.f64(0.0)
        nb = 0
        for t in range(GROUP * GROUP):
            i = gi * GROUP + t // GROUP
            j = gj * GROUP + t % GROUP
            if i < h and j < w:
                if mask[i, j] != 0:
                    b = _tangent_ball(z, gx, gy, i, j, tol, radius, xs, ys)
                    sx += b[3]
                    sy += b[4]
                    sz += b[5]
                    nb += 1
        lst = ti.Vector([0] * CAP, ti.i32)
        cnt = 0
        if nb > 0:
            gn = _group_normal(sx, sy, sz)
            acc = ti.Vector(GROUP_EMPTY, ti.f64)
            for t in range(GROUP * GROUP):
                i = gi * GROUP + t // GROUP
                j = gj * GROUP + t % GROUP
                if i < h and j < w:
                    if mask[i, j] != 0:
                        acc = _group_add(acc, _tangent_ball(z, gx, gy, i, j, tol, radius, xs, ys), gn)
            cnt = _group_candidates(acc, gn, lst, zt, h, w, block_max, quarter_max, super_max, qplane, bplane,
                                    splane, block, x0, y0, res, radius, xs, ys, True)
        for t in range(GROUP * GROUP):
            i = gi * GROUP + t // GROUP
            j = gj * GROUP + t % GROUP
            if i < h and j < w:
                hit = 0
                if mask[i, j] != 0:
                    if cnt == 0:
                        hit = 1  # no quarter can lift any ball of the group
                    else:
                        b = _tangent_ball(z, gx, gy, i, j, tol, radius, xs, ys)
                        v = _drop_any(b, lst, cnt, zt, zt16, h, w, block_max, quarter_max, super_max, qplane, bplane, splane, block, x0, y0, res, radius, xs, ys, lanes)
                        if v[1] < 0.0:
                            hit = 1
                out[i, j] = ti.cast(hit, ti.u8)


@ti.func
def _tangent_ball(z: ti.template(), gx: ti.template(), gy: ti.template(), i: ti.i32, j: ti.i32, tol: ti.f64,
                  radius: ti.f64, xs: ti.template(), ys: ti.template()):
    """The ball tangent at pixel (i, j) (``tangent_touch``): (cx, cy, start, nx, ny, nz) as a float64 6-vector,
    placed as tpath.gouge.lift_gouges places it (centre = cc + R n, raised by tol), n from the gradient."""
    ex = -ti.cast(gx[i, j], ti.f64)
    ey = -ti.cast(gy[i, j], ti.f64)
    nrm = ti.sqrt(ex * ex + ey * ey + 1.0)
    nx = ex / nrm
    ny = ey / nrm
    nz = 1.0 / nrm
    cx = xs[j] + radius * nx
    cy = ys[i] + radius * ny
    start = (ti.cast(z[i, j], ti.f64) + radius * nz) + tol
    return ti.Vector([cx, cy, start, nx, ny, nz], ti.f64)


@ti.kernel
def tangent_touch(
    z: ti.types.ndarray(dtype=ti.f32, ndim=2),
    gx: ti.types.ndarray(dtype=ti.f32, ndim=2),
    gy: ti.types.ndarray(dtype=ti.f32, ndim=2),
    mask: ti.types.ndarray(dtype=ti.u8, ndim=2),
    tol: ti.f64,
    zt: ti.types.ndarray(dtype=ti.f32, ndim=3),
    zt16: ti.types.ndarray(dtype=F16, ndim=2),
    h: ti.i32,
    w: ti.i32,
    block_max: ti.types.ndarray(dtype=ti.f32, ndim=2),
    quarter_max: ti.types.ndarray(dtype=ti.f32, ndim=2),
    super_max: ti.types.ndarray(dtype=ti.f32, ndim=2),
    qplane: ti.types.ndarray(dtype=ti.f64, ndim=3),
    bplane: ti.types.ndarray(dtype=ti.f64, ndim=3),
    splane: ti.types.ndarray(dtype=ti.f64, ndim=3),
    block: ti.i32,
    x0: ti.f64,
    y0: ti.f64,
    res: ti.f64,
    radius: ti.f64,
    out: ti.types.ndarray(dtype=ti.u8, ndim=2),
    xs: ti.types.ndarray(dtype=ti.f64, ndim=1),
    ys: ti.types.ndarray(dtype=ti.f64, ndim=1),
    lanes: ti.template(),
):
    """out[i, j] = 1 where the ball tangent at mask pixel (i, j) touches: dropped from its tangent position
    (centre = pixel's surface point + R n, n from the gradient gx, gy) it is not raised by more than tol mm
    (``tpath.reach.touched``); 0 elsewhere. z, gx, gy, mask : (H, W), the grid arguments as ``drop``'s.
    ``lanes`` as ``drop``'s (``tpath.gouge.launch_drop`` chooses)."""
    _tangent(z, gx, gy, mask, tol, zt, zt16, h, w, block_max, quarter_max, super_max, qplane, bplane, splane, block,
             x0, y0, res, radius, out, xs, ys, lanes)
