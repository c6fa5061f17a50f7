"""Distance field (SPEC 2.6): exact separable EDT, jump flooding, Roberts boundary.

Bounds reached (x64 CPU, the cases below):

- ``method="exact"``: bit for bit ``np.float32(scipy.ndimage.distance_transform_edt(~seeds))``
  (max abs error 0 px) on every case, and the nearest-seed index is a
  nearest seed (its distance equals scipy's).
- ``method="jfa"`` (edge seeds, JFA+2, then steps of 1 until stable): the
  stated bound, asserted everywhere, is 0.5 px. Reached here: exact up to
  float32 rounding (< 1e-4 px) on the smooth bands, random disks and random
  points at 97 to 517 px a side, 0.028 px (2 pixels wrong) on the 1024^2
  smooth band; ``JFA_REACHED_PX`` asserts those. Over 1024^2 to 4096^2 smooth
  bands and random disks the worst seen was 0.031 px. For comparison, plain
  JFA reaches 9 px on filled random disks when every seed pixel is flooded,
  0.34 px from edge seeds only, and JFA+2 0.26 px.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy import ndimage

from tpath import _reference as ref
from tpath import runtime
from tpath.distance import _jfa, boundary_pixels, distance_field, nearest_seed, resolve_method

JFA_BOUND_PX = 0.5
JFA_REACHED_PX = {"band_1024": 0.03}  # other cases: 1e-4 (float32 rounding)


@pytest.fixture(scope="module", autouse=True)
def _taichi():
    runtime.ensure_init()


def scipy_edt(seeds):
    return ndimage.distance_transform_edt(~seeds).astype(np.float32)


# --------------------------------------------------------------------------- seed images
def smooth_band(h, w):
    y, x = np.mgrid[0:h, 0:w]
    c = h / 2 + 0.2 * h * np.sin(2 * np.pi * x / w * 1.5)
    return np.abs(y - c) < 0.03 * h + 1


def random_disks(h, w, n=40, seed=0):
    rng = np.random.default_rng(seed)
    s = np.zeros((h, w), bool)
    y, x = np.ogrid[0:h, 0:w]
    for _ in range(n):
        cy, cx = rng.uniform(0, h), rng.uniform(0, w)
        r = rng.uniform(0.005, 0.04) * min(h, w) + 0.5
        s |= (y - cy) ** 2 + (x - cx) ** 2 < r * r
    return s


def random_points(h, w, p=0.001, seed=1):
    s = np.random.default_rng(seed).random((h, w)) < p
    s[h // 3, w // 3] = True
    return s


CASES = {
    "band_256": lambda: smooth_band(256, 256),
    "band_300x517": lambda: smooth_band(300, 517),
    "disks_512": lambda: random_disks(512, 512),
    "disks_171x389": lambda: random_disks(171, 389, n=25, seed=4),
    "points_256": lambda: random_points(256, 256),
    "points_400x97": lambda: random_points(400, 97, p=0.003, seed=2),
}
JFA_CASES = {**CASES, "band_1024": lambda: smooth_band(1024, 1024)}


# --------------------------------------------------------------------------- exact
@pytest.mark.parametrize("name", sorted(CASES))
def test_exact_equals_scipy(name):
    s = CASES[name]()
    d = distance_field(s, method="exact")
    assert d.dtype == np.float32 and d.shape == s.shape
    np.testing.assert_array_equal(d, scipy_edt(s))  # bit for bit, max error 0 px


def test_exact_single_seed_is_analytic():
    h, w = 97, 131
    s = np.zeros((h, w), bool)
    s[40, 17] = True
    y, x = np.mgrid[0:h, 0:w]
    expect = np.sqrt((y - 40.0) ** 2 + (x - 17.0) ** 2).astype(np.float32)
    np.testing.assert_array_equal(distance_field(s, method="exact"), expect)
    d, idx = nearest_seed(s, method="exact")
    assert (idx == 40 * w + 17).all()
    np.testing.assert_array_equal(d, expect)


def test_exact_corner_seeds_far_distance():
    # the largest squared distances of the image: float64 envelope stays exact
    s = np.zeros((1500, 1700), bool)
    s[0, 0] = s[-1, -1] = True
    np.testing.assert_array_equal(distance_field(s, method="exact"), scipy_edt(s))


@pytest.mark.parametrize("shape", [(1, 1), (1, 57), (57, 1), (2, 300), (300, 2), (1, 4096)])
def test_exact_thin_images(shape):
    rng = np.random.default_rng(sum(shape))
    s = rng.random(shape) < 0.05
    s.flat[len(s.flat) // 2] = True
    np.testing.assert_array_equal(distance_field(s, method="exact"), scipy_edt(s))


@pytest.mark.parametrize("method", ["exact", "jfa"])
def test_all_seeds_and_no_seed(method):
    s = np.ones((33, 45), bool)
    d, idx = nearest_seed(s, method=method)
    assert (d == 0).all()
    np.testing.assert_array_equal(idx, np.arange(33 * 45, dtype=np.int32).reshape(33, 45))
    empty = np.zeros((33, 45), bool)
    d, idx = nearest_seed(empty, method=method)
    assert d.dtype == np.float32 and np.isposinf(d).all() and (idx == -1).all()
    assert distance_field(np.zeros((0, 5), bool), method=method).shape == (0, 5)


@pytest.mark.parametrize("method", ["exact", "jfa"])
@pytest.mark.parametrize("name", ["disks_171x389", "points_400x97"])
def test_nearest_seed_index_is_a_nearest_seed(method, name):
    s = CASES[name]()
    h, w = s.shape
    d, idx = nearest_seed(s, method=method)
    assert idx.dtype == np.int32 and idx.shape == s.shape
    assert s.ravel()[idx.ravel()].all()  # every index names a seed
    r, c = np.divmod(idx.astype(np.int64), w)
    y, x = np.mgrid[0:h, 0:w]
    np.testing.assert_array_equal(np.sqrt(((r - y) ** 2 + (c - x) ** 2).astype(np.float32)), d)
    np.testing.assert_allclose(d, scipy_edt(s), atol=1e-4 if method == "exact" else JFA_BOUND_PX)


def test_integer_seeds_and_views():
    s = random_points(120, 90)
    expect = scipy_edt(s)
    np.testing.assert_array_equal(distance_field(s.astype(np.int64), method="exact"), expect)
    big = np.zeros((240, 90), bool)
    big[::2] = s
    np.testing.assert_array_equal(distance_field(big[::2], method="exact"), expect)  # strided view
    np.testing.assert_array_equal(distance_field(np.asfortranarray(s), method="exact"), expect)


@settings(deadline=None, max_examples=60)
@given(
    hnp.arrays(
        np.bool_,
        hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=70),
        elements=st.booleans(),
    ),
    st.floats(0.0, 1.0),
)
def test_exact_property_equals_scipy(s, keep):
    # thin the seeds out so that large distances occur too
    rng = np.random.default_rng(s.size)
    s = s & (rng.random(s.shape) < keep)
    d = distance_field(s, method="exact")
    np.testing.assert_array_equal(d, ref.distance_field_reference(s))


# --------------------------------------------------------------------------- jfa
@pytest.mark.parametrize("name", sorted(JFA_CASES))
def test_jfa_error_bound(name):
    s = JFA_CASES[name]()
    d = distance_field(s, method="jfa")
    err = np.abs(d.astype(np.float64) - ndimage.distance_transform_edt(~s))
    assert err.max() <= JFA_BOUND_PX, err.max()
    assert err.max() <= JFA_REACHED_PX.get(name, 1e-4), err.max()
    assert (d[s] == 0).all() and (d >= scipy_edt(s) - 1e-4).all()  # never below the truth


@pytest.mark.parametrize("name", ["band_300x517", "disks_171x389", "points_400x97"])
def test_jfa_kernels_equal_numpy_twin(name):
    s = CASES[name]()
    d, idx = nearest_seed(s, method="jfa")
    rd, ridx = ref.jfa_reference(s)
    np.testing.assert_array_equal(d, rd)
    np.testing.assert_array_equal(idx, ridx)


@pytest.mark.parametrize("gpu", [False, True])
@pytest.mark.parametrize("cap", [None, 8, 60, 300])
def test_jfa_layouts_and_work_list_equal_full_passes(gpu, cap):
    # gpu=True: the GPU path (Taichi ndarrays, per-pixel step kernel) on this
    # arch; small caps switch between full passes and the work list (8: full
    # passes only), and every mix gives the twin's full-pass result
    s = CASES["disks_171x389"]()
    d0, i0 = ref.jfa_reference(s)
    d1, i1 = _jfa(s.view(np.uint8), True, gpu=gpu, cap=cap)
    np.testing.assert_array_equal(d0, d1)
    np.testing.assert_array_equal(i0, i1)


@settings(deadline=None, max_examples=25)
@given(
    hnp.arrays(np.bool_, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=40), elements=st.booleans())
)
def test_jfa_property_twin_and_bound(s):
    d, idx = nearest_seed(s, method="jfa")
    rd, ridx = ref.jfa_reference(s)
    np.testing.assert_array_equal(d, rd)
    np.testing.assert_array_equal(idx, ridx)
    if s.any():
        assert np.abs(d - scipy_edt(s)).max() <= JFA_BOUND_PX


# --------------------------------------------------------------------------- method, input checks
def test_auto_is_exact_on_cpu():
    assert resolve_method("auto") == ("jfa" if runtime.is_gpu() else "exact")
    s = CASES["points_256"]()
    np.testing.assert_array_equal(distance_field(s), distance_field(s, method=resolve_method("auto")))


@pytest.mark.parametrize(
    "bad, exc",
    [
        (np.zeros(5, bool), ValueError),
        (np.zeros((2, 3, 4), bool), ValueError),
        (np.zeros((4, 4), np.float32), TypeError),
    ],
)
def test_bad_seeds_raise(bad, exc):
    with pytest.raises(exc, match="seeds"):
        distance_field(bad)


def test_bad_method_raises():
    with pytest.raises(ValueError, match="method"):
        distance_field(np.ones((3, 3), bool), method="fast")


# --------------------------------------------------------------------------- Roberts boundary
def _random_labels(h, w, seed):
    rng = np.random.default_rng(seed)
    lab = rng.integers(-1, 3, size=(h // 8 + 1, w // 8 + 1)).astype(np.int32)
    return np.kron(lab, np.ones((8, 8), np.int32))[:h, :w].copy()


@pytest.mark.parametrize("shape, seed", [((64, 80), 0), ((1, 9), 1), ((9, 1), 2), ((2, 2), 3), ((37, 53), 4)])
def test_boundary_equals_numpy_twin(shape, seed):
    lab = _random_labels(*shape, seed)
    b = boundary_pixels(lab)
    assert b.dtype == np.bool_ and b.shape == lab.shape
    np.testing.assert_array_equal(b, ref.roberts_boundary_reference(lab))


@settings(deadline=None, max_examples=40)
@given(hnp.arrays(np.int32, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=30), elements=st.integers(-1, 2)))
def test_boundary_property_twin(lab):
    np.testing.assert_array_equal(boundary_pixels(lab), ref.roberts_boundary_reference(lab))


def test_boundary_of_a_disk_lies_on_its_edge():
    h, w = 120, 140
    y, x = np.mgrid[0:h, 0:w]
    for cy, cx, r in [(61.3, 70.6, 40.2), (60.0, 70.0, 25.0), (59.5, 69.5, 12.7)]:
        rho = np.hypot(y - cy, x - cx)
        lab = np.where(rho <= r, 7, -1).astype(np.int32)
        b = boundary_pixels(lab)
        assert b.any() and not b[lab < 0].any()
        # a boundary pixel has a pixel beyond the edge one diagonal (sqrt 2 px)
        # away, so it lies less than sqrt 2 px inside the edge; not within
        # 1 px: over 300 random disks the deepest was 1.4136 px.
        assert (rho[b] > r - np.sqrt(2.0)).all() and (rho[b] <= r).all()
        # exactly the inside pixels with a diagonal neighbour outside the disk
        # or beyond the image border
        inside = lab >= 0
        diag_out = np.zeros_like(inside)
        p = np.pad(lab < 0, 1, constant_values=True)
        for dy, dx in ((0, 0), (0, 2), (2, 0), (2, 2)):
            diag_out |= p[dy : dy + h, dx : dx + w]
        np.testing.assert_array_equal(b, inside & diag_out)
        # so the distance to the boundary pixels is the distance to the edge
        # less at most sqrt 2 px (and never more, on a disk)
        d = distance_field(b).astype(np.float64)
        e = d[inside] - (r - rho[inside])
        assert e.max() <= 1e-5 and e.min() > -np.sqrt(2.0)


def test_boundary_image_border_and_bool_mask():
    m = np.ones((6, 7), bool)
    expect = np.zeros((6, 7), bool)
    expect[[0, -1], :] = True
    expect[:, [0, -1]] = True
    np.testing.assert_array_equal(boundary_pixels(m), expect)  # a bool mask is one region
    np.testing.assert_array_equal(boundary_pixels(np.zeros((6, 7), np.int64)), expect)
    assert not boundary_pixels(np.full((6, 7), -1)).any()
    with pytest.raises(TypeError, match="labels"):
        boundary_pixels(np.zeros((4, 4), np.float64))
    with pytest.raises(ValueError, match="labels"):
        boundary_pixels(np.zeros(4, np.int32))


def _columns_numpy(seeds: np.ndarray) -> np.ndarray:
    """Row of the nearest seed in each pixel's column, ties to the lower row, NONE for a column without one."""
    from tpath.kernels.edt import NONE

    h, w = seeds.shape
    rows = np.arange(h)[:, None, None]  # pixel row
    cand = np.where(seeds[None, :, :] != 0, np.arange(h)[None, :, None], np.iinfo(np.int32).max // 4)  # seed row
    d = np.abs(cand - rows)  # (pixel row, seed row, column); the first minimum is the lower row
    best = np.take_along_axis(cand, np.argmin(d, axis=1)[:, None, :], axis=1)[:, 0, :]
    return np.where(seeds.any(axis=0)[None, :], best, NONE).astype(np.int32)


@settings(deadline=None, max_examples=40)
@given(st.integers(0, 10_000), st.integers(1, 24), st.integers(1, 40), st.sampled_from([0.0, 0.02, 0.2, 1.0]))
def test_simd_column_pass_equals_the_column_rule(seed, h, w4, p):
    # widths 4 .. 160: blocks of 8 groups with a short last block, empty and full columns
    from tpath.arrays import aligned_empty
    from tpath.distance import column_pass

    runtime.ensure_init()
    rng = np.random.default_rng(seed)
    s = (rng.random((h, 4 * w4)) < p).astype(np.uint8)
    out = aligned_empty(s.shape, np.int32)
    assert column_pass(s, out)
    assert np.array_equal(out, _columns_numpy(s))


def test_simd_column_pass_declines_what_it_cannot_read():
    from tpath.distance import column_pass

    runtime.ensure_init()
    s = np.zeros((5, 10), dtype=np.uint8)
    assert not column_pass(s, np.empty((5, 10), dtype=np.int32))  # W not a multiple of 4
    buf = np.zeros(5 * 8 + 1, dtype=np.int32)
    assert not column_pass(np.zeros((5, 8), dtype=np.uint8), buf[1:].reshape(5, 8))  # 4 bytes off a 16-byte boundary
    # and the distance field is exact either way
    for w in (10, 12):
        seeds = np.zeros((9, w), dtype=bool)
        seeds[2, 3] = seeds[7, w - 1] = True
        assert np.array_equal(distance_field(seeds, method="exact"), ref.distance_field_reference(seeds))


@settings(deadline=None, max_examples=40)
@given(st.integers(0, 10_000), st.integers(1, 12), st.integers(1, 12), st.sampled_from([0.0, 0.6, 1.0]))
def test_simd_boundary_equals_the_numpy_twin(seed, h, w4, p):
    # widths that are multiples of 4 take the SIMD kernel: image edges, short last blocks, all-labelled images
    rng = np.random.default_rng(seed)
    w = 4 * w4
    lab = np.where(rng.random((h, w)) < p, rng.integers(0, 3, (h, w)), -1).astype(np.int32)
    lab[:, : w // 2] = np.where(rng.random((h, w // 2)) < 0.9, 1, lab[:, : w // 2])
    assert np.array_equal(boundary_pixels(lab), ref.roberts_boundary_reference(lab))
    one = np.ones((h, w), dtype=np.int32)  # one region over the whole image: its boundary is the image's frame
    frame = np.ones((h, w), dtype=bool)
    frame[1:-1, 1:-1] = False
    assert np.array_equal(boundary_pixels(one), frame)


@settings(deadline=None, max_examples=30)
@given(st.integers(0, 10_000), st.integers(1, 90), st.integers(1, 90), st.floats(0.0, 30.0), st.floats(0.001, 0.2))
def test_bounded_nearest_seed_is_the_whole_transform_within_the_bound(seed, h, w, within, density):
    # every pixel within the bound: the same distance and the same seed (ties included) as the whole transform;
    # every pixel beyond it: +inf and -1
    rng = np.random.default_rng(seed)
    s = rng.random((h, w)) < density
    if seed % 3 == 0:  # lattices of seeds: many exact ties
        s = np.zeros((h, w), bool)
        s[:: 1 + seed % 7, :: 1 + seed % 5] = True
    if not s.any():
        s[h // 2, w // 2] = True
    d, idx = nearest_seed(s, method="exact")
    db, ib = nearest_seed(s, method="exact", within=within)
    y, x = np.mgrid[0:h, 0:w]
    r, c = np.divmod(idx.astype(np.int64), w)
    near = (r - y) ** 2 + (c - x) ** 2 <= within * within
    np.testing.assert_array_equal(db[near], d[near])
    np.testing.assert_array_equal(ib[near], idx[near])
    assert np.isposinf(db[~near]).all() and (ib[~near] == -1).all()


def test_bounded_nearest_seed_checks_its_bound():
    with pytest.raises(ValueError, match="within"):
        nearest_seed(np.ones((3, 3), bool), within=-1.0)


def test_bounded_distance_field_is_exact_within_the_bound():
    rng = np.random.default_rng(7)
    s = rng.random((120, 97)) < 0.003
    d = distance_field(s, method="exact")
    db = distance_field(s, method="exact", within=6.5)
    near = d <= 6.5
    np.testing.assert_array_equal(db[near], d[near])
    assert np.isposinf(db[~near]).all() and near.any() and (~near).any()
    with pytest.raises(ValueError, match="within"):
        distance_field(s, within=float("nan"))


@pytest.mark.parametrize("within", [np.inf, 1e200, 1e12, 300.0])
def test_a_bound_past_the_image_bounds_nothing(within):
    rng = np.random.default_rng(3)
    s = rng.random((40, 50)) < 0.01
    s[5, 5] = True
    d, idx = nearest_seed(s, method="exact")
    db, ib = nearest_seed(s, method="exact", within=within)
    np.testing.assert_array_equal(db, d)
    np.testing.assert_array_equal(ib, idx)
    np.testing.assert_array_equal(distance_field(s, method="exact", within=within), d)
