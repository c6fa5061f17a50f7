"""Level-set contours of labelled fields and polyline thinning (the CC curves, SPEC 2.6).

``extract_levels`` runs marching squares on pixel centres for every level of
every label in one pass over the image (Taichi kernels in
``tpath.kernels.contour``) and chains the segments into polylines.
``smooth`` takes the pixel staircase's ripple out of a level set (below).
``thin`` drops polyline points that lie within a chordal tolerance of the
chord between their kept neighbours (``tpath.kernels.polyline``).

Why level sets need smoothing: a region's boundary is a staircase of pixels,
and the distance to it from a pixel a few steps inside comes from the
staircase's outer corners, so its level sets are chains of arcs with a bump
per stair: 0.1-0.4 px high at the first curve's depth, one stair long
(2-10 px). At 0.1 mm pixels that is 0.01-0.04 mm, above the 0.005 mm
chordal tolerance, so thinning kept a vertex at every bump (every 0.5 mm
along a curve, with turns of about 7 degrees alternating left and right),
and every vertex is a block that turns C: on LinuxCNC such a block is not
blended, and the path's time went with its block count.

Conventions
-----------
- Points are (row, col) in pixel units: pixel (iy, ix) has its centre at
  (iy, ix). Crossing points are linearly interpolated along cell edges, the
  same arithmetic as ``skimage.measure.find_contours``.
- Orientation: walking along a curve, the higher field is on the left in the
  XY plane (x = column, y = row, row 0 = lowest Y). Around a maximum (the
  inside of a region's distance field) closed curves run counter-clockwise
  in XY: their signed area with x = col, y = row is positive.
  This is the direction ``skimage.measure.find_contours`` gives (its "lower
  values on the left" is meant with rows pointing down).
- Closed curves do not repeat their first point. Zero-length steps (a pixel
  exactly at a level) are removed; curves left with fewer than 2 points
  (open) or 3 points (closed) are dropped.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from . import runtime
from .arrays import concat_ranges, lanes_fit
from .errors import ConfigError, PlanningError

log = logging.getLogger(__name__)

SADDLE_RULES = {"mean": 0, "low": 1, "high": 2}
_I32_MAX = np.iinfo(np.int32).max


@dataclass(frozen=True)
class Polylines:
    """K polylines stored flat.

    Attributes
    ----------
    points : (M, 2) float64, px
        (row, col) of every vertex; polyline k is ``points[start[k]:start[k] + count[k]]``.
    start, count : (K,) int64
    closed : (K,) bool
        Closed loops do not repeat their first point.
    level : (K,) float64, px
        Level value of each curve, ``offset_px[label] + level_index * step_px[label]``.
    level_index : (K,) int32
    label : (K,) int32

    Curves are sorted by (label, level_index, position of the curve's first
    segment in row-major cell order).
    """

    points: np.ndarray
    start: np.ndarray
    count: np.ndarray
    closed: np.ndarray
    level: np.ndarray
    level_index: np.ndarray
    label: np.ndarray

    def __len__(self) -> int:
        return int(self.start.shape[0])

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    def curve(self, k: int) -> np.ndarray:
        """(count[k], 2) float64 view of curve k's points."""
        s = int(self.start[k])
        return self.points[s : s + int(self.count[k])]

    @classmethod
    def empty(cls) -> Polylines:
        return cls(
            points=np.zeros((0, 2)),
            start=np.zeros(0, np.int64),
            count=np.zeros(0, np.int64),
            closed=np.zeros(0, bool),
            level=np.zeros(0),
            level_index=np.zeros(0, np.int32),
            label=np.zeros(0, np.int32),
        )


