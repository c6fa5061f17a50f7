"""Scallop and gouge check on the Z-map (SPEC 3): sweep the ball along the path.

The machined surface is the lower envelope of the balls whose centres run
along the cutting and linking moves of a path (``Toolpath.center``; rapid
moves are in the air and are not swept). Each move is sampled so that
consecutive ball centres are at most ``spacing_px / resolution`` mm apart
(3D distance), and the envelope is taken at every pixel centre of the Z-map
(Taichi kernel ``tpath.kernels.sweep``):

    machined(x, y) = min over balls with d <= R of (c_z - sqrt(R^2 - d^2)),

d the horizontal distance from the pixel centre to the ball centre, NaN
where no ball reaches. The design surface is the Z-map itself (``zm.z``).

Scallop is reported two ways: the image ``scallop`` and
``max_scallop_vertical_mm`` are the vertical gap machined - design, while
``max_scallop_mm`` is measured along the surface normal, gap * cos(theta)
(first order), as the scallop height h of Eq. 6-7 is. Over a slope theta the
vertical gap is h / cos(theta): 0.35 mm for h = 0.25 mm at 45 deg. Note also
that the side step ds = 2 sqrt(h (2R - h)) is exact on a plane only: on a
convex surface of normal curvature radius rho across the passes the same 3D
step leaves about h (1 + R/rho) (concave: h (1 - R/rho)).

The interior excludes a band of ``step_mm`` along the mask border (exact
EDT, scipy), where the outermost pass legitimately leaves more.

Sampling errors, both tiny: between two ball samples s apart the true sweep
lies lower than the sampled envelope by at most about s^2 / (8 R) (a scallop
slightly overestimated); a chord between two path points L apart on a convex
surface of radius rho dips below the offset surface by L^2 / (8 (rho + R)),
a numerical gouge. Normals estimated from the Z-map (Sobel) that are off by
delta rad leave a gouge of about R delta^2 / 2. ``check`` reports what it
measures, nothing is clipped away except negative gouge.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from . import runtime
from .arrays import concat_ranges, run_offsets
from .errors import ConfigError
from .inclination import gradient
from .toolpath import CUT, LINK, Toolpath
from .zmap import ZMap

log = logging.getLogger(__name__)


@dataclass
class VerifyResult:
    """Outcome of :func:`check`.

    machined : (H, W) float32 mm, the swept lower envelope, NaN where no ball reaches.
    scallop : (H, W) float32 mm, machined - design on mask pixels that a ball
        reaches (positive = material left, negative = gouge), NaN elsewhere.
    interior : (H, W) bool, mask pixels at least ``step_mm`` from the mask border.
    max_scallop_mm : largest scallop height over the interior pixels that a
        ball reaches, measured along the surface normal: max of
        ``scallop * cos(theta)``, theta the Z-map inclination (Sobel); NaN
        when there are none. (h is a normal distance; the vertical gap over a
        slope is h / cos(theta).)
    max_scallop_vertical_mm : the same maximum of the vertical ``scallop``.
    max_gouge_mm : max(0, largest design - machined over all reached mask
        pixels), vertical (an upper bound of the gouge along the normal).
    uncut_area_mm2 : area (mm^2) of interior pixels that no ball reaches.
    scallop_limit_mm : the scallop height h the path was planned for.
    n_balls : number of ball positions swept (the sampled balls, or the path points at the ends
        of the capsules of the exact sweep).
    n_segments : number of segments swept as capsules (0 for the sampled sweep).
    normal_scallop : (H, W) float64 mm, the vertical gap machined - design times cos(theta) on the
        interior reached pixels (where that gap exceeds ``normal_from_mm``), -inf elsewhere, when asked
        for (``assess(normal=True)``); else None.
    """

    machined: np.ndarray
    scallop: np.ndarray
    interior: np.ndarray
    max_scallop_mm: float
    max_scallop_vertical_mm: float
    max_gouge_mm: float
    uncut_area_mm2: float
    scallop_limit_mm: float
    n_balls: int
    n_segments: int = 0
    normal_scallop: np.ndarray | None = None

    @property
    def within_scallop(self) -> bool:
        """True when the interior scallop does not exceed the limit (NaN counts as True: nothing measured)."""
        return not (self.max_scallop_mm > self.scallop_limit_mm)



def _swept_moves(center: np.ndarray, move: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ball centres as (N, 3) contiguous float64 mm, and (N,) bool: point i >= 1 ends a swept move
    (CUT or LINK; rapids are in the air)."""
    c = np.ascontiguousarray(center, dtype=np.float64).reshape(-1, 3)
    mv = np.asarray(move).reshape(-1)
    if mv.shape[0] != c.shape[0]:
        raise ValueError(f"center and move: expected the same length, got {c.shape[0]} and {mv.shape[0]}")
    swept = np.zeros(c.shape[0], dtype=bool)
    if c.shape[0] > 1:
        swept[1:] = (mv[1:] == CUT) | (mv[1:] == LINK)
    return c, swept

