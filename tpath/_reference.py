"""Plain numpy / Python twins of the Taichi kernels, used only by the tests.

Each section names the kernel module it mirrors; one is the
curve-by-curve form of the vectorised linking (``tpath.linking``).
"""

from __future__ import annotations

import math

import numpy as np


# -- kernels/feed.py ----------------------------------------------------------
def knot_speeds_reference(seg_len: np.ndarray, seg_acc: np.ndarray, knot_limit: np.ndarray) -> np.ndarray:
    """Twin of ``tpath.kernels.feed.knot_speeds``: forward then backward pass, (N,) float64 mm/s."""
    s = np.asarray(seg_len, dtype=np.float64)
    a = np.asarray(seg_acc, dtype=np.float64)
    u = np.array(knot_limit, dtype=np.float64)
    n = u.shape[0]
    for k in range(n - 1):
        u[k + 1] = min(u[k + 1], math.sqrt(u[k] * u[k] + 2.0 * a[k + 1] * s[k + 1]))
    for k in range(n - 2, -1, -1):
        u[k] = min(u[k], math.sqrt(u[k + 1] * u[k + 1] + 2.0 * a[k + 1] * s[k + 1]))
    return u


# -- kernels/sweep.py (tpath/verify.py) ----------------------------------------
def ball_centres_reference(center: np.ndarray, move: np.ndarray, *, max_step_mm: float) -> np.ndarray:
    """Twin of ``tpath.verify.ball_centres``: a Python loop over the moves, (M, 3) float64 mm."""
    c = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    out = []
    prev_swept = False
    for i in range(1, c.shape[0]):
        if int(move[i]) not in (0, 1):  # CUT, LINK
            prev_swept = False
            continue
        a, b = c[i - 1], c[i]
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / max_step_mm))
        for k in range(0 if not prev_swept else 1, n + 1):
            out.append(a + (k / n) * (b - a))
        prev_swept = True
    return np.array(out, dtype=np.float64).reshape(-1, 3)


def sweep_balls_reference(
    centres: np.ndarray, *, radius_mm: float, origin_mm: tuple[float, float], shape: tuple[int, int], resolution: float
) -> np.ndarray:
    """Twin of ``tpath.kernels.sweep.sweep_balls`` (brute force over every ball and pixel, small inputs).

    Returns (H, W) float32 mm, NaN where no ball reaches.
    """
    h, w = int(shape[0]), int(shape[1])
    x = origin_mm[0] + (np.arange(w, dtype=np.float64) + 0.5) / resolution
    y = origin_mm[1] + (np.arange(h, dtype=np.float64) + 0.5) / resolution
    r2 = float(radius_mm) ** 2
    out = np.full((h, w), np.inf, dtype=np.float32)
    for cx, cy, cz in np.asarray(centres, dtype=np.float64).reshape(-1, 3):
        dy2 = ((y - cy) ** 2)[:, None]
        d2 = (x - cx)[None, :] ** 2 + dy2
        inside = d2 <= r2
        v = np.where(inside, cz - np.sqrt(np.where(inside, r2 - d2, 0.0)), np.inf).astype(np.float32)
        np.minimum(out, v, out=out)
    out[~np.isfinite(out)] = np.nan
    return out


def capsule_sweep_reference(
    center: np.ndarray, move: np.ndarray, *, radius_mm: float, origin_mm: tuple[float, float],
    shape: tuple[int, int], resolution: float,
) -> np.ndarray:
    """Twin of ``tpath.kernels.sweep.sweep_capsule_bands`` (``tpath.verify.sweep``): float64 numpy.

    Every CUT or LINK move (a Python loop over them) lowers every pixel by its capsule, the
    ball swept from centre i - 1 to centre i: min of the two end balls and of the cylinder's
    lower surface where the lowest point's foot lies on the segment (the lower root of
    |X - A|^2 - ((X - A).u)^2 = R^2 on the vertical through the pixel centre); no gate.
    A segment with cos(elevation) under ``kernels.sweep.CMIN`` is its two balls. Returns (H, W)
    float32 mm, NaN where nothing reaches. Each segment is evaluated on its bounding box widened
    by R (the pixels it can reach).
    """
    cmin = 1.0e-7
    c = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    h, w = int(shape[0]), int(shape[1])
    px = (origin_mm[0] + (np.arange(w, dtype=np.float64) + 0.5) / resolution)[None, :]
    py = (origin_mm[1] + (np.arange(h, dtype=np.float64) + 0.5) / resolution)[:, None]
    r2 = float(radius_mm) ** 2
    best = np.full((h, w), np.inf)

    for i in range(1, c.shape[0]):
        if int(move[i]) not in (0, 1) or not (np.isfinite(c[i]).all() and np.isfinite(c[i - 1]).all()):
            continue
        a, b = c[i - 1], c[i]
        # the pixels of the segment's bounding box widened by R (nothing outside it is reached)
        c0 = int(np.clip(np.floor((min(a[0], b[0]) - radius_mm - origin_mm[0]) * resolution) - 1, 0, w))
        c1 = int(np.clip(np.ceil((max(a[0], b[0]) + radius_mm - origin_mm[0]) * resolution) + 1, 0, w))
        r0 = int(np.clip(np.floor((min(a[1], b[1]) - radius_mm - origin_mm[1]) * resolution) - 1, 0, h))
        r1 = int(np.clip(np.ceil((max(a[1], b[1]) + radius_mm - origin_mm[1]) * resolution) + 1, 0, h))
        if c0 >= c1 or r0 >= r1:
            continue
        x, y = px[:, c0:c1], py[r0:r1]

        def ball(p):
            q = (x - p[0]) ** 2 + (y - p[1]) ** 2
            inside = q <= r2
            return np.where(inside, p[2] - np.sqrt(np.where(inside, r2 - q, 0.0)), np.inf)

        v = np.minimum(ball(a), ball(b))
        d = b - a
        length = float(np.linalg.norm(d))
        lxy = math.hypot(d[0], d[1])
        cs = lxy / length if length > 0 else 0.0
        if cs >= cmin:
            ux, uy = d[0] / lxy, d[1] / lxy
            sn = d[2] / length
            dx, dy = x - a[0], y - a[1]
            s = dx * ux + dy * uy
            dd = dy * ux - dx * uy
            q = r2 - dd * dd
            root = np.sqrt(np.where(q >= 0, q, 0.0))
            wv = s - root * sn
            on = (q >= 0) & (wv >= 0) & (wv <= lxy)
            v = np.minimum(v, np.where(on, a[2] + sn * wv / cs - root * cs, np.inf))
        np.minimum(best[r0:r1, c0:c1], v, out=best[r0:r1, c0:c1])
    out = best.astype(np.float32)
    out[~np.isfinite(best)] = np.nan
    return out


def assess_reference(machined, design, mask, interior, gx, gy, reference=None, normal_from=-np.inf):
    """Twin of ``tpath.kernels.assess.assess_rows`` (``tpath.verify.assess``): numpy, whole-image.

    machined (H, W) float32 mm, NaN or >= ``kernels.sweep.EMPTY`` where no ball reaches; design, gx, gy
    (H, W) float32; mask, interior (H, W) bool; reference (H, W) or None (the design). Returns a dict:
    machined (NaN where not reached), scallop (float32, NaN off the reached mask pixels), normal
    (float64, -inf off the interior reached pixels whose gap exceeds normal_from), max_scallop_mm, max_scallop_vertical_mm (NaN with
    no interior reached pixel), gouge_min (0.0 with no reached pixel), uncut (interior pixels not reached).
    """
    empty = np.float32(3.0e38)
    machined = np.where(np.asarray(machined) >= empty, np.float32(np.nan), machined).astype(np.float32)
    mask = np.asarray(mask, dtype=bool)
    design = np.asarray(design, dtype=np.float32)
    reached = mask & np.isfinite(machined) & np.isfinite(design)
    scallop = np.full(machined.shape, np.nan, dtype=np.float32)
    scallop[reached] = machined[reached] - design[reached]
    gouge_min = float(scallop[reached].min()) if reached.any() else 0.0
    inner = interior & reached
    cos_all = 1.0 / np.sqrt(1.0 + np.asarray(gx).astype(np.float64) ** 2 + np.asarray(gy).astype(np.float64) ** 2)
    normal = np.where(inner & (scallop > normal_from), scallop * cos_all, -np.inf)
    if reference is not None:
        scallop[reached] = machined[reached] - np.asarray(reference, dtype=np.float32)[reached]
    if inner.any():
        cos_theta = 1.0 / np.sqrt(1.0 + gx[inner].astype(np.float64) ** 2 + gy[inner].astype(np.float64) ** 2)
        max_v = float(scallop[inner].max())
        max_n = float(np.max(scallop[inner] * cos_theta))
    else:
        max_v = max_n = float("nan")
    return dict(machined=machined, scallop=scallop, normal=normal, max_scallop_mm=max_n, max_scallop_vertical_mm=max_v,
                gouge_min=gouge_min, uncut=int(np.count_nonzero(interior & ~np.isfinite(machined))))