def _check_levels_input(field, labels, step_px, offset_px, n_levels_max, saddle):
    field = np.ascontiguousarray(field, dtype=np.float32)
    labels = np.ascontiguousarray(labels, dtype=np.int32)
    if field.ndim != 2:
        raise ConfigError(f"field: expected a (H, W) array, got shape {field.shape}")
    if labels.shape != field.shape:
        raise ConfigError(f"labels: expected shape {field.shape} like field, got {labels.shape}")
    if field.shape[0] >= 2**15 or field.shape[1] >= 2**15 or field.size >= 2**30:
        raise ConfigError(f"field: at most 32767 x 32767 and 2**30 pixels, got {field.shape}")
    step_px = np.ascontiguousarray(step_px, dtype=np.float64).reshape(-1)
    offset_px = np.ascontiguousarray(offset_px, dtype=np.float64).reshape(-1)
    if step_px.shape != offset_px.shape:
        raise ConfigError(
            f"offset_px: expected {step_px.shape[0]} values like step_px, got {offset_px.shape[0]}"
        )
    if not (np.all(np.isfinite(step_px)) and np.all(step_px > 0)):
        raise ConfigError(f"step_px: expected finite values > 0, got min {np.min(step_px, initial=np.inf)}")
    if not np.all(np.isfinite(offset_px)):
        raise ConfigError("offset_px: expected finite values, got NaN or inf")
    if n_levels_max is None:
        n_max = _I32_MAX
    else:
        n_max = int(n_levels_max)
        if n_max < 0:
            raise ConfigError(f"n_levels_max: expected >= 0 or None, got {n_levels_max}")
        n_max = min(n_max, _I32_MAX)
    if saddle not in SADDLE_RULES:
        raise ConfigError(f"saddle: expected one of {', '.join(SADDLE_RULES)}, got {saddle!r}")
    return field, labels, step_px, offset_px, n_max


def _raise_bad_labels(labels: np.ndarray, n_labels: int):
    lab_min, lab_max = int(labels.min()), int(labels.max())
    if lab_min < -1:
        raise ConfigError(f"labels: expected region ids >= 0 or -1 outside, got {lab_min}")
    raise ConfigError(
        f"step_px: expected at least {lab_max + 1} values (labels go up to {lab_max}), got {n_labels}"
    )