def ball_centres(center: np.ndarray, move: np.ndarray, *, max_step_mm: float) -> np.ndarray:
    """Ball centres sampled along the CUT and LINK moves of a path.

    center : (N, 3) float64 mm, the ball centres of the path points;
    move : (N,) uint8 move codes (the move into each point).
    A move into point i (CUT or LINK, i >= 1) from point i - 1 of length L is
    split into n = max(1, ceil(L / max_step_mm)) equal steps; its start is
    emitted only when the previous move was not swept (it is the end of the
    previous swept move otherwise). Returns (M, 3) float64 mm.
    """
    if not max_step_mm > 0:
        raise ConfigError(f"sweep spacing: expected > 0 mm, got {max_step_mm!r}")
    c, swept = _swept_moves(center, move)
    seg = np.flatnonzero(swept)
    if seg.size == 0:
        return np.zeros((0, 3))
    a = c[seg - 1]
    d = c[seg] - a
    length = np.linalg.norm(d, axis=1)
    n = np.maximum(1, np.ceil(length / max_step_mm)).astype(np.int64)
    with_start = (~swept[seg - 1]).astype(np.int64)
    counts = n + with_start
    owner = np.repeat(np.arange(seg.size), counts)
    k = run_offsets(counts) + np.repeat(1 - with_start, counts)
    t = k / n[owner]
    return a[owner] + t[:, None] * d[owner]


def sweep_balls(
    centres: np.ndarray, *, radius_mm: float, origin_mm: tuple[float, float], shape: tuple[int, int], resolution: float
) -> np.ndarray:
    """Lower envelope of balls on a pixel grid (Taichi kernel).

    centres : (M, 3) float64 mm (rows with NaN/inf are skipped); returns
    (H, W) float32 mm, NaN where no ball reaches.
    """
    from .kernels import sweep as ksweep

    if not radius_mm > 0:
        raise ConfigError(f"tool.radius_mm: expected > 0, got {radius_mm!r}")
    runtime.ensure_init()
    cen = np.ascontiguousarray(centres, dtype=np.float64).reshape(-1, 3)
    finite = np.isfinite(cen).all(axis=1)
    if not finite.all():
        log.warning("sweep: %d ball centres are not finite and are skipped", int((~finite).sum()))
        cen = np.ascontiguousarray(cen[finite])
    h, w = int(shape[0]), int(shape[1])
    out = np.full((h, w), ksweep.EMPTY, dtype=np.float32)
    if cen.shape[0] and h and w:
        args = (cen, float(radius_mm), float(origin_mm[0]), float(origin_mm[1]), float(resolution), out,
                np.empty(w), np.empty(h))
        if runtime.is_gpu():  # a thread per ball, atomic minima
            ksweep.sweep_balls(*args)
        else:  # a thread per band of rows, plain minima
            start, balls = _bands(cen, float(radius_mm), float(origin_mm[1]), float(resolution), h)
            ksweep.sweep_bands(*args, ksweep.BAND_ROWS, start, balls, runtime.loop_rep())
    out[out >= np.float32(ksweep.EMPTY)] = np.nan
    return out


def _bands(cen: np.ndarray, radius: float, y0: float, res: float, h: int) -> tuple[np.ndarray, np.ndarray]:
    """The balls that may reach each band of ``kernels.sweep.BAND_ROWS`` rows: (band_start (n_bands + 1,) int64,
    band_balls int32), band by band, each ball's rows as the kernel bounds them, one row wider each side."""
    return _bands_of(cen[:, 1] - radius, cen[:, 1] + radius, y0, res, h)