# --------------------------------------------------------------------------- raster (Z-map)
def rasterise_reference(vertices, faces, *, origin_mm, shape, resolution):
    """Numpy twin of kernels/raster.py: same fill rule (canonical edges, top-left), float64.

    Loops over triangles in Python (tests only).
    """
    v = np.asarray(vertices, dtype=np.float64)
    h, w = shape
    x0, y0 = origin_mm
    z = np.full((h, w), -np.inf)
    xs = x0 + (np.arange(w) + 0.5) / resolution
    ys = y0 + (np.arange(h) + 0.5) / resolution

    def edge(ia, ib, px, py):
        lo, hi = min(ia, ib), max(ia, ib)
        e = (v[hi, 0] - v[lo, 0]) * (py - v[lo, 1]) - (v[hi, 1] - v[lo, 1]) * (px - v[lo, 0])
        return -e if ia > ib else e

    def owns(e, dx, dy):
        return (e > 0) | ((e == 0) & (((dy == 0) & (dx < 0)) | (dy < 0)))

    for i0, i1, i2 in np.asarray(faces, dtype=np.int64):
        a2 = (v[i1, 0] - v[i0, 0]) * (v[i2, 1] - v[i0, 1]) - (v[i1, 1] - v[i0, 1]) * (v[i2, 0] - v[i0, 0])
        if a2 == 0:
            continue
        if a2 < 0:
            i1, i2 = i2, i1
        PX, PY = np.meshgrid(xs, ys)
        e0, e1, e2 = edge(i1, i2, PX, PY), edge(i2, i0, PX, PY), edge(i0, i1, PX, PY)
        ok = owns(e0, v[i2, 0] - v[i1, 0], v[i2, 1] - v[i1, 1])
        ok &= owns(e1, v[i0, 0] - v[i2, 0], v[i0, 1] - v[i2, 1])
        ok &= owns(e2, v[i1, 0] - v[i0, 0], v[i1, 1] - v[i0, 1])
        with np.errstate(invalid="ignore", divide="ignore"):
            zz = (e0 * v[i0, 2] + e1 * v[i1, 2] + e2 * v[i2, 2]) / (e0 + e1 + e2)
        z = np.where(ok, np.maximum(z, zz), z)
    mask = np.isfinite(z)
    return np.where(mask, z, np.nan).astype(np.float32), mask


# --------------------------------------------------------------------------- stencil (inclination)
def derivatives_reference(z, mask, resolution):
    """Numpy twin of kernels/stencil.py: (gx, gy, theta, H) with the same border fill."""
    z = np.asarray(z, dtype=np.float64)
    m = np.asarray(mask, dtype=bool)
    h, w = z.shape
    P = np.pad(np.where(m, z, 0.0), 2)
    M = np.pad(m, 2)
    ii, jj = np.nonzero(m)
    I, J = ii + 2, jj + 2
    c = P[I, J]

    def inside(di, dj):
        return M[I + di, J + dj]

    def axis(di, dj):
        direct, mirror = inside(di, dj), inside(-di, -dj)
        return np.where(direct, P[I + di, J + dj], np.where(mirror, 2 * c - P[I - di, J - dj], c))

    def diag(di, dj):
        direct, mirror = inside(di, dj), inside(-di, -dj)
        return np.where(direct, P[I + di, J + dj], np.where(mirror, 2 * c - P[I - di, J - dj], axis(di, 0) + axis(0, dj) - c))

    zmm, zm0, zmp = diag(-1, -1), axis(-1, 0), diag(-1, 1)
    z0m, z0p = axis(0, -1), axis(0, 1)
    zpm, zp0, zpp = diag(1, -1), axis(1, 0), diag(1, 1)
    dx = ((zmp + 2 * z0p + zpp) - (zmm + 2 * z0m + zpm)) * resolution / 8
    dy = ((zpm + 2 * zp0 + zpp) - (zmm + 2 * zm0 + zmp)) * resolution / 8
    r2 = resolution**2
    zxx = (z0p - 2 * c + z0m) * r2
    zyy = (zp0 - 2 * c + zm0) * r2
    zxy = (zpp - zpm - zmp + zmm) * r2 / 4
    g2 = 1 + dx**2 + dy**2
    H = ((1 + dy**2) * zxx - 2 * dx * dy * zxy + (1 + dx**2) * zyy) / (2 * g2**1.5)
    out = [np.full((h, w), np.nan) for _ in range(4)]
    for o, v in zip(out, (dx, dy, np.arctan(np.hypot(dx, dy)), H)):
        o[ii, jj] = v
    return tuple(o.astype(np.float32) for o in out)


# --------------------------------------------------------------------------- tilt (orientation)
def tilt_reference(normal, beta):
    """Closed form of kernels/tilt.py: gamma = atan2(ny, nx), and the angle(n, T)."""
    n = np.asarray(normal, dtype=np.float64)
    b = np.asarray(beta, dtype=np.float64)
    g = np.arctan2(n[:, 1], n[:, 0])
    t = np.stack([np.sin(b) * np.cos(g), np.sin(b) * np.sin(g), np.cos(b)], 1)
    return g, np.arccos(np.clip(np.einsum("ij,ij->i", n, t), -1, 1))


# -- kernels/edt.py, kernels/jfa.py (tpath/distance.py) ------------------------
def distance_field_reference(seeds: np.ndarray) -> np.ndarray:
    """Twin of ``tpath.kernels.edt.edt_exact``: scipy's exact EDT, (H, W) float32 px, +inf without seeds."""
    from scipy import ndimage

    s = np.asarray(seeds, dtype=bool)
    if not s.any():
        return np.full(s.shape, np.inf, dtype=np.float32)
    return ndimage.distance_transform_edt(~s).astype(np.float32)


def _jfa_step_reference(near: np.ndarray, step: int) -> np.ndarray:
    """Twin of ``tpath.kernels.jfa.jfa_step``: (H, W) int32 packed seeds (row << 16 | col, -1 none)."""
    h, w = near.shape
    ii, jj = np.mgrid[0:h, 0:w]
    ii = ii.astype(np.int64)
    jj = jj.astype(np.int64)
    big = np.int64(2147483647)

    def d2(p):
        dy = (p >> 16) - ii
        dx = (p & 0xFFFF) - jj
        return np.where(p >= 0, dy * dy + dx * dx, big)

    best = near.astype(np.int64)
    bd = d2(best)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di == 0 and dj == 0:
                continue
            cand = np.full((h, w), -1, dtype=np.int64)
            y0, y1 = max(0, -di * step), min(h, h - di * step)
            x0, x1 = max(0, -dj * step), min(w, w - dj * step)
            if y0 < y1 and x0 < x1:
                cand[y0:y1, x0:x1] = near[y0 + di * step : y1 + di * step, x0 + dj * step : x1 + dj * step]
            d = d2(cand)
            take = (cand >= 0) & ((d < bd) | ((d == bd) & (cand < best)))
            best = np.where(take, cand, best)
            bd = np.where(take, d, bd)
    return best.astype(np.int32)