def extract_levels(
    field,
    labels,
    *,
    step_px,
    offset_px,
    n_levels_max: int | None = None,
    saddle: str = "mean",
) -> Polylines:
    """Sub-pixel level sets of every label's levels in one pass.

    Parameters
    ----------
    field : (H, W) float32, px
        Scalar field (a region's distance field); ignored where labels == -1.
    labels : (H, W) int32
        Region id >= 0, -1 outside every region. A level set of label r is
        extracted only in cells whose four corner pixels all carry r.
    step_px, offset_px : (n_labels,) float64, px
        Levels of label r: ``offset_px[r] + i * step_px[r]``, i = 0, 1, ...;
        step_px > 0.
    n_levels_max : int, optional
        Only level indices i < n_levels_max (default: no limit).
    saddle : {"mean", "low", "high"}
        Saddle cells (diagonal corners above the level): "mean" joins the
        above corners when the mean of the four corners is above the level;
        "low"/"high" always join the low/high corners (skimage's
        ``fully_connected``, whose default is "low").

    Returns
    -------
    Polylines
        Higher field on the left of every curve in XY (x = col, y = row).
    """
    field, labels, step_px, offset_px, n_max = _check_levels_input(
        field, labels, step_px, offset_px, n_levels_max, saddle
    )
    h, w = field.shape
    if h < 2 or w < 2 or step_px.size == 0 or n_max == 0:
        if labels.size and (labels.min() < -1 or labels.max() >= step_px.shape[0]):
            _raise_bad_labels(labels, step_px.shape[0])
        return Polylines.empty()
    runtime.ensure_init()
    from .kernels import contour as kc

    inv_step = 1.0 / step_px
    cand = np.empty((h - 1, w - 1), np.int32)  # sparse: only row heads are touched
    row_cand = np.empty(h - 1, np.int32)
    row_count = np.empty(h - 1, np.int32)
    row_bad = np.empty(h - 1, np.int32)
    row_bad_label = np.empty(h - 1, np.int32)
    args = (offset_px, step_px, inv_step, n_max, cand, row_cand, row_count, row_bad, row_bad_label)
    if lanes_fit(field, labels):
        with runtime.kernel_settings(lanes=True):
            kc.count_segments_lanes()(field.reshape(h, w // 4, 4), labels.reshape(h, w // 4, 4), field, labels, *args)
    else:
        with runtime.kernel_settings():  # as the lanes: no fast math, so both passes round the levels alike
            kc.count_segments(field, labels, *args)
    if row_bad_label.any():
        _raise_bad_labels(labels, step_px.shape[0])
    if row_bad.any():
        raise ConfigError("field: expected finite values wherever labels >= 0, got NaN or inf")
    row_offset = np.zeros(h, np.int64)
    np.cumsum(row_count, out=row_offset[1:])
    n = int(row_offset[-1])
    if n == 0:
        return Polylines.empty()
    if n > _I32_MAX // 2:
        raise ConfigError(f"step_px: {n} contour segments is more than this build handles (2**30)")
    row_offset = row_offset.astype(np.int32)
    seg_cell = np.empty(n, np.int32)
    seg_level = np.empty(n, np.int32)
    seg_side = np.empty(n, np.int32)
    seg_pts = np.empty((n, 4), np.float64)
    row_written = np.empty(h - 1, np.int32)
    with runtime.kernel_settings():
        kc.emit_segments(
            field, labels, offset_px, step_px, inv_step, n_max, SADDLE_RULES[saddle],
            cand, row_cand, row_offset, row_written, seg_cell, seg_level, seg_side, seg_pts,
        )
    if not np.array_equal(row_written, row_count):
        raise PlanningError("contour kernels disagree on the segment count (count vs emit pass)")

    nxt = np.empty(n, np.int32)
    has_prev = np.zeros(n, np.int32)
    visited = np.zeros(n, np.int32)
    out_pts = np.empty((2 * n, 2), np.float64)  # n + n_open points, n_open <= n
    ch_seg = np.empty(n, np.int32)
    ch_start = np.empty(n, np.int32)
    ch_count = np.empty(n, np.int32)
    ch_closed = np.empty(n, np.int32)
    n_out = np.zeros(3, np.int32)
    kc.link_and_chain(seg_cell, seg_level, seg_side, row_offset, w - 1, nxt, has_prev, seg_pts, visited, out_pts,
                      ch_seg, ch_start, ch_count, ch_closed, n_out)
    n_open = n - int(np.count_nonzero(has_prev))
    k = int(n_out[0])
    if int(n_out[1]) != n + n_open:
        raise PlanningError("contour chaining wrote an unexpected number of points")
    out_pts = out_pts[: n + n_open]
    ch_seg = ch_seg[:k]
    cell = seg_cell[ch_seg]
    rows = cell // (w - 1)
    label = labels[rows, cell - rows * (w - 1)]
    level_index = seg_level[ch_seg]
    order = np.lexsort((ch_seg, level_index, label))
    count = ch_count[:k][order].astype(np.int64)
    old_start = ch_start[:k][order].astype(np.int64)
    start = np.zeros(k, np.int64)
    np.cumsum(count[:-1], out=start[1:])
    points = out_pts[concat_ranges(old_start, count)]
    closed = ch_closed[:k][order].astype(bool)
    label = label[order].astype(np.int32)
    level_index = level_index[order].astype(np.int32)
    if n_out[2] > 0:
        points, start, count, closed, label, level_index = _drop_repeats(
            points, start, count, closed, label, level_index
        )
    level = offset_px[label] + level_index.astype(np.float64) * step_px[label]
    log.debug("extract_levels: %d segments -> %d curves, %d points", n, len(start), len(points))
    return Polylines(points, start, count, closed, level, level_index, label)


def _drop_repeats(points, start, count, closed, label, level_index):
    """Remove zero-length steps (a corner exactly at the level) and curves left degenerate."""
    m = points.shape[0]
    if m == 0:
        return points, start, count, closed, label, level_index
    same = np.zeros(m, bool)
    same[1:] = np.all(points[1:] == points[:-1], axis=1)
    same[start] = False
    last = start + count - 1
    wrap = closed & np.all(points[last] == points[start], axis=1) & (count > 1)
    if not same.any() and not wrap.any():
        return points, start, count, closed, label, level_index
    owner = np.repeat(np.arange(start.shape[0]), count)
    keep = ~same
    for _ in range(2):  # second round: a closed curve's tail run that equals its first point
        points, owner = points[keep], owner[keep]
        count = np.bincount(owner, minlength=start.shape[0]).astype(np.int64)
        start = np.zeros_like(count)
        np.cumsum(count[:-1], out=start[1:])
        last = start + count - 1
        wrap = closed & (count > 1)
        wrap[wrap] = np.all(points[last[wrap]] == points[start[wrap]], axis=1)
        keep = np.ones(points.shape[0], bool)
        keep[last[wrap]] = False
    good = np.where(closed, count >= 3, count >= 2)
    keep_pt = good[owner]
    points = points[keep_pt]
    count, closed, label, level_index = count[good], closed[good], label[good], level_index[good]
    start = np.zeros_like(count)
    np.cumsum(count[:-1], out=start[1:])
    return points, start, count, closed, label, level_index


def _check_polylines(points, start, count, closed, ndim_pt):
    points = np.ascontiguousarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != ndim_pt:
        raise ConfigError(f"points: expected (M, {ndim_pt}) array, got shape {points.shape}")
    start = np.ascontiguousarray(start, dtype=np.int64).reshape(-1)
    count = np.ascontiguousarray(count, dtype=np.int64).reshape(-1)
    closed = np.ascontiguousarray(closed, dtype=bool).reshape(-1)
    if not (start.shape == count.shape == closed.shape):
        raise ConfigError(
            f"start, count, closed: expected equal lengths, got {start.shape[0]}, "
            f"{count.shape[0]}, {closed.shape[0]}"
        )
    if start.size and (start.min() < 0 or count.min() < 0 or (start + count).max() > points.shape[0]):
        raise ConfigError(
            f"start, count: expected polylines inside the {points.shape[0]} points, got out-of-range ones"
        )
    return points, start, count, closed


#: Laplacian smoothing of the iso-scallop level sets: passes, weight and the largest shift of a vertex (px).
#: 20 passes of weight 1/2 spread each vertex over a Gaussian of about 3.2 vertices (about 2 px), which
#: leaves 0.3 % of a ripple 6 vertices long and 14 % of one 10 long; the shift bound keeps a real corner within
#: half a pixel. On the bundled parts 12 passes gave 1-3 % more blocks; 30 passes or a shift of 1 px left a
#: scallop the closed loop no longer brought within h
SMOOTH_PASSES = 20
SMOOTH_WEIGHT = 0.5
SMOOTH_MAX_SHIFT_PX = 0.5
#: a vertex where the polyline turns by more than this over five vertices is a corner, which stays put (rad)
SMOOTH_CORNER_RAD = 1.0


def _not_corner(x: np.ndarray, s: np.ndarray, e: np.ndarray, loop: np.ndarray, corner_rad: float) -> np.ndarray:
    """(M,) float64: 0 at the vertices that stand at a corner, 1 elsewhere.

    x : (M, 2) float64 px, polylines laid end to end: polyline k is rows s[k]..e[k] ((K,) int64),
    closed where ``loop`` ((K,) bool). A vertex stands at a corner where the polyline turns by more
    than ``corner_rad`` (rad) over it and two vertices on each side, the outer two at half weight.
    """
    m = x.shape[0]
    i = np.arange(m)
    prev, nxt = i - 1, i + 1
    prev[s] = np.where(loop, e, s)
    nxt[e] = np.where(loop, s, e)
    d_in, d_out = x - x[prev], x[nxt] - x
    turn = np.arctan2(d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0], np.einsum("ij,ij->i", d_in, d_out))
    turn[(prev == i) | (nxt == i)] = 0.0  # an open polyline's ends
    # weights 1/2, 1, 1, 1, 1/2: a zig-zag's alternating turns cancel exactly, a corner's add up
    window = turn + turn[prev] + turn[nxt] + 0.5 * (turn[prev[prev]] + turn[nxt[nxt]])
    return (np.abs(window) <= corner_rad).astype(np.float64)


def smooth(points, start, count, closed, *, passes: int = SMOOTH_PASSES, weight: float = SMOOTH_WEIGHT,
           max_shift_px: float = SMOOTH_MAX_SHIFT_PX, corner_rad: float = SMOOTH_CORNER_RAD) -> np.ndarray:
    """Polylines with the pixel staircase's ripple taken out (see the module docstring).

    Parameters
    ----------
    points : (M, 2) float64, px
        Vertices of K polylines, (row, col).
    start, count : (K,) int64
        Polyline k is ``points[start[k]:start[k] + count[k]]``; polylines must not share points.
    closed : (K,) bool
        Closed polylines do not repeat their first point; they wrap around.
    passes, weight : int, float
        Each pass moves every vertex ``weight`` of the way to the midpoint of its two neighbours; the
        ends of an open polyline stay where they are.
    max_shift_px : float
        Afterwards no vertex stands farther than this from where it was (it is pulled back along its
        shift).
    corner_rad : float
        A vertex where the polyline turns by more than this over itself and two vertices on each side
        (a level set's corner on a region's medial axis; a ripple's turns cancel over five vertices)
        stays put: rounded, a corner took several blocks where it had one (on the bundled parts the
        region paths' blocks 1-6 % fewer and their time 1 % less with the corners kept).

    Returns
    -------
    (M, 2) float64 px: the smoothed vertices (points outside every polyline unchanged).
    """
    points, start, count, closed = _check_polylines(points, start, count, closed, 2)
    if not (int(passes) == passes >= 0 and 0.0 <= weight <= 1.0 and max_shift_px >= 0.0 and corner_rad >= 0.0):
        raise ConfigError(f"smooth: expected an integer passes >= 0, 0 <= weight <= 1, max_shift_px >= 0 and "
                          f"corner_rad >= 0, got {passes}, {weight}, {max_shift_px}, {corner_rad}")
    out = points.copy()
    k = count > 0
    if passes == 0 or not k.any():
        return out
    start, count, closed = start[k], count[k], closed[k]
    idx = concat_ranges(start, count)
    orig = points[idx]  # the polylines one after another: a vertex's neighbours are the rows beside it
    s = np.cumsum(count) - count  # first and last rows of each polyline in ``orig``
    e = s + count - 1
    one = count == 1
    # the neighbours of the first and last rows: around the loop on a closed polyline; an open
    # polyline's ends are their own two neighbours, so they stay put
    loop = closed & ~one
    s_nb = (np.where(loop, s + 1, s), np.where(loop, e, s))
    e_nb = (np.where(loop, e - 1, e), np.where(loop, s, e))
    x = orig.copy()
    move = weight * _not_corner(orig, s, e, loop, corner_rad)[:, None]
    nb = np.empty_like(x)
    for _ in range(int(passes)):  # row 0 is a first row: set with the others below
        nb[1:] = x[:-1]
        nb[:-1] += x[1:]
        nb[s] = x[s_nb[0]] + x[s_nb[1]]
        nb[e] = x[e_nb[0]] + x[e_nb[1]]
        x += move * (0.5 * nb - x)
    d = x - orig
    n = np.sqrt(np.einsum("ij,ij->i", d, d))
    f = np.minimum(1.0, float(max_shift_px) / np.maximum(n, 1e-300))
    out[idx] = orig + d * f[:, None]
    return out


def thin(points3d, start, count, closed, *, tolerance: float) -> np.ndarray:
    """Greedy forward chordal thinning measured in 3D.

    Parameters
    ----------
    points3d : (M, 3) float64, mm
        Vertices of K polylines.
    start, count : (K,) int64
        Polyline k is ``points3d[start[k]:start[k] + count[k]]``.
    closed : (K,) bool
        Closed polylines do not repeat their first point.
    tolerance : float, mm
        Largest distance of a dropped point from the chord between its kept
        neighbours (>= 0).

    Returns
    -------
    keep : (M,) bool
        From an anchor, the chord is extended while every point between lies
        within ``tolerance`` of it. Open polylines keep their first and last
        points; closed ones keep their first point and end the walk at it (a
        loop lying entirely within ``tolerance`` of its first point keeps only
        that point). Points outside every polyline are False.
    """
    points3d, start, count, closed = _check_polylines(points3d, start, count, closed, 3)
    tol = float(tolerance)
    if not np.isfinite(tol) or tol < 0:
        raise ConfigError(f"tolerance: expected a finite value >= 0 mm, got {tolerance}")
    keep = np.zeros(points3d.shape[0], np.int32)
    if start.size == 0 or points3d.shape[0] == 0:
        return keep.astype(bool)
    runtime.ensure_init()
    from .kernels import polyline as kp

    kp.thin_polylines(points3d, start, count, closed.astype(np.int32), tol * tol, keep, runtime.loop_rep())
    return keep.astype(bool)


def point_segment_distance(points, a, b) -> np.ndarray:
    """Euclidean distance from points to segments [a, b] (broadcasting, any dimension).

    points, a, b : (..., D) float64. Degenerate segments (a == b) give |p - a|.
    Returns (...) float64.
    """
    p = np.asarray(points, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ab = b - a
    ap = p - a
    den = np.sum(ab * ab, axis=-1)
    num = np.sum(ap * ab, axis=-1)
    t = np.clip(np.divide(num, den, out=np.zeros(np.broadcast(num, den).shape), where=den > 0), 0.0, 1.0)
    d = ap - t[..., None] * ab
    return np.sqrt(np.sum(d * d, axis=-1))


def polyline_deviation(original, start, count, closed, keep) -> np.ndarray:
    """Largest distance of each polyline's points from its thinned version.

    original : (M, D) float64; start, count, closed as in :func:`thin`;
    keep : (M,) bool. Each point is measured against the chord between the
    kept points before and after it (cyclically for closed polylines).
    Returns (K,) float64 (0 for polylines with fewer than 2 kept points' chords).
    """
    original = np.asarray(original, dtype=np.float64)
    keep = np.asarray(keep, dtype=bool)
    out = np.zeros(len(start), np.float64)
    for k, (s, n, cl) in enumerate(zip(np.asarray(start), np.asarray(count), np.asarray(closed))):
        s, n = int(s), int(n)
        if n == 0:
            continue
        kept = np.flatnonzero(keep[s : s + n])
        if kept.size == 0:
            continue
        idx = np.arange(n)
        if cl:
            ext = np.append(kept, kept[0] + n)  # wrap
        else:
            ext = kept
        j = np.searchsorted(ext, idx, side="right") - 1
        j = np.clip(j, 0, max(len(ext) - 2, 0))
        if len(ext) < 2:
            d = np.linalg.norm(original[s + idx] - original[s + ext[0] % n], axis=-1)
        else:
            pa = original[s + ext[j] % n]
            pb = original[s + ext[j + 1] % n]
            d = point_segment_distance(original[s + idx], pa, pb)
        out[k] = d.max()
    return out
