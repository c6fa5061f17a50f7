"""Level-set contours (marching squares, all levels in one pass) and chordal thinning."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage
from skimage.measure import find_contours

from tpath._reference import extract_levels_reference, thin_reference
from tpath.contours import (
    Polylines,
    extract_levels,
    point_segment_distance,
    polyline_deviation,
    smooth,
    thin,
)
from tpath.errors import ConfigError


# ----------------------------------------------------------------------------- helpers
def signed_area_xy(p: np.ndarray) -> float:
    """Shoelace area of a closed (row, col) polygon with x = col, y = row."""
    x, y = p[:, 1], p[:, 0]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def segments_of(pl: Polylines, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) end points of every segment of curve k (closing segment included)."""
    p = pl.curve(k)
    if pl.closed[k]:
        return p, np.roll(p, -1, axis=0)
    return p[:-1], p[1:]


def smooth_field(shape, sigma, seed) -> np.ndarray:
    rng = np.random.default_rng(seed)
    f = ndimage.gaussian_filter(rng.normal(size=shape), sigma)
    return (f / f.std()).astype(np.float32)


def edge_value(field: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Linear interpolation of the field along the grid edge each (row, col) point lies on."""
    f = field.astype(np.float64)
    r, c = p[:, 0], p[:, 1]
    on_row = r == np.floor(r)
    out = np.empty(len(p))
    rr, cc = r[on_row].astype(np.int64), c[on_row]
    c0 = np.minimum(np.floor(cc).astype(np.int64), f.shape[1] - 2)
    t = cc - c0
    out[on_row] = f[rr, c0] + t * (f[rr, c0 + 1] - f[rr, c0])
    rr, cc = r[~on_row], c[~on_row].astype(np.int64)
    r0 = np.minimum(np.floor(rr).astype(np.int64), f.shape[0] - 2)
    t = rr - r0
    out[~on_row] = f[r0, cc] + t * (f[r0 + 1, cc] - f[r0, cc])
    return out


def assert_same_polylines(a: Polylines, b: Polylines) -> None:
    for name in ("start", "count", "closed", "level_index", "label", "level"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.points, b.points)


# ----------------------------------------------------------------------------- exact answers
def test_plane_vertices_lie_exactly_on_the_level_lines():
    # values are multiples of 1/16, exact in float32, so interpolation is exact
    a, b, c = 0.375, 0.8125, -3.0
    rows, cols = np.mgrid[0:48, 0:64].astype(np.float64)
    field = (a * rows + b * cols + c).astype(np.float32)
    labels = np.zeros(field.shape, np.int32)
    step, off = 0.3, 0.05  # ~4 levels cross each cell
    pl = extract_levels(field, labels, step_px=[step], offset_px=[off])
    expected_levels = np.arange(int(np.ceil((field.max() - off) / step)))
    expected_levels = expected_levels[off + expected_levels * step > field.min()]
    np.testing.assert_array_equal(np.unique(pl.level_index), expected_levels)
    # one open curve per level, from border to border
    assert len(pl) == expected_levels.size and not pl.closed.any()
    assert np.all(np.diff(pl.level_index) > 0)
    for k in range(len(pl)):
        p = pl.curve(k)
        np.testing.assert_allclose(a * p[:, 0] + b * p[:, 1] + c, pl.level[k], rtol=0, atol=1e-9)
        np.testing.assert_allclose(pl.level[k], off + pl.level_index[k] * step, rtol=0, atol=0)
        for end in (p[0], p[-1]):
            assert end[0] in (0, 47) or end[1] in (0, 63)
        # higher field on the left in XY: left normal (-drow, dcol) . grad (b, a) > 0
        d = np.diff(p, axis=0)
        assert np.all(-d[:, 0] * b + d[:, 1] * a > 0)


def cone(shape=(128, 128), centre=(63.3, 64.7), radius=60.0):
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    r = np.hypot(rows - centre[0], cols - centre[1])
    labels = np.where(r < radius, 0, -1).astype(np.int32)
    field = np.where(labels >= 0, radius - r, np.nan).astype(np.float32)
    return field, labels, r


def test_cone_gives_one_closed_circle_per_level():
    field, labels, _ = cone()
    centre, radius = np.array([63.3, 64.7]), 60.0
    step, off = 7.0, 3.5
    pl = extract_levels(field, labels, step_px=[step], offset_px=[off], n_levels_max=8)
    np.testing.assert_array_equal(pl.level_index, np.arange(8))  # exactly one curve per level
    assert pl.closed.all()
    for k in range(len(pl)):
        p = pl.curve(k)
        rad = np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1])
        assert np.abs(rad - (radius - pl.level[k])).max() <= 0.05
        # closed curves do not repeat their first point; no zero-length steps
        a, b = segments_of(pl, k)
        assert np.linalg.norm(b - a, axis=1).min() > 0
        # counter-clockwise in XY around the maximum
        assert signed_area_xy(p) > 0
        np.testing.assert_allclose(signed_area_xy(p), np.pi * (radius - pl.level[k]) ** 2, rtol=1e-2)


def test_orientation_is_consistent_around_minima_too():
    _, labels, r = cone()
    bowl = np.where(labels >= 0, r, 0).astype(np.float32)  # minimum at the centre
    pl = extract_levels(bowl, labels, step_px=[6.0], offset_px=[5.0], n_levels_max=8)
    assert len(pl) == 8 and pl.closed.all()
    assert all(signed_area_xy(pl.curve(k)) < 0 for k in range(len(pl)))


def test_n_levels_max_and_empty_results():
    field, labels, _ = cone()
    assert len(extract_levels(field, labels, step_px=[7.0], offset_px=[3.5], n_levels_max=0)) == 0
    assert len(extract_levels(field, labels, step_px=[7.0], offset_px=[100.0])) == 0
    none = extract_levels(field, np.full_like(labels, -1), step_px=[7.0], offset_px=[3.5])
    assert len(none) == 0 and none.points.shape == (0, 2)
    pl = extract_levels(field, labels, step_px=[7.0], offset_px=[3.5], n_levels_max=3)
    np.testing.assert_array_equal(pl.level_index, [0, 1, 2])


# ----------------------------------------------------------------------------- skimage
def _canonical(curves):
    out = []
    for c in curves:
        if len(c) > 2 and np.array_equal(c[0], c[-1]):
            c = c[:-1]
            j = np.lexsort((c[:, 1], c[:, 0]))[0]
            out.append(("closed", np.roll(c, -j, axis=0)))
        else:
            out.append(("open", c))
    return sorted(out, key=lambda t: (t[0], len(t[1]), tuple(t[1][0])))


def _saddle_cells(field, level):
    f = field.astype(np.float64)
    m = ((f[:-1, :-1] > level) * 1 + (f[:-1, 1:] > level) * 2 + (f[1:, 1:] > level) * 4
         + (f[1:, :-1] > level) * 8)
    return int(np.count_nonzero((m == 5) | (m == 10)))


def test_matches_skimage_curve_for_curve_with_its_saddle_rule():
    field = smooth_field((90, 110), 3.0, seed=7)
    labels = np.zeros(field.shape, np.int32)
    step, off = 0.1, -2.5
    pl = extract_levels(field, labels, step_px=[step], offset_px=[off], saddle="low")
    n_saddle = 0
    for i in np.unique(pl.level_index):
        lev = off + i * step
        n_saddle += _saddle_cells(field, lev)
        ref = _canonical(find_contours(field.astype(np.float64), lev))  # fully_connected="low"
        ours = [pl.curve(k) for k in np.flatnonzero(pl.level_index == i)]
        ours = _canonical([np.vstack([c, c[:1]]) if cl else c
                           for c, cl in zip(ours, pl.closed[pl.level_index == i])])
        assert len(ours) == len(ref)
        for (ka, ca), (kb, cb) in zip(ours, ref):
            assert ka == kb and ca.shape == cb.shape  # same direction and start after rotation
            np.testing.assert_allclose(ca, cb, rtol=0, atol=1e-9)
    assert n_saddle > 0  # the comparison covered saddle cells


def test_mean_saddle_rule_keeps_skimage_vertices():
    field = smooth_field((80, 80), 2.5, seed=11)
    labels = np.zeros(field.shape, np.int32)
    step, off = 0.125, -3.0
    pl = extract_levels(field, labels, step_px=[step], offset_px=[off])  # saddle="mean"
    ref = extract_levels_reference(field, labels, step_px=[step], offset_px=[off])
    assert_same_polylines(pl, ref)
    n_saddle = 0
    for i in np.unique(pl.level_index):
        lev = off + i * step
        n_saddle += _saddle_cells(field, lev)
        sk = find_contours(field.astype(np.float64), lev)
        sk_pts = np.unique(np.vstack(sk), axis=0)
        ours = pl.points[np.repeat(pl.level_index == i, pl.count)]
        d_ours = np.abs(ours[:, None, :] - sk_pts[None]).max(-1).min(1)
        d_sk = np.abs(sk_pts[:, None, :] - ours[None]).max(-1).min(1)
        assert d_ours.max() <= 1e-6 and d_sk.max() <= 1e-6
        assert len(ours) == len(sk_pts)  # no vertex repeated, none missing
        if _saddle_cells(field, lev) == 0:  # the rules only differ in saddle cells
            sk_closed = sum(np.array_equal(c[0], c[-1]) for c in sk)
            assert int(pl.closed[pl.level_index == i].sum()) == sk_closed
    assert n_saddle > 0


# ----------------------------------------------------------------------------- labels
def two_label_problem(seed=3):
    field = smooth_field((70, 90), 3.0, seed=seed)
    labels = np.full(field.shape, -1, np.int32)
    labels[2:68, 2:45] = 0
    labels[2:68, 45:88] = 1
    labels[30:40, 20:30] = -1  # a hole
    field[labels < 0] = np.nan
    return field, labels


def test_labels_use_their_own_levels_and_never_cross():
    field, labels = two_label_problem()
    step = np.array([0.2, 0.35])
    off = np.array([-2.9, -3.1])
    pl = extract_levels(field, labels, step_px=step, offset_px=off)
    assert set(np.unique(pl.label)) == {0, 1}
    assert np.all(np.diff(pl.label) >= 0)
    np.testing.assert_array_equal(pl.level, off[pl.label] + pl.level_index * step[pl.label])
    lab = labels
    for k in range(len(pl)):
        a, b = segments_of(pl, k)
        mid = 0.5 * (a + b)
        r, c = np.floor(mid[:, 0]).astype(int), np.floor(mid[:, 1]).astype(int)
        for dr, dc in ((0, 0), (0, 1), (1, 0), (1, 1)):
            assert np.all(lab[r + dr, c + dc] == pl.label[k])
        p = pl.curve(k)
        assert np.all((p[:, 0] == np.floor(p[:, 0])) | (p[:, 1] == np.floor(p[:, 1])))
        np.testing.assert_allclose(edge_value(field, p), pl.level[k], rtol=0, atol=1e-9)
    # the same answer as each label on its own
    for r_lab in (0, 1):
        alone = extract_levels(field, np.where(labels == r_lab, labels, -1), step_px=step, offset_px=off)
        sel = pl.label == r_lab
        assert alone.count.tolist() == pl.count[sel].tolist()
        np.testing.assert_array_equal(alone.points, pl.points[np.repeat(sel, pl.count)])


def test_one_level_per_label_with_a_huge_step():
    # the way the coverage pass asks for a single extra level per blob
    field, labels = two_label_problem(seed=4)
    off = np.array([0.3, -0.4])
    pl = extract_levels(field, labels, step_px=[1e12, 1e12], offset_px=off)
    ref = extract_levels_reference(field, labels, step_px=[1e12, 1e12], offset_px=off)
    assert_same_polylines(pl, ref)
    assert len(pl) > 0 and np.all(pl.level_index == 0)
    np.testing.assert_array_equal(pl.level, off[pl.label])


def test_deterministic_ordering():
    field, labels = two_label_problem(seed=5)
    kw = dict(step_px=[0.25, 0.5], offset_px=[-3.0, -3.0])
    a = extract_levels(field, labels, **kw)
    b = extract_levels(field.copy(), labels.copy(), **kw)
    assert_same_polylines(a, b)
    key = np.lexsort((a.level_index, a.label))
    np.testing.assert_array_equal(key, np.arange(len(a)))


@settings(max_examples=25, deadline=None)
@given(
    h=st.integers(2, 40),
    w=st.integers(2, 40),
    seed=st.integers(0, 2**31 - 1),
    quantise=st.booleans(),
    saddle=st.sampled_from(["mean", "low", "high"]),
)
def test_kernel_equals_twin(h, w, seed, quantise, saddle):
    rng = np.random.default_rng(seed)
    field = ndimage.gaussian_filter(rng.normal(size=(h, w)), rng.uniform(0.5, 3.0)).astype(np.float32)
    if quantise:  # corners exactly on a level: zero-length steps must go
        field = (np.round(field * 16) / 16).astype(np.float32)
    blocks = rng.integers(-1, 3, size=(h // 6 + 1, w // 6 + 1))
    labels = np.kron(blocks, np.ones((6, 6), int))[:h, :w].astype(np.int32)
    step = rng.uniform(0.02, 0.4, 3)
    off = rng.uniform(-1.0, 0.0, 3)
    if quantise:
        step, off = np.full(3, 0.0625), np.full(3, -1.0)
    a = extract_levels(field, labels, step_px=step, offset_px=off, saddle=saddle)
    b = extract_levels_reference(field, labels, step_px=step, offset_px=off, saddle=saddle)
    assert_same_polylines(a, b)
    # no zero-length steps, closed curves never repeat their first point
    for k in range(len(a)):
        p, q = segments_of(a, k)
        assert np.all(np.any(p != q, axis=1))


def test_bad_inputs_raise_config_errors():
    field, labels, _ = cone()
    with pytest.raises(ConfigError, match="step_px"):
        extract_levels(field, labels, step_px=[0.0], offset_px=[1.0])
    with pytest.raises(ConfigError, match="step_px"):
        extract_levels(field, labels + 1, step_px=[1.0], offset_px=[1.0])
    with pytest.raises(ConfigError, match="labels"):
        extract_levels(field, labels[:-1], step_px=[1.0], offset_px=[1.0])
    with pytest.raises(ConfigError, match="offset_px"):
        extract_levels(field, labels, step_px=[1.0], offset_px=[1.0, 2.0])
    bad = field.copy()
    bad[64, 64] = np.nan
    with pytest.raises(ConfigError, match="field"):
        extract_levels(bad, labels, step_px=[1.0], offset_px=[1.0])
    with pytest.raises(ConfigError, match="saddle"):
        extract_levels(field, labels, step_px=[1.0], offset_px=[1.0], saddle="middle")


# ----------------------------------------------------------------------------- smoothing
def _staircase_levels(levels):
    # level sets of the exact distance to the boundary pixels of a digitised disc (radius 60 px): each
    # stair of the boundary leaves a bump on them
    n, c, radius = 160, (79.3, 80.6), 60.0
    yy, xx = np.mgrid[:n, :n]
    disc = (yy - c[0]) ** 2 + (xx - c[1]) ** 2 <= radius**2
    boundary = disc & ~ndimage.binary_erosion(disc)
    d = ndimage.distance_transform_edt(~boundary).astype(np.float32)
    d[~disc] = -1.0
    labels = np.where(disc, 0, -1).astype(np.int32)
    return c, [extract_levels(d, labels, step_px=[1000.0], offset_px=[lev]) for lev in levels]


def test_smoothing_takes_the_staircase_ripple_out_of_a_level_set():
    # thinned to 0.05 px, a true circle of radius r needs 2 pi r / sqrt(8 r 0.05) vertices; the raw level
    # sets keep 1.3-3.2 times that (a vertex per bump), the smoothed ones at most 1.15 times, turn one way
    # only (a convex curve), stay within half a pixel of the raw vertices and shrink by less than 0.15 px
    c, pls = _staircase_levels([5.0, 9.0, 20.0])
    for pl in pls:
        assert pl.start.shape == (1,) and pl.closed[0]
        p = pl.points
        q = smooth(p, pl.start, pl.count, pl.closed)
        assert np.linalg.norm(q - p, axis=1).max() <= 0.5 + 1e-12
        r_p, r_q = (np.hypot(x[:, 0] - c[0], x[:, 1] - c[1]).mean() for x in (p, q))
        assert 0.0 < r_p - r_q < 0.15
        ideal = 2 * np.pi * r_p / np.sqrt(8 * r_p * 0.05)
        kept = [thin(np.c_[x, np.zeros(len(x))], pl.start, pl.count, pl.closed, tolerance=0.05).sum() for x in (p, q)]
        assert kept[0] > 1.3 * ideal and kept[1] <= 1.15 * ideal
        d = np.diff(np.r_[q, q[:1]], axis=0)  # every edge, the closing one too
        heading = np.arctan2(d[:, 1], d[:, 0])
        turn = np.angle(np.exp(1j * (np.roll(heading, -1) - heading)))  # at every vertex, the wrap too
        assert (turn > 0).all() or (turn < 0).all()


def test_smoothing_keeps_a_level_sets_corners():
    # a square's corners (a level set's medial-axis corners) stay where they are, so thinning keeps one
    # vertex for each instead of a rounded corner's several; its sides stay straight
    side = np.linspace(0.0, 20.0, 29)[:-1]
    sq = np.concatenate([np.c_[side, np.zeros(28)], np.c_[np.full(28, 20.0), side],
                         np.c_[20.0 - side, np.full(28, 20.0)], np.c_[np.zeros(28), 20.0 - side]])
    q = smooth(sq, [0], [112], [True])
    for corner in (0, 28, 56, 84):
        np.testing.assert_array_equal(q[corner], sq[corner])
    on_side = np.minimum.reduce([np.abs(q[:, 0]), np.abs(q[:, 1]), np.abs(q[:, 0] - 20.0), np.abs(q[:, 1] - 20.0)])
    np.testing.assert_allclose(on_side, 0.0, atol=1e-12)
    keep = thin(np.c_[q, np.zeros(112)], [0], [112], [True], tolerance=0.01)
    np.testing.assert_array_equal(np.flatnonzero(keep), [0, 28, 56, 84])


def test_smoothing_keeps_lines_open_ends_and_other_points():
    # vertices of a straight line stay on it, an open polyline's ends stay put, points outside every
    # polyline are untouched, and no pass gives the input back
    rng = np.random.default_rng(4)
    t = np.sort(rng.uniform(0.0, 30.0, 40))
    line = np.stack([2.0 + 0.6 * t, -1.0 + 0.8 * t], axis=1)
    bumpy = np.stack([np.arange(25.0), 0.3 * (-1.0) ** np.arange(25)], axis=1)
    pts = np.concatenate([line, [[99.0, 99.0]], bumpy])
    start, count, closed = [0, 41], [40, 25], [False, False]
    q = smooth(pts, start, count, closed)
    off_line = (q[:40, 0] - 2.0) * 0.8 - (q[:40, 1] + 1.0) * 0.6
    np.testing.assert_allclose(off_line, 0.0, atol=1e-12)
    for i in (0, 39, 41, 65):
        np.testing.assert_array_equal(q[i], pts[i])
    np.testing.assert_array_equal(q[40], pts[40])
    assert np.abs(q[48:59, 1]).max() < 0.01  # the zig-zag flattened away from the ends
    same = smooth(pts, start, count, closed, passes=0)
    np.testing.assert_array_equal(same, pts)
    assert same is not pts
    for bad in ({"weight": 1.5}, {"passes": 2.5}, {"corner_rad": -1.0}, {"max_shift_px": -0.1}):
        with pytest.raises(ConfigError, match="smooth"):
            smooth(pts, start, count, closed, **bad)


def test_smoothing_short_polylines_and_a_rippled_square():
    # one point, an open pair and an empty polyline stay put, and so does a closed triangle (every
    # vertex a corner); a square of side 20 px, a vertex every pixel, with a zig-zag of 0.1 px along its
    # sides: the corners stay (and the vertex beside each, within a corner's window), the zig-zag
    # flattens to a fifth or less five vertices and more from them and grows nowhere
    pts = np.array([[5.0, 5.0], [0.0, 0.0], [1.0, 2.0], [0.0, 0.0], [4.0, 0.0], [2.0, 3.0]])
    np.testing.assert_array_equal(smooth(pts, [0, 1, 3, 3], [1, 2, 0, 3], [True, False, False, True]), pts)
    t = np.arange(20.0)
    wig = 0.1 * (-1.0) ** np.arange(20) * (np.arange(20) > 0)
    sq = np.concatenate([np.c_[t, wig], np.c_[20.0 - wig, t], np.c_[20.0 - t, 20.0 - wig], np.c_[wig, 20.0 - t]])
    q = smooth(sq, [0], [80], [True])
    for corner in (0, 20, 40, 60):
        np.testing.assert_array_equal(q[corner], sq[corner])
    off = np.minimum.reduce([np.abs(q[:, 1]), np.abs(q[:, 0] - 20.0), np.abs(q[:, 1] - 20.0), np.abs(q[:, 0])])
    far = np.abs(((np.arange(80) + 10) % 20) - 10) >= 5
    assert off[far].max() <= 0.02 and off.max() <= 0.1 + 1e-12


# ----------------------------------------------------------------------------- thinning
def test_straight_polyline_collapses_to_its_end_points():
    t = np.linspace(0.0, 1.0, 101)
    p = np.stack([3 + 10 * t, -2 + 5 * t, 1 + 2 * t], axis=1)
    keep = thin(p, [0], [101], [False], tolerance=1e-9)
    np.testing.assert_array_equal(np.flatnonzero(keep), [0, 100])


def test_circle_keeps_few_points_within_tolerance():
    n, radius, tol = 3000, 40.0, 0.01
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    p = np.stack([radius * np.cos(th), radius * np.sin(th), 0.1 * np.sin(3 * th)], axis=1)
    keep = thin(p, [0], [n], [True], tolerance=tol)
    assert keep[0]
    dev = polyline_deviation(p, [0], [n], [True], keep)
    assert dev[0] <= tol
    ideal = np.pi / np.arccos(1 - tol / radius)  # fewest chords of sagitta tol
    assert ideal <= keep.sum() <= 1.15 * ideal


def test_thin_small_cases():
    p = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1e-3, 0], [9, 9, 9], [9, 9, 9.001], [9, 9.001, 9]])
    keep = thin(p, [0, 3], [2, 3], [False, True], tolerance=0.1)
    # open polyline of 2 points keeps both; a loop within tolerance of its first point keeps it alone;
    # point 2 belongs to no polyline
    np.testing.assert_array_equal(keep, [True, True, False, True, False, False])
    assert thin(np.zeros((0, 3)), [], [], [], tolerance=0.1).shape == (0,)
    with pytest.raises(ConfigError, match="tolerance"):
        thin(p, [0], [2], [False], tolerance=-1.0)
    with pytest.raises(ConfigError, match="start, count"):
        thin(p, [5], [3], [False], tolerance=0.1)


@settings(max_examples=40, deadline=None)
@given(
    counts=st.lists(st.integers(0, 40), min_size=1, max_size=6),
    seed=st.integers(0, 2**31 - 1),
    tol=st.floats(1e-3, 3.0),
    closed_bits=st.integers(0, 63),
)
def test_thin_kernel_equals_twin_and_respects_tolerance(counts, seed, tol, closed_bits):
    rng = np.random.default_rng(seed)
    count = np.array(counts, np.int64)
    start = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
    closed = np.array([(closed_bits >> k) & 1 == 1 for k in range(len(count))])
    p = np.cumsum(rng.normal(size=(int(count.sum()), 3)), axis=0)
    keep = thin(p, start, count, closed, tolerance=tol)
    np.testing.assert_array_equal(keep, thin_reference(p, start, count, closed, tolerance=tol))
    assert np.all(polyline_deviation(p, start, count, closed, keep) <= tol)
    for s, n, cl in zip(start, count, closed):
        if n:
            assert keep[s] and (cl or keep[s + n - 1])


def test_point_segment_distance():
    a, b = np.array([0.0, 0, 0]), np.array([2.0, 0, 0])
    p = np.array([[1.0, 1, 0], [-1, 0, 0], [3, 0, 4], [1, 0, 0]])
    np.testing.assert_allclose(point_segment_distance(p, a, b), [1.0, 1.0, np.sqrt(17), 0.0])
    np.testing.assert_allclose(point_segment_distance(p, a, a), np.linalg.norm(p, axis=1))


def test_coverage_kernels_equal_numpy_twins():
    from scipy import ndimage

    from tpath._reference import bilinear_reference, blob_reach_reference
    from tpath.curves import bilinear_many
    from tpath.distance import nearest_seed
    from tpath.kernels import coverage

    rng = np.random.default_rng(11)
    h, w = 60, 80
    labels = np.where(rng.random((h, w)) < 0.9, (np.arange(w)[None, :] >= 40).astype(np.int32) + np.zeros((h, 1), np.int32), -1)
    labels = labels.astype(np.int32)

    blobs, nb = ndimage.label(rng.random((h, w)) < 0.02)
    blobs = blobs.astype(np.int32) - 1  # 0-based, -1: none
    d, flat = nearest_seed(blobs >= 0)
    region = rng.integers(0, 2, nb).astype(np.int32)
    reach = rng.uniform(2, 10, nb)
    ext = np.empty((h, w), np.int32)
    coverage.blob_reach(d, flat, blobs, labels, region, reach, float(reach.max()), ext)
    want = blob_reach_reference(d, flat, blobs, labels, region, reach)
    assert np.array_equal(ext, want)
    assert (ext >= 0).sum() > 0
    # "far" only skips pixels beyond every reach: any bound at or above the largest gives the same image
    coverage.blob_reach(d, flat, blobs, labels, region, reach, 1e9, ext)
    assert np.array_equal(ext, want)

    imgs = [rng.normal(size=(h, w)).astype(np.float32) for _ in range(3)]
    imgs[0][5, 7] = np.nan  # a neighbour of zero weight is never read
    rows = np.concatenate([rng.uniform(-1, h, 500), [4.0, 5.0]])
    cols = np.concatenate([rng.uniform(-1, w, 500), [7.0, 8.0]])
    got = bilinear_many(imgs, rows, cols)
    want = bilinear_reference(imgs, rows, cols)
    keep = np.isfinite(want[0])
    assert keep[-2:].all() and keep.sum() >= 495
    for g, v in zip(got, want):
        assert np.allclose(g[keep], v[keep], rtol=0, atol=1e-12)


@settings(deadline=None, max_examples=40)
@given(st.integers(0, 10_000), st.integers(1, 70), st.integers(1, 70), st.floats(0.002, 0.05), st.booleans())
def test_coverage_from_the_seeds_equals_the_rule_on_the_exact_edt(seed, h, w, density, f32_dist):
    """uncovered_near decides as the rule does on scipy's exact distances (float32-rounded or float64)."""
    from scipy import ndimage

    from tpath._reference import uncovered_reference
    from tpath.curves import _uncovered_near

    rng = np.random.default_rng(seed)
    seeds = rng.random((h, w)) < density
    seeds[rng.integers(0, h), rng.integers(0, w)] = True
    labels = np.where(rng.random((h, w)) < 0.9, rng.integers(0, 3, (h, w)), -1).astype(np.int32)
    step = rng.uniform(1.0, 30.0, 3)
    field = rng.uniform(0.0, 20.0, (h, w)).astype(np.float32)
    got = _uncovered_near(seeds, labels, field, step, f32_dist=f32_dist)
    d = ndimage.distance_transform_edt(~seeds)
    want = uncovered_reference(d.astype(np.float32) if f32_dist else d, field, labels, step)
    np.testing.assert_array_equal(got, want)


@settings(deadline=None, max_examples=40)
@given(st.integers(0, 10_000), st.integers(1, 90), st.integers(1, 90), st.integers(0, 60), st.floats(0.05, 0.6))
def test_recheck_equals_the_rule_on_the_exact_edt(seed, h, w, n_vertices, uncovered_frac):
    """The grid re-check leaves uncovered exactly the pixels the rule leaves on scipy's float64 distances."""
    from scipy import ndimage

    from tpath._reference import uncovered_reference
    from tpath.curves import _recheck

    rng = np.random.default_rng(seed)
    labels = np.where(rng.random((h, w)) < 0.9, rng.integers(0, 3, (h, w)), -1).astype(np.int32)
    step = rng.uniform(1.0, 30.0, 3)
    field = rng.uniform(0.0, 20.0, (h, w)).astype(np.float32)
    uncovered = (labels >= 0) & (rng.random((h, w)) < uncovered_frac)
    rows = rng.uniform(-2.0, h + 1.0, n_vertices)  # some off the image: clipped to its border
    cols = rng.uniform(-2.0, w + 1.0, n_vertices)
    got = _recheck(uncovered, labels, field, rows, cols, step)
    if n_vertices == 0:
        np.testing.assert_array_equal(got, uncovered)
        return
    seeds = np.zeros((h, w), bool)
    seeds[np.clip(np.rint(rows), 0, h - 1).astype(int), np.clip(np.rint(cols), 0, w - 1).astype(int)] = True
    want = uncovered & uncovered_reference(ndimage.distance_transform_edt(~seeds), field, labels, step)
    np.testing.assert_array_equal(got, want)
    assert got.dtype == bool and got.shape == uncovered.shape


@settings(deadline=None, max_examples=200)
@given(st.floats(0.0, 3000.0), st.booleans())
def test_squared_distance_limits_are_the_last_integer_inside(t, f32_dist):
    from tpath.curves import _d2_limits

    lim = int(_d2_limits(np.array([t]), f32_dist=f32_dist)[0])

    def dist(d2):
        d = np.sqrt(np.float64(d2))
        return np.float64(np.float32(d)) if f32_dist else d

    assert lim >= 0 and dist(lim) <= t < dist(lim + 1)


@settings(deadline=None, max_examples=30)
@given(st.integers(0, 10_000), st.integers(2, 12), st.integers(1, 12), st.integers(1, 4), st.sampled_from([3, 2**31 - 1]),
       st.booleans())
def test_simd_candidate_scan_equals_the_scalar_scan(seed, h, w4, n_lab, n_max, holes):
    # every output of the count pass: candidate lists, counts, non-finite and bad-label tallies
    from tpath import runtime
    from tpath.kernels import contour as kc

    runtime.ensure_init()
    rng = np.random.default_rng(seed)
    w = 4 * w4
    field = (rng.random((h, w)) * 6.0).astype(np.float32)
    labels = rng.integers(-1, n_lab, (h, w)).astype(np.int32)
    labels[:, : w // 2] = 0  # wide runs of one label, as in a region image
    if holes:
        field[rng.random((h, w)) < 0.05] = np.nan
        field[rng.random((h, w)) < 0.02] = np.inf
        labels[rng.random((h, w)) < 0.02] = n_lab + 3  # out of range
        labels[rng.random((h, w)) < 0.02] = -7
    step = rng.uniform(0.3, 2.0, n_lab)
    step[-1] = 1e12 if n_lab > 1 else step[-1]  # one level per label, as for the uncovered blobs
    off = rng.uniform(0.0, 1.0, n_lab)

    def bufs():
        return (np.zeros((h - 1, w - 1), np.int32),) + tuple(np.zeros(h - 1, np.int32) for _ in range(4))

    one, lanes = bufs(), bufs()
    with runtime.kernel_settings():
        kc.count_segments(field, labels, off, step, 1.0 / step, n_max, *one)
    with runtime.kernel_settings(lanes=True):
        kc.count_segments_lanes()(field.reshape(h, w4, 4), labels.reshape(h, w4, 4), field, labels, off, step,
                                  1.0 / step, n_max, *lanes)
    for a, b in zip(one[1:], lanes[1:]):
        assert np.array_equal(a, b)
    for r in range(h - 1):
        assert np.array_equal(one[0][r, : one[1][r]], lanes[0][r, : lanes[1][r]])