def jfa_reference(seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Twin of the jump flooding in ``tpath.distance`` (kernels/jfa.py), step for step.

    Edge seeds (a seed with a non-seed 4-neighbour) start; steps N/2 .. 1,
    then 2, 1, then steps of 1 until nothing changes. Returns (H, W) float32
    px (float32 sqrt of the exact squared distance, 0 on seeds, +inf
    without seeds) and (H, W) int32 flat seed index (-1 without seeds).
    Small images only (numpy, a pass is a few full-image copies).
    """
    s = np.asarray(seeds, dtype=bool)
    h, w = s.shape
    if not s.any():
        return np.full((h, w), np.inf, dtype=np.float32), np.full((h, w), -1, dtype=np.int32)
    p = np.pad(s, 1, constant_values=True)
    interior = p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:]
    ii, jj = np.mgrid[0:h, 0:w]
    packed = (ii << 16) | jj
    near = np.where(s & ~interior, packed, -1).astype(np.int32)
    n = 1
    while n < max(h, w):
        n *= 2
    steps = []
    k = n // 2
    while k >= 1:
        steps.append(k)
        k //= 2
    for step in steps + [2, 1]:
        near = _jfa_step_reference(near, step)
    while True:
        nxt = _jfa_step_reference(near, 1)
        done = np.array_equal(nxt, near)
        near = nxt
        if done:
            break
    near = np.where(s, packed, near)
    dy = (near >> 16) - ii
    dx = (near & 0xFFFF) - jj
    d = np.sqrt((dy * dy + dx * dx).astype(np.float32))
    d = np.where(near >= 0, d, np.float32(np.inf)).astype(np.float32)
    index = np.where(near >= 0, (near >> 16) * w + (near & 0xFFFF), -1).astype(np.int32)
    return d, index


def roberts_boundary_reference(labels: np.ndarray) -> np.ndarray:
    """Twin of ``tpath.kernels.jfa.roberts_boundary``: (H, W) bool boundary pixels of an int label image."""
    lab = np.asarray(labels, dtype=np.int64)
    h, w = lab.shape
    inside = lab >= 0
    out = np.zeros((h, w), dtype=bool)
    out[0, :] = out[-1, :] = True
    out[:, 0] = out[:, -1] = True
    if h > 2 and w > 2:
        c = lab[1:-1, 1:-1]
        diff = (
            (lab[:-2, :-2] != c) | (lab[:-2, 2:] != c) | (lab[2:, :-2] != c) | (lab[2:, 2:] != c)
        )
        out[1:-1, 1:-1] = diff
    return out & inside


# -- kernels/contour.py (tpath/contours.py) -------------------------------------
# Corners of a cell, counter-clockwise in XY (x = col, y = row): 0 (r, c), 1 (r, c+1),
# 2 (r+1, c+1), 3 (r+1, c); side k joins corner k to corner k + 1.
def _ms_sides_reference(mask: int) -> tuple[list[int], list[int]]:
    """Leaving and entering sides of a marching-squares case (bit k = corner k above)."""
    bit = [(mask >> k) & 1 for k in range(4)]
    leaving = [k for k in range(4) if bit[k] == 1 and bit[(k + 1) % 4] == 0]
    entering = [k for k in range(4) if bit[k] == 0 and bit[(k + 1) % 4] == 1]
    return leaving, entering


def _ms_point_reference(side, r, c, v, lev):
    """Crossing point on a side, skimage's arithmetic: t = (L - a) / (b - a), a at the lower index."""
    v0, v1, v2, v3 = v
    r = r.astype(np.float64)
    c = c.astype(np.float64)
    if side == 0:
        return r, c + (lev - v0) / (v1 - v0)
    if side == 1:
        return r + (lev - v1) / (v2 - v1), c + 1.0
    if side == 2:
        return r + 1.0, c + (lev - v3) / (v2 - v3)
    return r + (lev - v0) / (v3 - v0), c


def extract_levels_reference(field, labels, *, step_px, offset_px, n_levels_max=None, saddle="mean"):
    """Twin of ``tpath.contours.extract_levels``: numpy marching squares level by level, dict chaining.

    Same conventions and the same output (``tpath.contours.Polylines``), built
    with one vectorised pass per (label, level) and a Python walk over segments.
    """
    from .contours import Polylines

    f = np.asarray(field, dtype=np.float32).astype(np.float64)
    lab = np.asarray(labels, dtype=np.int64)
    step = np.asarray(step_px, dtype=np.float64).reshape(-1)
    off = np.asarray(offset_px, dtype=np.float64).reshape(-1)
    n_max = np.iinfo(np.int32).max if n_levels_max is None else int(n_levels_max)
    h, w = f.shape
    l0 = lab[:-1, :-1]
    valid = (l0 >= 0) & (lab[:-1, 1:] == l0) & (lab[1:, 1:] == l0) & (lab[1:, :-1] == l0)
    corners = (f[:-1, :-1], f[:-1, 1:], f[1:, 1:], f[1:, :-1])
    vmin = np.minimum.reduce(corners)
    vmax = np.maximum.reduce(corners)
    mean = (corners[0] + corners[1] + corners[2] + corners[3]) * 0.25
    table = [_ms_sides_reference(m) for m in range(16)]
    parts = []  # (cell, level, from, to, label, p0r, p0c, p1r, p1c)
    for r_lab in np.unique(l0[valid]):
        cells = valid & (l0 == r_lab)
        lo, hi = vmin[cells].min(), vmax[cells].max()
        i = max(int(np.floor((lo - off[r_lab]) / step[r_lab])) - 2, 0)
        while i < n_max:
            lev = off[r_lab] + float(i) * step[r_lab]
            if lev >= hi:
                break
            cross = cells & (vmin <= lev) & (vmax > lev)
            rr, cc = np.nonzero(cross)
            if rr.size:
                v = tuple(x[rr, cc] for x in corners)
                m = sum(((v[k] > lev).astype(np.int64) << k) for k in range(4))
                if saddle == "mean":
                    join_above = mean[rr, cc] > lev
                else:
                    join_above = np.full(rr.shape, saddle == "high")
                for case in range(1, 15):
                    sel = m == case
                    if not sel.any():
                        continue
                    leaving, entering = table[case]
                    if len(leaving) == 1:
                        pairs = [(leaving[0], entering[0], sel)]
                    else:
                        pairs = []
                        for ja, delta in ((True, 1), (False, 3)):
                            sj = sel & (join_above == ja)
                            pairs += [(kl, (kl + delta) % 4, sj) for kl in leaving]
                    for s_from, s_to, sj in pairs:
                        if not sj.any():
                            continue
                        vs = tuple(x[sj] for x in v)
                        p0 = _ms_point_reference(s_from, rr[sj], cc[sj], vs, lev)
                        p1 = _ms_point_reference(s_to, rr[sj], cc[sj], vs, lev)
                        n = int(sj.sum())
                        parts.append(np.column_stack([
                            rr[sj] * (w - 1) + cc[sj], np.full(n, i), np.full(n, s_from),
                            np.full(n, s_to), np.full(n, r_lab), p0[0], p0[1], p1[0], p1[1],
                        ]))
            i += 1
    if not parts:
        return Polylines.empty()
    seg = np.concatenate(parts)
    seg = seg[np.lexsort((seg[:, 2], seg[:, 1], seg[:, 0]))]
    cell = seg[:, 0].astype(np.int64)
    lvl = seg[:, 1].astype(np.int64)
    s_from = seg[:, 2].astype(np.int64)
    s_to = seg[:, 3].astype(np.int64)
    seg_lab = seg[:, 4].astype(np.int64)

    def edge(cl, side):
        r, c = divmod(int(cl), w - 1)
        return [("h", r, c), ("v", r, c + 1), ("h", r + 1, c), ("v", r, c)][side]

    n = seg.shape[0]
    starts = {(edge(cell[s], s_from[s]), lvl[s], seg_lab[s]): s for s in range(n)}
    nxt = [starts.get((edge(cell[s], s_to[s]), lvl[s], seg_lab[s]), -1) for s in range(n)]
    has_prev = np.zeros(n, bool)
    for t in nxt:
        if t >= 0:
            has_prev[t] = True
    visited = np.zeros(n, bool)
    chains = []  # (head segment, points list, closed)
    for phase in (0, 1):
        for s in range(n):
            if (phase == 0 and has_prev[s]) or visited[s]:
                continue
            pts, t, last = [], s, s
            while t >= 0 and not visited[t]:
                visited[t] = True
                pts.append((seg[t, 5], seg[t, 6]))
                last, t = t, nxt[t]
            if phase == 0:
                pts.append((seg[last, 7], seg[last, 8]))
            # zero-length steps, then a closed curve's tail equal to its head
            clean = [pts[0]]
            for p in pts[1:]:
                if p != clean[-1]:
                    clean.append(p)
            if phase == 1:
                while len(clean) > 1 and clean[-1] == clean[0]:
                    clean.pop()
            if len(clean) >= (3 if phase == 1 else 2):
                chains.append((seg_lab[s], lvl[s], s, clean, phase == 1))
    chains.sort(key=lambda ch: (ch[0], ch[1], ch[2]))
    count = np.array([len(ch[3]) for ch in chains], dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64) if chains else count
    label = np.array([ch[0] for ch in chains], dtype=np.int32)
    level_index = np.array([ch[1] for ch in chains], dtype=np.int32)
    points = np.array([p for ch in chains for p in ch[3]], dtype=np.float64).reshape(-1, 2)
    return Polylines(
        points=points,
        start=start,
        count=count,
        closed=np.array([ch[4] for ch in chains], dtype=bool),
        level=off[label] + level_index.astype(np.float64) * step[label],
        level_index=level_index,
        label=label,
    )


# -- kernels/polyline.py (tpath/contours.thin) ----------------------------------
def _point_segment_dist2_reference(p, a, b) -> float:
    ab = b - a
    ap = p - a
    den = float(ab @ ab)
    t = 0.0
    if den > 0.0:
        t = min(max(float(ap @ ab) / den, 0.0), 1.0)
    d = ap - t * ab
    return float(d @ d)


def thin_reference(points3d, start, count, closed, *, tolerance) -> np.ndarray:
    """Twin of ``tpath.kernels.polyline.thin_polylines``: greedy forward chordal thinning, (M,) bool."""
    pts = np.asarray(points3d, dtype=np.float64)
    keep = np.zeros(pts.shape[0], dtype=bool)
    tol2 = float(tolerance) ** 2
    for s, n, cl in zip(np.asarray(start), np.asarray(count), np.asarray(closed)):
        s, n = int(s), int(n)
        if n == 0:
            continue
        seq = list(range(n)) + ([0] if cl else [])  # closed: walk back to the first point
        keep[s] = True
        keep[s + n - 1] |= not cl
        last = len(seq) - 1
        a = 0
        while a < last:
            e = a + 1
            while e < last:
                cand = e + 1
                pa, pc = pts[s + seq[a]], pts[s + seq[cand]]
                if any(_point_segment_dist2_reference(pts[s + seq[i]], pa, pc) > tol2 for i in range(a + 1, cand)):
                    break
                e = cand
            keep[s + seq[e]] = True
            a = e
    return keep


# --------------------------------------------------------------------------- stencil._crease_at
def creases_reference(z, mask, resolution, angle_rad):
    """Numpy twin of the crease test in kernels/stencil.py::derivatives (``_crease_at``)."""
    z = np.asarray(z, dtype=np.float64)
    m = np.asarray(mask, dtype=bool)
    out = np.zeros(z.shape, dtype=bool)
    for axis in (0, 1):
        zp, zm = np.roll(z, -1, axis=axis), np.roll(z, 1, axis=axis)
        mp, mm = np.roll(m, -1, axis=axis), np.roll(m, 1, axis=axis)
        edge = np.zeros_like(m)
        if axis == 0:
            edge[0, :] = edge[-1, :] = True
        else:
            edge[:, 0] = edge[:, -1] = True
        with np.errstate(invalid="ignore"):
            jump = np.abs(np.arctan((zp - z) * resolution) - np.arctan((z - zm) * resolution))
        out |= m & mp & mm & ~edge & (jump > angle_rad)
    return out


# --------------------------------------------------------------------------- boxfilter.smooth_masked
def smooth_theta_reference(theta, mask, *, sigma_px, barrier=None):
    """Numpy twin of kernels/boxfilter.py::smooth_masked, through tpath.regions.smooth_theta."""
    from scipy import ndimage

    from .regions import box_width

    m = np.asarray(mask, dtype=bool)
    if sigma_px <= 0:
        return theta
    support = m if barrier is None else m & ~barrier
    t = np.where(support, theta, 0.0).astype(np.float32)
    w = box_width(sigma_px)
    num = ndimage.uniform_filter(ndimage.uniform_filter(t, w, mode="constant"), w, mode="constant")
    den = ndimage.uniform_filter(ndimage.uniform_filter(support.astype(np.float32), w, mode="constant"), w, mode="constant")
    out = np.where(support & (den > 1e-6), num / np.maximum(den, 1e-6), theta)
    return np.where(m, out, np.nan).astype(np.float32)


# --------------------------------------------------------------------------- boxfilter.convex_curvature
def block_means_reference(gx, gy, mask, f):
    """Numpy twin of kernels/blocks.py::block_means: f x f block means of gx, gy over the mask, and count >= f^2 / 2."""
    m = np.asarray(mask, dtype=bool)
    h0, w0 = m.shape
    hp, wp = -(-h0 // f) * f, -(-w0 // f) * f

    def pool(a):
        p_ = np.zeros((hp, wp), dtype=np.float64)
        p_[:h0, :w0] = np.where(m, a, 0.0)
        return p_.reshape(hp // f, f, wp // f, f).sum(axis=(1, 3))

    cnt = pool(np.ones(m.shape))
    with np.errstate(invalid="ignore", divide="ignore"):
        gxs = (pool(gx) / cnt).astype(np.float32)
        gys = (pool(gy) / cnt).astype(np.float32)
    return gxs, gys, cnt >= 0.5 * f * f


def convex_curvature_reference(gx, gy, mask, *, resolution, scale_mm):
    """Numpy twin of kernels/boxfilter.py::convex_curvature (the undecimated case)."""
    from scipy import ndimage

    m = np.asarray(mask, dtype=bool)
    w = max(1, int(round(scale_mm * resolution)))
    size = 2 * (w // 2) + 1
    wt = ndimage.uniform_filter(m.astype(np.float32), size=size, mode="constant")
    sx = ndimage.uniform_filter(np.where(m, gx, 0).astype(np.float32), size=size, mode="constant")
    sy = ndimage.uniform_filter(np.where(m, gy, 0).astype(np.float32), size=size, mode="constant")
    ok = wt > 0.5
    with np.errstate(invalid="ignore", divide="ignore"):
        sx = np.where(ok, sx / wt, np.nan)
        sy = np.where(ok, sy / wt, np.nan)
    d = max(1, w // 2)
    span = 2.0 * d / resolution

    def diff(a, axis):
        out = np.full(a.shape, np.nan, dtype=np.float32)
        if a.shape[axis] > 2 * d:
            sl_p = [slice(None)] * 2
            sl_m = [slice(None)] * 2
            sl_c = [slice(None)] * 2
            sl_p[axis] = slice(2 * d, None)
            sl_m[axis] = slice(0, -2 * d)
            sl_c[axis] = slice(d, -d)
            out[tuple(sl_c)] = (a[tuple(sl_p)] - a[tuple(sl_m)]) / span
        return out

    zxx = diff(sx, 1)
    zyy = diff(sy, 0)
    zxy = 0.5 * (diff(sx, 0) + diff(sy, 1))
    with np.errstate(invalid="ignore"):
        lam_min = 0.5 * (zxx + zyy) - np.sqrt(0.25 * (zxx - zyy) ** 2 + zxy**2)
        k = -lam_min / np.sqrt(1.0 + sx**2 + sy**2)
    k = np.where(m & np.isfinite(k), np.maximum(k, 0.0), 0.0)
    return k.astype(np.float32)


# --------------------------------------------------------------------------- coverage
def uncovered_reference(dist, field, labels, step_px):
    """Numpy twin of kernels/coverage.py::uncovered_near (bool image), given the seeds' exact distance image."""
    inside = labels >= 0
    s = np.where(inside, np.asarray(step_px, dtype=np.float64)[np.maximum(labels, 0)], 0.0)
    d = dist.astype(np.float64)
    ok = d <= 0.5 * s + 1.0
    ok |= (field.astype(np.float64) < 0.5 * s) & (d <= s / np.sqrt(2.0) + 1.0)
    return inside & ~ok


def blob_reach_reference(dist, nearest, blobs, labels, blob_region, reach):
    """Numpy twin of kernels/coverage.py::blob_reach."""
    near = np.where(nearest >= 0, blobs.ravel()[np.maximum(nearest, 0).ravel()].reshape(blobs.shape), -1)
    ok = near >= 0
    b = np.maximum(near, 0)
    ok &= (dist.astype(np.float64) <= np.asarray(reach)[b]) & (labels == np.asarray(blob_region)[b])
    return np.where(ok, near, -1).astype(np.int32)


def bilinear_reference(imgs, rows, cols):
    """Numpy twin of kernels/coverage.py::bilinear3: each image at the points, skipping zero weights."""
    h, w = imgs[0].shape
    r = np.clip(np.asarray(rows, dtype=np.float64), 0, h - 1)
    c = np.clip(np.asarray(cols, dtype=np.float64), 0, w - 1)
    r0 = np.minimum(np.floor(r).astype(np.int64), h - 1)
    c0 = np.minimum(np.floor(c).astype(np.int64), w - 1)
    fr, fc = r - r0, c - c0
    r1, c1 = np.minimum(r0 + 1, h - 1), np.minimum(c0 + 1, w - 1)
    out = []
    for img in imgs:
        flat = img.reshape(-1)
        acc = np.zeros(r.shape[0])
        for rr, cc, wgt in ((r0, c0, (1 - fr) * (1 - fc)), (r0, c1, (1 - fr) * fc), (r1, c0, fr * (1 - fc)), (r1, c1, fr * fc)):
            pos = wgt > 0
            acc += np.where(pos, wgt * np.where(pos, flat[rr * w + cc].astype(np.float64), 0.0), 0.0)
        out.append(acc)
    return out


# --------------------------------------------------------------------------- dropcutter.drop
# --------------------------------------------------------------------------- regions.merge_small
def _border_counts_reference(labels: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shared border (8-neighbour pixel pairs) between distinct labels: (a, b, count), each pair both ways."""
    pairs = []
    h, w = labels.shape
    padded = np.pad(labels, 1, constant_values=-1)
    a = labels
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        b = padded[1 + di : h + 1 + di, 1 + dj : w + 1 + dj]
        sel = (a != b) & (a >= 0) & (b >= 0)
        pairs.append(np.stack([a[sel], b[sel]], 1))
    p = np.concatenate(pairs) if pairs else np.zeros((0, 2), dtype=np.int64)
    p = np.concatenate([p, p[:, ::-1]]).astype(np.int64)
    if p.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    code = p[:, 0] * n + p[:, 1]
    uniq, cnt = np.unique(code, return_counts=True)
    return uniq // n, uniq % n, cnt


def merge_small_reference(labels: np.ndarray, island_group: np.ndarray, *, min_pixels: float) -> tuple[np.ndarray, np.ndarray]:
    """Twin of ``tpath.regions.merge_small`` (border counts over the whole image). Merge islands smaller than min_pixels into the neighbour they share most border with.

    The shared borders are counted once over the image (8-neighbour pixel
    pairs); the merging then runs on the island adjacency graph, smallest
    island first: an island takes its best neighbour's id (most shared
    border, ties to the larger area, then the lower id), the neighbour
    inherits its area and borders, and a neighbour that is still small
    comes up again in its turn. A region still small (its islands had no
    neighbour) joins the region of the nearest other pixel to it (scipy's
    exact EDT with indices; the first of its pixels at the least distance),
    unless every region is small. Returns the labels renumbered 0..n-1 (in
    order of the old ids) and each new label's group.
    """
    import heapq

    labels = np.asarray(labels)
    n = int(island_group.shape[0])
    group = island_group.copy()
    if n == 0:
        return labels.copy(), group
    areas = np.bincount(labels[labels >= 0], minlength=n).astype(np.int64)
    small = (areas < min_pixels) & (areas > 0)
    if not small.any():
        return labels.copy(), group
    a, b, cnt = _border_counts_reference(labels, n)
    adj: dict[int, dict[int, int]] = {}
    for x, y, c in zip(a.tolist(), b.tolist(), cnt.tolist()):  # one entry per adjacent island pair
        adj.setdefault(x, {})[y] = c
    area = areas.tolist()
    target = np.arange(n)
    heap = [(area[i], i) for i in np.nonzero(small)[0].tolist()]
    heapq.heapify(heap)
    while heap:
        ar, s_ = heapq.heappop(heap)
        if target[s_] != s_ or ar != area[s_] or area[s_] >= min_pixels:
            continue  # merged already, stale entry, or grown large enough
        nb = adj.get(s_, {})
        if not nb:
            continue
        t = min(nb, key=lambda u: (-nb[u], -area[u], u))
        target[s_] = t
        area[t] += area[s_]
        nt = adj.setdefault(t, {})
        nt.pop(s_, None)
        for u, c in nb.items():
            if u == t:
                continue
            nt[u] = nt.get(u, 0) + c
            nu = adj[u]
            nu.pop(s_, None)
            nu[t] = nu.get(t, 0) + c
        adj.pop(s_, None)
        if area[t] < min_pixels:
            heapq.heappush(heap, (area[t], t))
    # resolve chains (s -> t -> ...) by pointer jumping
    for _ in range(64):
        nxt = target[target]
        if np.array_equal(nxt, target):
            break
        target = nxt
    root_area = np.array(area, dtype=np.int64)[target]
    stray = (areas > 0) & (root_area < min_pixels)
    if stray.any() and not stray[areas > 0].all():
        from scipy import ndimage

        on = labels >= 0
        seed = on & ~stray[np.maximum(labels, 0)]
        dist, ind = ndimage.distance_transform_edt(~seed, return_indices=True)
        w = labels.shape[1]
        new = target.copy()
        for r in np.unique(target[stray]):
            pix = np.flatnonzero(on & (target[np.maximum(labels, 0)] == r))  # ascending
            dp = dist.reshape(-1)[pix].astype(np.float32)
            p = pix[np.flatnonzero(dp == dp.min())[0]]
            i, j = divmod(int(p), w)
            new[r] = target[labels[ind[0][i, j], ind[1][i, j]]]
        target = new[target]
    merged = np.where(labels >= 0, target[np.maximum(labels, 0)], -1)
    present = np.unique(merged[merged >= 0])
    remap = np.full(n, -1, dtype=np.int32)
    remap[present] = np.arange(present.shape[0], dtype=np.int32)
    out = np.where(merged >= 0, remap[np.maximum(merged, 0)], -1).astype(np.int32)
    return out, group[present]


def islands_reference(values):
    """numpy/scipy twin of ``tpath.islands.islands``: one 8-connected ``ndimage.label`` per value, value after value."""
    from scipy import ndimage

    v = np.asarray(values)
    labels = np.full(v.shape, -1, dtype=np.int32)
    vals = []
    offset = 0
    for g in np.unique(v[v >= 0]):
        lab, n = ndimage.label(v == g, structure=np.ones((3, 3), bool))
        labels[lab > 0] = lab[lab > 0] - 1 + offset
        vals += [g] * n
        offset += n
    return labels, np.asarray(vals, dtype=np.int32)


def drop_grid_reference(z, mask, *, block):
    """numpy twin of ``kernels.dropcutter.drop_grid``: masked z (-3e38 outside), its block/2 quarter and block maxima."""
    z = np.where(mask, z, np.float32(-3.0e38)).astype(np.float32)
    h, w = z.shape
    hp, wp = -(-h // block) * block, -(-w // block) * block
    zpad = np.full((hp, wp), np.float32(-3.0e38), dtype=np.float32)
    zpad[:h, :w] = z
    half = block // 2
    qmax = zpad.reshape(hp // half, half, wp // half, half).max(axis=(1, 3))
    bmax = qmax.reshape(hp // block, 2, wp // block, 2).max(axis=(1, 3))
    return z, bmax, qmax


def drop_centre_z(zm, x, y, *, radius_mm):
    """Numpy twin of kernels/dropcutter.py::drop (through tpath.gouge.lift_gouges). Lowest ball-centre height (mm) at (x, y) that keeps the ball on or above every mask pixel centre.

    max over mask pixels p with horizontal distance d <= R of z_p + sqrt(R^2 - d^2);
    -inf where no mask pixel is in reach. x, y : (S,) mm -> (S,) float64.
    """
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    y = np.asarray(y, dtype=np.float64).reshape(-1)
    out = np.full(x.shape[0], -np.inf)
    if x.size == 0:
        return out
    h, w = zm.shape
    res = zm.resolution
    k = int(math.ceil(radius_mm * res)) + 1
    oy, ox = np.mgrid[-k : k + 1, -k : k + 1]
    oy, ox = oy.ravel(), ox.ravel()
    z = np.asarray(zm.z, dtype=np.float64)
    z = np.where(np.asarray(zm.mask, dtype=bool) & np.isfinite(z), z, -np.inf)
    r2 = radius_mm * radius_mm
    chunk = max(1, 2_000_000 // oy.size)
    for s0 in range(0, x.size, chunk):
        xs, ys = x[s0 : s0 + chunk], y[s0 : s0 + chunk]
        row, col = zm.pixel_of(xs, ys)
        rows = np.rint(row).astype(np.int64)[:, None] + oy[None, :]
        cols = np.rint(col).astype(np.int64)[:, None] + ox[None, :]
        inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        rc, cc = np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)
        px, py = zm.xy_of(rc, cc)
        d2 = (px - xs[:, None]) ** 2 + (py - ys[:, None]) ** 2
        ok = inside & (d2 <= r2)
        zz = np.where(ok, z[rc, cc] + np.sqrt(np.where(ok, r2 - d2, 0.0)), -np.inf)
        out[s0 : s0 + chunk] = zz.max(axis=1)
    return out


# --------------------------------------------------------------------------- linking.link_toolpath
def link_toolpath_reference(
    curves,
    gamma: np.ndarray,
    beta_of_region: np.ndarray,
    step_px_of_region: np.ndarray,
    zm,
    diffs,
    labels: np.ndarray,
    config,
):
    """The per-curve loop that tpath.linking.link_toolpath vectorises (same path, for the tests).

    gamma : (M,) per-point C angle of ``curves`` (rad, NaN where free);
    beta_of_region, step_px_of_region : (n_regions,) B angle (rad) and projected step ds' (px).
    """
    from .curves import bilinear_many
    from .inclination import normals
    from .linking import _interp_angle, _visit_numpy, finish_path, signed_areas
    from .machine import tool_axis
    from .toolpath import CURVE_DTYPE, CUT, LINK, RAPID, Toolpath

    R = config.tool.radius_mm
    ds = config.tool.step_mm
    max_link = 2.0 * ds if config.planner.max_link_mm is None else config.planner.max_link_mm
    zmax = float(np.max(zm.z[zm.mask])) if zm.mask.any() else 0.0  # the highest surface point
    z_clear = zmax + config.planner.clearance_mm
    res = zm.resolution

    K = curves.n_curves
    if K == 0:
        return Toolpath.empty()
    # nesting band of each curve: regular level i and the coverage contours between
    # levels i and i + 1 share band i; bands go outermost first
    step = np.asarray(step_px_of_region, dtype=np.float64)[curves.region]
    band = np.floor(curves.level_px / np.maximum(step, 1e-9) - 0.5 + 1e-9).astype(np.int64)
    order = np.lexsort((curves.level_px, band, curves.region, beta_of_region[curves.region]))
    key = np.stack([curves.region, band], 1)

    # output pieces: index into the curve points (>= 0) or into the extra-point list (encoded below)
    seg_idx: list[np.ndarray] = []  # indices of curve points (or -1 for synthetic points)
    seg_move: list[np.ndarray] = []
    seg_region: list[np.ndarray] = []
    seg_curve: list[np.ndarray] = []
    synth_cc: list[np.ndarray] = []  # (k, 3) synthetic cc
    synth_n: list[np.ndarray] = []
    synth_b: list[np.ndarray] = []
    synth_g: list[np.ndarray] = []
    synth_kind: list[np.ndarray] = []  # 0: on-surface link point, 1: clearance point (normal = axis)
    curve_rows = []
    n_out = 0
    n_synth = 0

    def add_synth(cc, nrm, b, g, kind, move, region):
        nonlocal n_out, n_synth
        k = cc.shape[0]
        synth_cc.append(cc)
        synth_n.append(nrm)
        synth_b.append(np.broadcast_to(b, (k,)).astype(np.float64))
        synth_g.append(np.broadcast_to(g, (k,)).astype(np.float64))
        synth_kind.append(np.full(k, kind, dtype=np.uint8))
        seg_idx.append(-1 - (n_synth + np.arange(k)))
        seg_move.append(np.full(k, move, dtype=np.uint8))
        seg_region.append(np.full(k, region, dtype=np.int32))
        seg_curve.append(np.full(k, -1, dtype=np.int32))
        n_synth += k
        n_out += k

    approach_mm = config.planner.approach_mm

    def approach_points(tip, axis):
        """Traverse above the start, then rapid down to approach_mm above it (placed again after lifting)."""
        return np.array([[tip[0], tip[1], z_clear], [tip[0], tip[1], tip[2] + approach_mm]])

    xyz = curves.xyz
    prev_pt = None  # (xyz, gamma, beta, region) of the last path point
    prev_pt_normal = None  # (normal,) of the last path point
    g_pts = np.asarray(gamma, dtype=np.float64)
    # the visiting decisions (next curve, direction, start point) are the GPU path's numpy
    # implementation, which tests/test_pipeline.py holds to the kernel; the point order is
    # built here from them one curve at a time, independently of linking.point_orders
    kk = key[order]
    group_start = np.concatenate([[0], np.nonzero(np.any(kk[1:] != kk[:-1], axis=1))[0] + 1, [K]])
    flip = np.asarray(curves.closed, dtype=bool) & ((signed_areas(curves) < 0) == (config.planner.direction == "ccw"))
    visit, reverse, shift = _visit_numpy(curves, order, group_start, flip)
    out_curve_id = 0

    for c0, rev, j in zip(visit.tolist(), reverse.tolist(), shift.tolist()):
        s, n = int(curves.start[c0]), int(curves.count[c0])
        idx = np.arange(s, s + n)
        region = int(curves.region[c0])
        beta = float(beta_of_region[region])
        if rev:
            idx = idx[::-1]
        idx = np.roll(idx, -j)
        if curves.closed[c0]:
            idx = np.concatenate([idx, idx[:1]])
        first = idx[0]
        g_first = g_pts[first] if np.isfinite(g_pts[first]) else (prev_pt[1] if prev_pt is not None else 0.0)
        # --- link from the previous end to this start
        if prev_pt is None:
            tip_axis = tool_axis(np.array([beta]), np.array([g_first]))[0]
            tip = xyz[first] + R * np.asarray(curves.normal[first]) - R * tip_axis
            add_synth(approach_points(tip, tip_axis), np.stack([tip_axis, tip_axis]), beta, g_first, 1, RAPID, -1)
        else:
            p_xyz, p_g, p_b, p_region = prev_pt
            dxy = np.linalg.norm(xyz[first, :2] - p_xyz[:2])
            feed_link = False
            if p_region == region and dxy <= max_link:
                k = max(2, int(np.ceil(dxy * res)) + 1)
                t = np.linspace(0.0, 1.0, k)[1:-1]
                lx = p_xyz[0] + (xyz[first, 0] - p_xyz[0]) * t
                ly = p_xyz[1] + (xyz[first, 1] - p_xyz[1]) * t
                lr, lc = zm.pixel_of(lx, ly)
                h, w = labels.shape
                ri = np.clip(np.rint(lr).astype(np.int64), 0, h - 1)
                ci = np.clip(np.rint(lc).astype(np.int64), 0, w - 1)
                r0 = np.clip(np.floor(lr).astype(np.int64), 0, h - 2)
                c0_ = np.clip(np.floor(lc).astype(np.int64), 0, w - 2)
                inside = np.all(
                    (labels[ri, ci] == region)
                    & (labels[r0, c0_] == region)
                    & (labels[r0 + 1, c0_] == region)
                    & (labels[r0, c0_ + 1] == region)
                    & (labels[r0 + 1, c0_ + 1] == region)
                )
                if inside:
                    feed_link = True
                    if t.size:  # heights and normals are looked up for all links at once below
                        lg = _interp_angle(p_g, g_first, t)
                        nan = np.full(t.size, np.nan)
                        add_synth(np.stack([lx, ly, nan], 1), np.stack([nan, nan, nan], 1), beta, lg, 0, LINK, region)
            if not feed_link:
                p_axis = tool_axis(np.array([p_b]), np.array([p_g]))[0]
                n_prev = prev_pt_normal[0]
                p_tip = p_xyz + R * n_prev - R * p_axis
                add_synth(np.array([[p_tip[0], p_tip[1], z_clear]]), p_axis[None], p_b, p_g, 1, RAPID, -1)
                q_axis = tool_axis(np.array([beta]), np.array([g_first]))[0]
                q_tip = xyz[first] + R * curves.normal[first] - R * q_axis
                add_synth(approach_points(q_tip, q_axis), np.stack([q_axis, q_axis]), beta, g_first, 1, RAPID, -1)
        # --- the curve itself: first point reached by the link (feed), the rest cut
        mv = np.full(idx.shape[0], CUT, dtype=np.uint8)
        mv[0] = LINK
        seg_idx.append(idx)
        seg_move.append(mv)
        seg_region.append(np.full(idx.shape[0], region, dtype=np.int32))
        seg_curve.append(np.full(idx.shape[0], out_curve_id, dtype=np.int32))
        row = (out_curve_id, region, n_out, idx.shape[0], float(curves.level_px[c0]), bool(curves.closed[c0]))
        curve_rows.append(row)
        n_out += idx.shape[0]
        out_curve_id += 1
        last = idx[-1]
        g_last = g_pts[last] if np.isfinite(g_pts[last]) else g_first
        prev_pt = (xyz[last], g_last, beta, region)
        prev_pt_normal = (curves.normal[last],)
    # final retract
    p_xyz, p_g, p_b, _ = prev_pt
    p_axis = tool_axis(np.array([p_b]), np.array([p_g]))[0]
    p_tip = p_xyz + R * prev_pt_normal[0] - R * p_axis
    add_synth(np.array([[p_tip[0], p_tip[1], z_clear]]), p_axis[None], p_b, p_g, 1, RAPID, -1)

    # ---- assemble
    # the first synthetic point (approach) was added before any curve: order pieces as appended
    idx_all = np.concatenate(seg_idx)
    move = np.concatenate(seg_move)
    region_id = np.concatenate(seg_region)
    curve_id = np.concatenate(seg_curve)
    s_cc = np.concatenate(synth_cc)
    s_n = np.concatenate(synth_n)
    s_b = np.concatenate(synth_b)
    s_g = np.concatenate(synth_g)
    s_kind = np.concatenate(synth_kind)
    on = s_kind == 0
    if on.any():
        lr, lc = zm.pixel_of(s_cc[on, 0], s_cc[on, 1])
        zg, gxg, gyg = bilinear_many((zm.z, diffs.gx, diffs.gy), lr, lc)
        s_cc[on, 2] = zg
        s_n[on] = normals(gxg, gyg)
    is_curve = idx_all >= 0
    ci = np.where(is_curve, idx_all, 0)
    si = np.where(is_curve, 0, -1 - idx_all)
    cc = np.where(is_curve[:, None], xyz[ci], s_cc[si])
    b = np.where(is_curve, beta_of_region[np.maximum(region_id, 0)], s_b[si])
    g = np.where(is_curve, g_pts[ci], s_g[si])
    nrm = np.where(is_curve[:, None], curves.normal[ci], s_n[si])
    clear = ~is_curve & (s_kind[si] == 1)
    on_surface = is_curve | (s_kind[si] == 0)
    return finish_path(zm, config, cc=cc, normal=nrm, b=b, g=g, clear=clear, on_surface=on_surface, move=move,
                       region_id=region_id, curve_id=curve_id, curves=np.array(curve_rows, dtype=CURVE_DTYPE))


# -- kernels/feed.py::parabolic_blend_times (tpath/kinematics.py, "linuxcnc" model) ------------
def parabolic_blend_times_reference(
    seg_len: np.ndarray, seg_vel: np.ndarray, seg_acc: np.ndarray, corner_vel: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Twin of ``tpath.kernels.feed.parabolic_blend_times``: Python loops, (M,) s, start and final speeds."""
    L = np.asarray(seg_len, dtype=np.float64)
    V = np.asarray(seg_vel, dtype=np.float64)
    A0 = np.asarray(seg_acc, dtype=np.float64)
    m = L.shape[0]
    cv = np.full(m, -1.0) if corner_vel is None else np.asarray(corner_vel, dtype=np.float64)
    tangent = cv >= 0.0
    tangent[-1:] = False
    half = ~tangent | np.r_[False, ~tangent[:-1]]
    A = np.where(half, 0.5 * A0, A0)
    end = np.zeros(m)
    for i in range(m - 2, -1, -1):
        if tangent[i]:
            end[i] = min(cv[i], math.sqrt(end[i + 1] ** 2 + 2.0 * A[i + 1] * L[i + 1]), V[i], V[i + 1])
    seg_t = np.zeros(m)
    start = np.zeros(m)
    u = p = 0.0
    for i in range(m):
        a, v = A[i], V[i]
        dist = max(L[i] - p, 0.0)
        start[i] = u
        w = min(end[i], math.sqrt(u * u + 2.0 * a * dist))
        peak = u
        if u * u >= w * w + 2.0 * a * dist:
            t = 2.0 * dist / max(u + w, 1e-300)
            w = min(w, u)
        elif a * dist + 0.5 * (u * u + w * w) <= v * v:
            peak = math.sqrt(a * dist + 0.5 * (u * u + w * w))
            t = (2.0 * peak - u - w) / a
        else:
            peak = v
            t = (v - u) / a + (dist - (v * v - u * u) / (2.0 * a) - (v * v - w * w) / (2.0 * a)) / v + (v - w) / a
        seg_t[i] = t
        u = p = 0.0
        if i + 1 < m:
            if tangent[i]:
                u = w
                continue
            a1 = A[i + 1]
            vr0 = min(math.sqrt(a * L[i]), v)
            vr1 = min(math.sqrt(a1 * L[i + 1]), V[i + 1])
            t_blend = min(L[i] / vr0, L[i + 1] / vr1, max(vr0 / a, vr1 / a1))
            vb0 = min(vr0, t_blend * a)
            vbs = min(peak, vb0)
            overlap = vbs / a
            cap = min(V[i + 1], math.sqrt(a1 * L[i + 1]))
            un, d = a1 * overlap, 0.5 * a1 * overlap * overlap
            if un > cap:
                un, d = cap, cap * overlap - 0.5 * cap * cap / a1
            u, p = un, min(d, L[i + 1])
    return seg_t, start, end


# -- kernels/thinning.py (tpath/thinning.py) ------------------------------------
def thin_runs_reference(
    pts: np.ndarray, bc: np.ndarray, start: np.ndarray, count: np.ndarray, *, tolerance_mm: float, axis_tolerance_rad: float
) -> np.ndarray:
    """Twin of ``tpath.kernels.thinning.thin_runs``: Python loops, (M,) bool keep."""
    p = np.asarray(pts, dtype=np.float64)
    q = np.asarray(bc, dtype=np.float64)
    keep = np.zeros(p.shape[0], dtype=bool)

    def axis(b, c):
        return np.array([math.sin(b) * math.cos(c), math.sin(b) * math.sin(c), math.cos(b)])

    def ok(ia, ie, i):
        ab, ap = p[ie] - p[ia], p[i] - p[ia]
        den = float(ab @ ab)
        t = min(max(float(ap @ ab) / den, 0.0), 1.0) if den > 0 else 0.0
        dv = ap - t * ab
        if float(dv @ dv) > tolerance_mm**2:
            return False
        b, c = (1 - t) * q[ia] + t * q[ie]
        return float(axis(b, c) @ axis(*q[i])) >= math.cos(axis_tolerance_rad)

    for s, n in zip(np.asarray(start).tolist(), np.asarray(count).tolist()):
        if n <= 0:
            continue
        keep[s] = keep[s + n - 1] = True
        a = 0
        while a < n - 1:
            e = a + 1
            while e < n - 1 and all(ok(s + a, s + e + 1, s + i) for i in range(a + 1, e + 1)):
                e += 1
            keep[s + e] = True
            a = e
    return keep


# -- kernels/isoplanar.py (tpath/isoplanar.py) ---------------------------------
def isoplanar_row_limits_reference(z, mask, g_feed, g_cross, *, resolution: float, scale_mm: float | None = None):
    """Twin of ``tpath.isoplanar.row_limits`` with whole-image numpy arrays, on the frame itself (rows across
    the passes: pass the images' transpose for Y passes). Returns a ``tpath.isoplanar.RowLimits``."""
    from .isoplanar import RowLimits, cross_curvature

    z = np.asarray(z, dtype=np.float64)
    m = np.asarray(mask, dtype=bool)
    gf = np.asarray(g_feed, dtype=np.float64)
    gc = np.asarray(g_cross, dtype=np.float64)
    ok = m & np.isfinite(z) & np.isfinite(gf) & np.isfinite(gc)
    gc = np.where(ok, gc, np.nan)
    with np.errstate(invalid="ignore"):
        c = 1.0 / np.sqrt(1.0 + gc * gc)
    has = ok.any(axis=1)
    row_cos = np.where(has, np.fmin.reduce(np.where(ok, c, np.inf), axis=1), 1.0)
    k_row = None
    if scale_mm is not None:
        kappa = cross_curvature(gc, ok, resolution=resolution, scale_mm=scale_mm)
        k_row = np.where(ok, kappa, 0.0).max(axis=1) if ok.size else np.zeros(z.shape[0])
    z_max = float(np.max(z[m])) if m.any() else -math.inf
    return RowLimits(row_cos=row_cos, k_row=k_row, rows_masked=m.any(axis=1), rows_sampled=has, z_max=z_max)


def isoplanar_sample_reference(z, mask, g_feed, g_cross, i0, f, *, ok=None):
    """Twin of ``tpath.isoplanar.sample_passes`` pass by pass on the frame itself (as
    :func:`isoplanar_row_limits_reference`): (valid (P, Wf) bool, z, g_feed, g_cross (P, Wf) float64).
    ok : the frame's (H, W) bool samples (mask, finite height and slopes) when already known."""
    z = np.asarray(z, dtype=np.float64)
    gf = np.asarray(g_feed, dtype=np.float64)
    gc = np.asarray(g_cross, dtype=np.float64)
    if ok is None:
        ok = np.asarray(mask, dtype=bool) & np.isfinite(z) & np.isfinite(gf) & np.isfinite(gc)
    p, wf = len(i0), z.shape[1]
    valid = np.zeros((p, wf), dtype=bool)
    out = [np.full((p, wf), np.nan) for _ in range(3)]
    for k, (r, w) in enumerate(zip(np.asarray(i0).tolist(), np.asarray(f, dtype=np.float64).tolist())):
        if r < 0:
            continue
        if w == 0.0:
            valid[k] = ok[r]
            rows, weights = [(z[r], gf[r], gc[r])], [1.0]
        else:
            valid[k] = ok[r] & ok[r + 1]
            rows, weights = [(z[r], gf[r], gc[r]), (z[r + 1], gf[r + 1], gc[r + 1])], [1.0 - w, w]
        for q in range(3):
            acc = np.zeros(wf)
            for wt, row in zip(weights, rows):
                acc += wt * np.where(valid[k], row[q], 0.0)
            out[q][k] = np.where(valid[k], acc, np.nan)
    return valid, out[0], out[1], out[2]


class _IsoplanarFrameReference:
    """``tpath.isoplanar._Frame`` with numpy images (the frame's transposed views for Y passes)."""

    def __init__(self, zm, diffs, direction: str):
        from .isoplanar import _Frame

        frame = _Frame(zm, diffs, direction)
        self.__dict__.update(frame.__dict__)
        z, m, gf, gc = frame.images
        t = (lambda a: a.T) if frame.transposed else (lambda a: a)  # noqa: E731
        self.fz, self.fm, self.fgf, self.fgc = (t(np.asarray(a, dtype=np.float64)) for a in (z, m.view(bool), gf, gc))
        self.ok = self.fm.astype(bool) & np.isfinite(self.fz) & np.isfinite(self.fgf) & np.isfinite(self.fgc)
        self._frame = frame

    def set_limits(self, ds: float, *, radius_mm=None, scallop_mm=None, crease_angle_rad=None) -> None:
        from .eikonal import local_steps
        from .isoplanar import crease_row_factor

        curv = radius_mm is not None and scallop_mm is not None
        lim = isoplanar_row_limits_reference(self.fz, self.fm, self.fgf, self.fgc, resolution=self.res,
                                             scale_mm=radius_mm if curv else None)
        self.row_cos, self.rows_masked, self.z_max = lim.row_cos, lim.rows_masked, lim.z_max
        if curv:
            w = local_steps(lim.k_row, radius_mm=radius_mm, scallop_mm=scallop_mm).astype(np.float64)
            self.row_step = np.minimum(1.0, w / ds)
            if crease_angle_rad is not None:
                self.row_step = np.minimum(self.row_step, crease_row_factor(self._frame.images[0], transposed=self._frame.transposed,
                                                                  resolution=self.res, angle_rad=crease_angle_rad,
                                                                  crease=self._frame.crease))

    def px(self, v: float) -> float:
        return self._frame.px(v)

    def to_xyz(self, *a):
        return self._frame.to_xyz(*a)


def _isoplanar_link_reference(zm, cc_a, n_a, ax_a, cc_b, n_b, ax_b, radius: float):
    """One feed link of ``tpath.isoplanar.links`` on its own."""
    unit = lambda a: a / np.linalg.norm(a, axis=-1, keepdims=True)  # noqa: E731
    ca, cb = cc_a + radius * n_a, cc_b + radius * n_b
    planar = float(np.hypot(*(cb[:2] - ca[:2])))
    m = int(math.ceil(planar * zm.resolution * 4)) - 1
    if m <= 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3))
    t = (np.arange(1, m + 1) / (m + 1))[:, None]
    centre = (1.0 - t) * ca + t * cb
    n = unit((1.0 - t) * n_a + t * n_b)
    ax = unit((1.0 - t) * ax_a + t * ax_b)
    return centre - radius * n, n, ax


def isoplanar_reference(zm, diffs, config, *, direction: str, step_mm: float | None = None):
    """Twin of ``tpath.isoplanar.isoplanar``: whole-image numpy limits, then pass by pass (sample, split into
    runs, link, emit) as a Python loop; the same tail (``tpath.isoplanar.finish``)."""
    from .isoplanar import LINK_SAMPLES_PER_PX, contacts, finish, pass_positions, set_spacing_limits
    from .toolpath import CURVE_DTYPE, CUT, LINK, RAPID

    assert LINK_SAMPLES_PER_PX == 4
    frame = _IsoplanarFrameReference(zm, diffs, direction)
    radius = float(config.tool.radius_mm)
    ds = float(config.tool.step_mm if step_mm is None else step_mm)
    set_spacing_limits(frame, config, ds)
    lam = math.radians(config.evaluation.lead_angle_deg)
    max_link = 2.0 * ds if config.planner.max_link_mm is None else float(config.planner.max_link_mm)
    mask = np.asarray(zm.mask, dtype=bool)
    z_clear = float(np.max(np.asarray(zm.z, dtype=np.float64)[mask])) + config.planner.clearance_mm + radius

    runs_of = []  # (pass index, level_px, v, sign, u, z, g_feed, g_cross) of every run, in path order
    n_pass = 0
    for v in pass_positions(frame, ds):
        rf = frame._frame._rows(v)
        i0, f = (-1, 0.0) if rf is None else rf
        valid, z, gf, gc = (a[0] for a in isoplanar_sample_reference(frame.fz, frame.fm, frame.fgf, frame.fgc,
                                                                      [i0], [f], ok=frame.ok))
        d = np.diff(np.concatenate([[0], valid.astype(np.int8), [0]]))
        runs = [(a, b) for a, b in zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()) if b - a >= 2]
        if not runs:
            continue
        sign = 1.0 if n_pass % 2 == 0 else -1.0
        if sign < 0:
            runs = runs[::-1]
        for a, b in runs:
            sl = slice(a, b) if sign > 0 else slice(b - 1, (a - 1) if a > 0 else None, -1)
            runs_of.append((n_pass, frame.px(v), v, sign, frame.u[sl], z[sl], gf[sl], gc[sl]))
        n_pass += 1
    counts = [r[4].shape[0] for r in runs_of]
    cat = lambda i: np.concatenate([r[i] for r in runs_of])  # noqa: E731
    cc_all, n_all, ax_all = contacts(frame._frame, cat(4), [r[2] for r in runs_of], [r[3] for r in runs_of], counts,
                                     cat(5), cat(6), cat(7), lam)
    cuts = np.cumsum(counts)[:-1]
    segments = [(r[0], r[1], cc, n, ax) for r, cc, n, ax in
                zip(runs_of, np.split(cc_all, cuts), np.split(n_all, cuts), np.split(ax_all, cuts))]

    pieces = []  # (cc, n, ax, move, curve_id)
    curves, approach_at = [], []
    count = 0
    approach_mm = config.planner.approach_mm

    def emit(cc, n, ax, mv, cid):
        nonlocal count
        pieces.append((cc, n, ax, np.full(cc.shape[0], mv, dtype=np.uint8) if np.isscalar(mv) else mv,
                       np.full(cc.shape[0], cid, dtype=np.int32)))
        count += cc.shape[0]

    def raised(cc, n):
        return cc + np.array([0.0, 0.0, z_clear - (cc[2] + radius * n[2])])

    def approach(cc, n, ax):
        approach_at.append(count)
        emit((cc + np.array([0.0, 0.0, approach_mm]))[None], n[None], ax[None], RAPID, -1)

    prev = None
    for pid, level, cc, n, ax in segments:
        if prev is None:
            emit(raised(cc[0], n[0])[None], n[:1], ax[:1], RAPID, -1)
            approach(cc[0], n[0], ax[0])
        else:
            ppid, pcc, pn, pax = prev
            if ppid != pid and float(np.linalg.norm(cc[0] - pcc)) <= max_link:
                lcc, ln, lax = _isoplanar_link_reference(zm, pcc, pn, pax, cc[0], n[0], ax[0], radius)
                if lcc.shape[0]:
                    emit(lcc, ln, lax, LINK, -1)
            else:
                emit(raised(pcc, pn)[None], pn[None], pax[None], RAPID, -1)
                emit(raised(cc[0], n[0])[None], n[:1], ax[:1], RAPID, -1)
                approach(cc[0], n[0], ax[0])
        mv = np.full(cc.shape[0], CUT, dtype=np.uint8)
        mv[0] = LINK
        curves.append((pid, -1, count, cc.shape[0], level, 0))
        emit(cc, n, ax, mv, pid)
        prev = (pid, cc[-1], n[-1], ax[-1])
    emit(raised(prev[1], prev[2])[None], prev[2][None], prev[3][None], RAPID, -1)
    cols = [np.concatenate([p[i] for p in pieces]) for i in range(5)]
    return finish(zm, config, *cols, np.array(curves, dtype=CURVE_DTYPE), np.asarray(approach_at, dtype=np.int64),
                  z_clear=z_clear, n_pass=n_pass, n_segments=len(segments), ds=ds, direction=direction)