def _bands_of(ylo: np.ndarray, yhi: np.ndarray, y0: float, res: float, h: int) -> tuple[np.ndarray, np.ndarray]:
    """The items (rows of a table) whose y range [ylo, yhi] (mm) may reach each band of ``BAND_ROWS`` rows:
    (band_start (n_bands + 1,) int64, band_items int32), one row wider each side than the kernels' bounds."""
    from .kernels import sweep as ksweep

    band = ksweep.BAND_ROWS
    n_bands = -(-h // band)
    flo = np.clip(np.floor((ylo - y0) * res - 0.5) - 2.0, -1.0, float(h))
    fhi = np.clip(np.ceil((yhi - y0) * res - 0.5) + 2.0, -1.0, float(h))
    r_lo = np.maximum(flo.astype(np.int64), 0)
    r_hi = np.minimum(fhi.astype(np.int64), h - 1)
    b_lo = r_lo // band
    count = np.where(r_hi >= r_lo, r_hi // band - b_lo + 1, 0)
    pair_band = concat_ranges(b_lo, count)
    pair_item = np.repeat(np.arange(ylo.shape[0], dtype=np.int32), count)
    order = np.argsort(pair_band.astype(np.uint32 if n_bands > 65535 else np.uint16), kind="stable")  # radix sort
    start = np.zeros(n_bands + 1, dtype=np.int64)
    np.cumsum(np.bincount(pair_band, minlength=n_bands), out=start[1:])
    return start, np.ascontiguousarray(pair_item[order])


def segments(center: np.ndarray, move: np.ndarray, *, radius_mm: float) -> np.ndarray:
    """The swept segments of a path as the capsule kernels read them (``kernels.sweep.SEG_COLUMNS``).

    center : (N, 3) float64 mm; move : (N,) uint8. One row per CUT or LINK move into point i
    (i >= 1), from ball centre i - 1 (A) to ball centre i (B); rapids are not swept. Returns
    (M, 21) float64: A, B, the unit xy direction (ux, uy; (1, 0) without xy length), the xy
    length, sin and cos of the elevation, the gate's reach E_A, E_B past each end, the outer
    directions u_in - u_out of the turns at A and at B (zero at a free end), and 1 / ux, 1 / uy
    (0 where they are within 1e-12 of zero).

    The gate of a segment is where its capsule can be the lowest of the whole path's. Take a
    pixel, X the lowest swept point above it, and s, d the pixel's coordinates from A along and
    across the segment's xy direction, a = sqrt(R^2 - d^2), w = s - a sin. If X's nearest path
    point is inside segment k, X lies on k's cylinder with its foot at t = w / cos: w in
    [0, L_xy]. If it is a vertex V between segments "in" and "out", q = X - V has |q| = R,
    q.u_in >= 0 >= q.u_out, so q.(u_in - u_out) >= 0 (X is on the outer side of the turn) and
    eta = q.u in [-R |du|, R |du|] along either segment (du = u_out - u_in). Along a segment of
    elevation phi, with s - s_V = a sin(psi) (q_z = -a cos(psi)), eta = a sin(psi - phi), so
    |w - w_V| = a |sin(psi) - sin(phi)| <= |eta| (1 + |sin|) / cos =: E (for |psi - phi| <= pi/2
    it is at most |eta| (1 + |sin|); beyond, a <= |eta| / cos and it is at most a (1 + |sin|)).
    The gate is d^2 <= R^2 and w in [0, L_xy], or |w| <= E_A with the lowest point of ball A on
    the outer side of A's turn, or, where B is a free end (no turn there), |w - L_xy| <= E_B: V's
    zone lies in the gate of the segment after V, which has V as its A (the segment before V
    has the same ball V, which the one after evaluates with the same bits, so it leaves V's
    zone out). A path's first and last ball, ends next to a rapid, a zero-length or a vertical
    segment (cos < ``CMIN``: its capsule is its two balls), get E = 2 R and no side: their
    whole ball.
    """
    from .kernels import sweep as ksweep

    if not radius_mm > 0:
        raise ConfigError(f"tool.radius_mm: expected > 0, got {radius_mm!r}")
    c, swept = _swept_moves(center, move)
    swept[1:] &= np.isfinite(c[1:]).all(axis=1) & np.isfinite(c[:-1]).all(axis=1)
    seg = np.flatnonzero(swept)
    out = np.zeros((seg.size, ksweep.SEG_COLUMNS))
    if seg.size == 0:
        return out
    r = float(radius_mm)
    a, b = c[seg - 1], c[seg]
    d = b - a
    length = np.linalg.norm(d, axis=1)
    lxy = np.hypot(d[:, 0], d[:, 1])
    flat = lxy > 0.0
    ux = np.where(flat, d[:, 0] / np.where(flat, lxy, 1.0), 1.0)
    uy = np.where(flat, d[:, 1] / np.where(flat, lxy, 1.0), 0.0)
    real = length > 0.0
    u = np.where(real[:, None], d / np.where(real, length, 1.0)[:, None], 0.0)
    cs = np.where(real, lxy / np.where(real, length, 1.0), 0.0)
    steady = real & (cs >= ksweep.CMIN)  # a capsule with its cylinder
    # the vertex between segment j and j + 1 (consecutive points, both with their cylinder)
    joined = (seg[1:] == seg[:-1] + 1) & steady[1:] & steady[:-1]
    du = np.linalg.norm(u[1:] - u[:-1], axis=1)
    tilt = (1.0 + np.abs(u[:, 2])) / np.where(steady, cs, 1.0)  # (1 + |sin|) / cos of each segment
    e_a = np.full(seg.size, 2.0 * r)
    e_b = np.full(seg.size, 2.0 * r)
    e_a[1:] = np.where(joined, np.minimum(2.0 * r, r * du * tilt[1:]), 2.0 * r)
    e_b[:-1] = np.where(joined, np.minimum(2.0 * r, r * du * tilt[:-1]), 2.0 * r)
    n_v = np.where(joined[:, None], u[:-1] - u[1:], 0.0)
    out[1:, 13:16] = n_v
    out[:-1, 16:19] = n_v
    for col, comp in ((19, ux), (20, uy)):
        big = np.abs(comp) > 1e-12
        out[:, col] = np.where(big, 1.0 / np.where(big, comp, 1.0), 0.0)
    out[:, 0:3] = a
    out[:, 3:6] = b
    out[:, 6] = ux
    out[:, 7] = uy
    out[:, 8] = lxy
    out[:, 9] = u[:, 2]
    out[:, 10] = cs
    out[:, 11] = e_a
    out[:, 12] = e_b
    return out


def sweep_segments(
    seg: np.ndarray, *, radius_mm: float, origin_mm: tuple[float, float], shape: tuple[int, int], resolution: float,
    into: np.ndarray | None = None,
) -> np.ndarray:
    """Exact lower envelope of the capsules of ``seg`` (:func:`segments`) on a pixel grid (Taichi kernel).

    Returns (H, W) float32 mm, NaN where no capsule reaches. ``into``: an earlier result on the
    same grid (float32, NaN where unreached), lowered by these segments instead of starting empty
    (adding a few curves to a swept path costs only their own segments).
    """
    from .kernels import sweep as ksweep

    h, w = int(shape[0]), int(shape[1])
    if into is None:
        out = np.full((h, w), ksweep.EMPTY, dtype=np.float32)
    else:
        if into.shape != (h, w):
            raise ValueError(f"into: expected shape {(h, w)}, got {into.shape}")
        out = np.where(np.isnan(into), np.float32(ksweep.EMPTY), into).astype(np.float32)
    lower_segments(out, seg, radius_mm=radius_mm, origin_mm=origin_mm, resolution=resolution)
    out[out >= np.float32(ksweep.EMPTY)] = np.nan
    return out


def lower_segments(out: np.ndarray, seg: np.ndarray, *, radius_mm: float, origin_mm: tuple[float, float],
                   resolution: float, tiles: np.ndarray | None = None) -> np.ndarray:
    """Lower ``out`` ((H, W) float32 mm, ``kernels.sweep.EMPTY`` where nothing reaches yet, C-contiguous) in place by
    the capsules of ``seg`` (:func:`segments`); returns ``out``. :func:`sweep_segments` without the NaN conversions,
    for a caller that keeps an image from sweep to sweep (:class:`PathSweep`). tiles : (ceil(H / T), ceil(W / T))
    uint8, T = ``RESWEEP_TILE``: lower only the pixels of the nonzero tiles (on the CPU; a GPU lowers all)."""
    from .kernels import sweep as ksweep

    if not radius_mm > 0:
        raise ConfigError(f"tool.radius_mm: expected > 0, got {radius_mm!r}")
    if out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError("out: expected a C-contiguous float32 image")
    runtime.ensure_init()
    seg = np.ascontiguousarray(seg, dtype=np.float64).reshape(-1, ksweep.SEG_COLUMNS)
    h, w = out.shape
    if seg.shape[0] and h and w:
        args = (seg, float(radius_mm), float(origin_mm[0]), float(origin_mm[1]), float(resolution), out,
                np.empty(w), np.empty(h))
        with runtime.kernel_settings():  # float64 in the order written: the twin's bits
            if runtime.is_gpu():  # a thread per segment, atomic minima
                ksweep.sweep_capsules(*args)
            else:  # a thread per band of rows (or columns), plain minima
                by_rows = np.abs(seg[:, 6]) >= np.abs(seg[:, 7])  # kernels.sweep.row_major
                bands = []
                for pick, lo_col, o, n in ((by_rows, 1, origin_mm[1], h), (~by_rows, 0, origin_mm[0], w)):
                    idx = np.flatnonzero(pick).astype(np.int32)
                    lo = np.minimum(seg[idx, lo_col], seg[idx, lo_col + 3]) - radius_mm
                    hi = np.maximum(seg[idx, lo_col], seg[idx, lo_col + 3]) + radius_mm
                    start, items = _bands_of(lo, hi, float(o), float(resolution), n)
                    bands += [start, np.ascontiguousarray(idx[items])]
                flags = _NO_FLAGS if tiles is None else np.ascontiguousarray(tiles, dtype=np.uint8)
                ksweep.sweep_capsule_bands(*args, ksweep.BAND_ROWS, *bands, runtime.loop_rep(), flags, RESWEEP_TILE,
                                           tiles is not None)
    return out


#: pixels per side of the tiles :class:`PathSweep` sweeps again
RESWEEP_TILE = 8


_NO_FLAGS = np.zeros((1, 1), dtype=np.uint8)  # the band sweep's tile flags when it sweeps every pixel

def _row_keys(seg: np.ndarray) -> np.ndarray:
    """A 64-bit hash of every row's bits ((M,) uint64): equal rows, equal keys (a match is then checked bit for bit)."""
    bits = np.ascontiguousarray(seg, dtype=np.float64).view(np.uint64)
    mult = (np.arange(1, bits.shape[1] + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)) | np.uint64(1)
    with np.errstate(over="ignore"):
        return np.bitwise_xor.reduce(bits * mult, axis=1)


def _in_rows(seg: np.ndarray, table: np.ndarray, *, seg_keys: np.ndarray | None = None,
             table_keys: np.ndarray | None = None) -> np.ndarray:
    """(M,) bool: row i of ``seg`` equals (bit for bit) some row of ``table``. seg_keys, table_keys: their
    :func:`_row_keys` when the caller has them."""
    out = np.zeros(seg.shape[0], dtype=bool)
    if seg.shape[0] == 0 or table.shape[0] == 0:
        return out
    tk = _row_keys(table) if table_keys is None else table_keys
    order = np.argsort(tk, kind="stable")
    tk = tk[order]
    k = _row_keys(seg) if seg_keys is None else seg_keys
    pos = np.minimum(np.searchsorted(tk, k), tk.shape[0] - 1)
    cand = tk[pos] == k
    # rows of equal key are compared bit for bit (a key shared by different rows counts as no match: swept again)
    i = np.flatnonzero(cand)
    same = np.all(seg[i].view(np.uint64) == table[order[pos[i]]].view(np.uint64), axis=1)
    out[i[same]] = True
    return out


def _reach_tiles(seg: np.ndarray, radius_mm: float, origin_mm: tuple[float, float], resolution: float,
                 shape: tuple[int, int], tile: int) -> tuple[np.ndarray, ...]:
    """The tile range (rows t0..t1, columns u0..u1, inclusive, (M,) int64 each) of the pixels each capsule of ``seg``
    may lower: the bounding box of its gate's slab (s in the range the kernels' ``_span`` allows for any a, |d| <=
    R, with their slack) within its bounding box widened by R, two pixels wider each side."""
    from .kernels import sweep as ksweep

    h, w = shape
    r = float(radius_mm)
    slack = 2.0 * ksweep.GATE_SLACK
    ux, uy, lxy, sn = seg[:, 6], seg[:, 7], seg[:, 8], seg[:, 9]
    free_b = np.all(seg[:, 16:19] == 0.0, axis=1)
    v0 = -seg[:, 11] - slack + np.minimum(0.0, r * sn)
    v1 = np.maximum(np.maximum(lxy, seg[:, 11]), lxy + np.where(free_b, seg[:, 12], 0.0)) + slack + np.maximum(0.0, r * sn)
    rr = r + slack
    out = []
    for lo_col, o, n, along, across in ((1, origin_mm[1], h, uy, ux), (0, origin_mm[0], w, ux, uy)):
        box_lo = np.minimum(seg[:, lo_col], seg[:, lo_col + 3]) - r
        box_hi = np.maximum(seg[:, lo_col], seg[:, lo_col + 3]) + r
        slab_lo = seg[:, lo_col] + np.minimum(v0 * along, v1 * along) - rr * np.abs(across)
        slab_hi = seg[:, lo_col] + np.maximum(v0 * along, v1 * along) + rr * np.abs(across)
        lo, hi = np.maximum(box_lo, slab_lo), np.minimum(box_hi, slab_hi)
        p_lo = np.clip(np.floor((lo - o) * resolution - 0.5) - 2.0, 0.0, float(n - 1)).astype(np.int64)
        p_hi = np.clip(np.ceil((hi - o) * resolution - 0.5) + 2.0, 0.0, float(n - 1)).astype(np.int64)
        out += [p_lo // tile, np.maximum(p_hi, p_lo) // tile]
    return tuple(out)


class PathSweep:
    """The exact sweep of a path kept as the path changes: :meth:`update` sweeps again only where it changed.

    ``image`` is (H, W) float32 mm with ``kernels.sweep.EMPTY`` where nothing reaches (:meth:`machined`
    gives the NaN form), always the sweep of exactly the capsule rows ``seg`` (:func:`segments`),
    bit for bit: every pixel holds the minimum over the rows that reach it. A new path's rows are
    compared with the last ones bit for bit (a row whose gate changed with its neighbours counts as
    changed). The pixels where a removed row may have been the minimum are emptied
    (``kernels.sweep.erase_capsules``), the added rows are swept in, and every kept row that may reach
    an emptied pixel's tile of ``RESWEEP_TILE`` pixels is swept again on those tiles only
    (``kernels.sweep.sweep_capsule_bands`` on its tiles; a minimum is idempotent: a row swept again changes no pixel
    it had lowered already).
    """

    def __init__(self, zm: ZMap, seg: np.ndarray, *, radius_mm: float):
        from .kernels import sweep as ksweep

        self.origin_mm, self.shape, self.resolution = zm.origin_mm, tuple(zm.shape), zm.resolution
        self.radius_mm = float(radius_mm)
        self.seg = np.ascontiguousarray(seg, dtype=np.float64)
        self._keys: np.ndarray | None = None  # _row_keys of seg, made at the first update
        self.image = np.full(self.shape, ksweep.EMPTY, dtype=np.float32)
        self.n_swept = 0  # rows swept so far, the first sweep included
        self._lower(self.seg)

    def _lower(self, seg: np.ndarray, flags: np.ndarray | None = None) -> None:
        lower_segments(self.image, seg, radius_mm=self.radius_mm, origin_mm=self.origin_mm, resolution=self.resolution,
                       tiles=flags)
        self.n_swept += int(seg.shape[0])

    def update(self, seg: np.ndarray) -> None:
        """Make ``image`` the sweep of the rows ``seg`` ((M, SEG_COLUMNS) float64) instead of the last ones."""
        from .kernels import sweep as ksweep

        seg = np.ascontiguousarray(seg, dtype=np.float64)
        old_keys = _row_keys(self.seg) if self._keys is None else self._keys
        new_keys = _row_keys(seg)
        removed = self.seg[~_in_rows(self.seg, seg, seg_keys=old_keys, table_keys=new_keys)]
        added = ~_in_rows(seg, self.seg, seg_keys=new_keys, table_keys=old_keys)
        self.seg, self._keys = seg, new_keys
        if removed.shape[0]:
            t = RESWEEP_TILE
            h, w = self.shape
            flags = np.zeros((-(-h // t), -(-w // t)), dtype=np.uint8)
            runtime.ensure_init()
            with runtime.kernel_settings():  # the values as the sweep rounded them
                ksweep.erase_capsules(np.ascontiguousarray(removed), self.radius_mm, float(self.origin_mm[0]),
                                      float(self.origin_mm[1]), float(self.resolution), self.image, np.empty(w),
                                      np.empty(h), flags, t)
            # the new rows that may reach an emptied pixel's tile: a summed-area table of the flagged tiles
            sat = np.zeros((flags.shape[0] + 1, flags.shape[1] + 1), dtype=np.int64)
            sat[1:, 1:] = np.cumsum(np.cumsum(flags, axis=0, dtype=np.int64), axis=1)
            s0, s1, v0, v1 = _reach_tiles(seg, self.radius_mm, self.origin_mm, self.resolution, self.shape, t)
            hits = (sat[s1 + 1, v1 + 1] - sat[s0, v1 + 1] - sat[s1 + 1, v0] + sat[s0, v0] > 0) & ~added
            if hits.any():  # the rows kept, on the emptied tiles only
                self._lower(np.ascontiguousarray(seg[hits]), flags=flags)
        if added.any():
            self._lower(np.ascontiguousarray(seg[added]))

    def machined(self) -> np.ndarray:
        """The image in :func:`sweep_segments`' form: (H, W) float32 mm, NaN where no capsule reaches (a new array)."""
        from .kernels import sweep as ksweep

        out = self.image.copy()
        out[out >= np.float32(ksweep.EMPTY)] = np.nan
        return out


def sweep(zm: ZMap, toolpath: Toolpath, *, radius_mm: float, spacing_px: float = 0.5, method: str = "capsules",
          into: np.ndarray | None = None) -> np.ndarray:
    """Machined height image of a path on the Z-map's pixel grid.

    method "capsules" (the default): the exact envelope of the ball swept along every CUT and
    LINK move (:func:`segments`, :func:`sweep_segments`); ``into`` lowers an earlier image of
    the same grid instead of starting empty. method "balls": the ball centres sampled at most
    ``spacing_px / zm.resolution`` mm apart (:func:`ball_centres`, :func:`sweep_balls`; no
    ``into``). Returns (H, W) float32 mm, NaN where no ball reaches.
    """
    return _sweep(zm, toolpath, radius_mm=radius_mm, spacing_px=spacing_px, method=method, into=into)[0]


METHODS = ("capsules", "balls")


def _sweep(zm: ZMap, toolpath: Toolpath, *, radius_mm: float, spacing_px: float, method: str = "capsules",
           into: np.ndarray | None = None) -> tuple[np.ndarray, int, int]:
    """(image, ball positions, segments) of a sweep (see :func:`sweep`)."""
    if method not in METHODS:
        raise ConfigError(f"sweep method: expected one of {', '.join(METHODS)}, got {method!r}")
    if method == "balls":
        if not spacing_px > 0:
            raise ConfigError(f"evaluation.sweep_spacing_px: expected > 0, got {spacing_px!r}")
        if into is not None:
            raise ConfigError("sweep: into= needs method 'capsules'")
        cen = ball_centres(toolpath.center, toolpath.move, max_step_mm=spacing_px / zm.resolution)
        img = sweep_balls(cen, radius_mm=radius_mm, origin_mm=zm.origin_mm, shape=zm.shape,
                          resolution=zm.resolution)
        return img, int(cen.shape[0]), 0
    seg = segments(toolpath.center, toolpath.move, radius_mm=radius_mm)
    img = sweep_segments(seg, radius_mm=radius_mm, origin_mm=zm.origin_mm, shape=zm.shape, resolution=zm.resolution,
                         into=into)
    return img, capsule_balls(toolpath.move, int(seg.shape[0])), int(seg.shape[0])


def capsule_balls(move: np.ndarray, n_segments: int) -> int:
    """The ball positions of an exact sweep of ``n_segments`` capsule rows of a path with these move codes ((N,)
    uint8): each row's end ball, and the first ball of every run of swept moves (``VerifyResult.n_balls``)."""
    mv = np.asarray(move).reshape(-1)
    swept = np.zeros(mv.shape[0] + 1, dtype=bool)
    swept[2:] = (mv[1:] == CUT) | (mv[1:] == LINK)
    return int(n_segments) + int(np.count_nonzero(swept[1:] & ~swept[:-1]))


def interior_mask(mask: np.ndarray, *, min_distance_px: float) -> np.ndarray:
    """Mask pixels whose distance to the mask border is at least ``min_distance_px``.

    The distance (px) is from the pixel centre to the nearest pixel centre
    outside the mask (the exact EDT, ``tpath.distance_field``); the outside
    of the image counts as outside the mask. A mask pixel next to the
    background is 1 px from the border.
    """
    from .distance import distance_field

    m = np.pad(np.asarray(mask, dtype=bool), 1, constant_values=False)
    dist = distance_field(~m)[1:-1, 1:-1]
    return m[1:-1, 1:-1] & (dist >= min_distance_px)


def scallop_interior(zm: ZMap, step_mm: float) -> np.ndarray:
    """(H, W) bool: the pixels whose scallop :func:`assess` measures with ``step_mm`` (those at least a step
    from the mask's border; the band along the surface's edge is left out)."""
    return _interior(zm, step_mm * zm.resolution)


def _interior(zm: ZMap, min_distance_px: float) -> np.ndarray:
    """:func:`interior_mask` of the Z-map's mask, kept on the ZMap (the region path and both
    benchmarks are checked against the same Z-map and step)."""
    cached = getattr(zm, "_interior_cache", None)
    if cached is not None and cached[0] is zm.mask and cached[1] == min_distance_px:
        return cached[2]
    interior = interior_mask(zm.mask, min_distance_px=min_distance_px)
    zm._interior_cache = (zm.mask, min_distance_px, interior)  # type: ignore[attr-defined]
    return interior


def check(
    zm: ZMap,
    toolpath: Toolpath,
    *,
    radius_mm: float,
    scallop_mm: float,
    step_mm: float,
    spacing_px: float = 0.5,
    gradient_xy: tuple[np.ndarray, np.ndarray] | None = None,
    reference: np.ndarray | None = None,
    method: str = "capsules",
) -> VerifyResult:
    """Scallop and gouge check of a path against the Z-map design surface.

    radius_mm : ball radius R; scallop_mm : the planned scallop height h;
    step_mm : the side step ds, which sets the interior (mask pixels at least
    ``step_mm * zm.resolution`` px from the mask border, where a boundary pass
    may legitimately leave more); spacing_px : ball sample spacing (px);
    gradient_xy : the Z-map's (gx, gy), (H, W) mm/mm, when the caller has
    them (computed here otherwise); reference : (H, W) float mm, the surface
    the scallop is measured against (``tpath.reach``: what the ball can
    reach) instead of the Z-map; the gouge is always measured against the Z-map;
    method : "capsules" (exact, the default) or "balls" (sampled
    ``spacing_px`` apart), see :func:`sweep`.
    """
    machined, n_balls, n_segments = _sweep(zm, toolpath, radius_mm=radius_mm, spacing_px=spacing_px, method=method)
    return assess(zm, machined, scallop_mm=scallop_mm, step_mm=step_mm, gradient_xy=gradient_xy, n_balls=n_balls,
                  n_segments=n_segments, reference=reference)


def assess(
    zm: ZMap,
    machined: np.ndarray,
    *,
    scallop_mm: float,
    step_mm: float,
    gradient_xy: tuple[np.ndarray, np.ndarray] | None = None,
    n_balls: int = 0,
    n_segments: int = 0,
    reference: np.ndarray | None = None,
    normal: bool = False,
    normal_from_mm: float = -np.inf,
) -> VerifyResult:
    """The scallop and gouge of a machined height image ((H, W) float32 mm on the Z-map's grid, NaN or
    ``kernels.sweep.EMPTY`` where no ball reaches; :func:`sweep`, :class:`PathSweep`) against the Z-map, as
    :func:`check` reports them: one pass of ``kernels.assess.assess_rows`` (its numpy twin is
    ``tpath._reference.assess_reference``, the same bits).

    ``check`` is ``assess`` of its own sweep: a sweep made elsewhere (the scallop loop's last one, on
    the same pixel grid) gives the same numbers without sweeping again. reference : as in :func:`check`.
    normal : also the image of the scallop along the normal (``VerifyResult.normal_scallop``), on the
    pixels whose vertical gap exceeds ``normal_from_mm`` (-inf elsewhere; the normal scallop is never
    above the vertical gap, so ``normal_from_mm = h`` keeps every pixel above h).
    gradient_xy is read as float32 (the Z-map's own, ``tpath.inclination``).
    """
    from .arrays import mask_u8
    from .kernels import assess as ka
    from .kernels import sweep as ksweep

    design = np.ascontiguousarray(zm.z, dtype=np.float32)
    shape = design.shape
    if machined.shape != shape:
        raise ValueError(f"machined: expected shape {shape}, got {machined.shape}")
    interior = _interior(zm, step_mm * zm.resolution)
    gx, gy = gradient(design, zm.mask, resolution=zm.resolution) if gradient_xy is None else gradient_xy
    ref = design if reference is None else np.ascontiguousarray(reference, dtype=np.float32)
    out = np.empty(shape, dtype=np.float32)
    scallop = np.empty(shape, dtype=np.float32)
    ns = np.empty(shape if normal else (1, 1), dtype=np.float64)
    stats = np.empty((shape[0], ka.STATS))
    runtime.ensure_init()
    with runtime.kernel_settings():  # float64 in numpy's order: the twin's bits
        ka.assess_rows(np.ascontiguousarray(machined, dtype=np.float32), design, ref, mask_u8(zm.mask),
                       mask_u8(interior), np.ascontiguousarray(gx, dtype=np.float32),
                       np.ascontiguousarray(gy, dtype=np.float32), np.float32(ksweep.EMPTY), out, scallop, ns,
                       int(normal), float(normal_from_mm), stats)
    machined = out
    reached_rows = stats[:, ka.N_REACHED] > 0
    gouge_min = float(stats[reached_rows, ka.GOUGE_MIN].min()) if reached_rows.any() else 0.0
    inner_rows = stats[:, ka.N_INNER] > 0
    if inner_rows.any():
        st = stats[inner_rows]
        max_scallop_v = float("nan") if st[:, ka.NAN_VERTICAL].any() else float(st[:, ka.MAX_VERTICAL].max())
        max_scallop = float("nan") if st[:, ka.NAN_NORMAL].any() else float(st[:, ka.MAX_NORMAL].max())
    else:
        max_scallop_v = max_scallop = float("nan")
    max_gouge = max(0.0, -gouge_min)
    uncut = float(stats[:, ka.UNCUT].sum()) * zm.pixel_area_mm2
    log.info(
        "verify: max scallop %.4f mm (vertical %.4f), max gouge %.5f mm, uncut %.2f mm^2",
        max_scallop,
        max_scallop_v,
        max_gouge,
        uncut,
    )
    return VerifyResult(
        machined=machined,
        scallop=scallop,
        interior=interior,
        max_scallop_mm=max_scallop,
        max_scallop_vertical_mm=max_scallop_v,
        max_gouge_mm=max_gouge,
        uncut_area_mm2=uncut,
        scallop_limit_mm=float(scallop_mm),
        n_balls=n_balls,
        n_segments=n_segments,
        normal_scallop=ns if normal else None,
    )
