"""Partitioning (Eq. 5, Fig. 10): group count, equal-width windows, islands, merging."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import grid_zmap
from tpath.inclination import differentials
from tpath.regions import creases, group_count, partition


def test_group_count_eq5():
    assert group_count(0.0, 0.0, 0.4) == 1
    assert group_count(0.1, 0.5, 0.4) == 1
    assert group_count(0.1, 0.5000001, 0.4) == 2
    assert group_count(0.0, 1.3, 0.4) == 4


def test_tilted_plane_is_one_region_with_exact_beta():
    zm, X, Y = grid_zmap(lambda X, Y: 0.5 * X)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    labels, tab = partition(d.theta, zm.mask, epsilon=0.4, resolution=zm.resolution, min_region_area_mm2=1.0, step_mm=1.9)
    assert len(tab) == 1 and np.all(labels[zm.mask] == 0)
    assert abs(tab["beta_rad"][0] - math.atan(0.5)) < 1e-5
    assert tab["pixel_count"][0] == zm.mask.sum()
    assert abs(tab["step_px"][0] - 10 * 1.9 * math.cos(math.atan(0.5))) < 1e-3


def test_c0_ridge_splits_flanks_of_equal_inclination():
    # a C0 roof: both flanks have the same inclination, so only the crease keeps them apart
    zm, X, Y = grid_zmap(lambda X, Y: 5.0 - 0.8 * np.abs(X - 10.0) + 0.02 * Y, xlim=(0, 20), ylim=(0, 20))
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    cr = creases(zm.z, zm.mask, resolution=zm.resolution, angle_rad=0.26)
    assert np.array_equal(np.nonzero(cr.any(axis=0))[0], [99, 100])  # the two columns beside x = 10
    labels, tab = partition(
        d.theta, zm.mask, epsilon=0.4, resolution=zm.resolution, min_region_area_mm2=3.0, step_mm=1.9, crease=cr
    )
    for r in tab:
        assert r["theta_max_rad"] - r["theta_min_rad"] <= 0.4 + 1e-6
    # the two flanks are different regions: the ridge column separates them
    left = labels[:, 20]
    right = labels[:, -20]
    assert len(set(left)) == 1 and len(set(right)) == 1 and left[0] != right[0]


def test_dome_groups_are_equal_width_and_bounded():
    rs = 15.0
    zm, X, Y = grid_zmap(
        lambda X, Y: np.sqrt(np.maximum(rs**2 - (X - 10) ** 2 - (Y - 10) ** 2, 0)),
        mask_fn=lambda X, Y: (X - 10) ** 2 + (Y - 10) ** 2 < 12.5**2,
        xlim=(-5.0, 25.0),
        ylim=(-5.0, 25.0),
    )
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    th = d.theta[zm.mask]
    eps = 0.3
    # specks of a few pixels where rounding puts a pixel across a window edge merge away
    labels, tab = partition(d.theta, zm.mask, epsilon=eps, resolution=zm.resolution, min_region_area_mm2=1.0, step_mm=1.9)
    k = math.ceil((th.max() - th.min()) / eps)
    assert len(np.unique(tab["group_id"])) == k
    for r in tab:
        assert r["theta_max_rad"] - r["theta_min_rad"] <= (th.max() - th.min()) / k + 0.02  # merged specks
        sel = labels == r["region_id"]
        assert abs(np.mean(d.theta[sel].astype(np.float64)) - r["theta_mean_rad"]) < 1e-9
    # each group is an annulus: one island per group
    assert len(tab) == k


def test_a_small_piece_apart_joins_the_nearest_region():
    # two large regions and, in the gap between them, a detached speck of a third inclination nearer the right one
    theta = np.full((30, 60), 0.1, np.float32)
    theta[:, 40:] = 0.9
    theta[10:13, 31:34] = 0.5
    mask = np.zeros_like(theta, bool)
    mask[:, :20] = mask[:, 40:] = True
    mask[10:13, 31:34] = True
    labels, tab = partition(theta, mask, epsilon=0.3, resolution=1.0, min_region_area_mm2=20.0, step_mm=1.0)
    assert len(tab) == 2
    assert labels[11, 32] == labels[0, 59] != labels[0, 0]
    assert tab["beta_rad"][labels[11, 32]] == pytest.approx(0.9, abs=1e-6)  # the group (and B) of the region it joined
    assert tab["pixel_count"][labels[11, 32]] == 20 * 30 + 9
    # with no large region to join, a piece apart stays a region of its own
    labels, tab = partition(theta, mask & (np.arange(60) > 25), epsilon=0.3, resolution=1.0,
                            min_region_area_mm2=1000.0, step_mm=1.0)
    assert len(tab) == 2


def test_ball_creases_keep_a_ridge_between_wide_flanks_and_drop_facet_edges():
    from tpath.regions import ball_creases

    mask = np.ones((80, 120), bool)
    crease = np.zeros_like(mask)
    crease[:, 40:42] = True  # a ridge: flanks 40 and 38+ px wide
    rough = np.zeros_like(mask)
    rough[:, 90::6] = rough[::6, 90:] = True  # facets 5 px across beyond x = 90
    rough[:, 90:92] = True
    got = ball_creases(crease | rough, mask, min_flank_px=20.0)
    np.testing.assert_array_equal(got, crease)
    np.testing.assert_array_equal(ball_creases(crease | rough, mask, min_flank_px=0.0), crease | rough)
    # flanks as wide as asked keep their edges (the one-pixel facet along the image's last row included)
    np.testing.assert_array_equal(ball_creases(crease | rough, mask, min_flank_px=2.0), crease | rough)


def test_small_islands_merge_into_the_longest_neighbour():
    theta = np.full((40, 40), 0.1, np.float32)
    theta[:, 20:] = 0.9  # two big regions
    theta[5:7, 5:7] = 0.9  # a 4-pixel speck inside the left one
    mask = np.ones_like(theta, bool)
    labels, tab = partition(theta, mask, epsilon=0.4, resolution=1.0, min_region_area_mm2=10.0, step_mm=1.0)
    assert len(tab) == 2
    assert labels[5, 5] == labels[0, 0]
    assert tab["theta_max_rad"][labels[0, 0]] > 0.85  # the merged speck widens its theta range, reported


@settings(deadline=None, max_examples=40)
@given(st.integers(0, 10_000), st.integers(2, 50), st.integers(2, 50), st.floats(2.0, 60.0), st.sampled_from([0.03, 0.35]))
def test_merge_small_equals_its_whole_image_twin(seed, h, w, min_px, gaps):
    # many islands of all sizes, some touching only diagonally, some on the image border; with many gaps, small
    # islands with no neighbour that join the nearest region across the gap
    from scipy import ndimage

    from tpath._reference import merge_small_reference
    from tpath.islands import islands
    from tpath.regions import merge_small

    rng = np.random.default_rng(seed)
    f = ndimage.uniform_filter(rng.normal(size=(h, w)), 3)
    v = np.digitize(f, np.quantile(f, [0.25, 0.5, 0.75])).astype(np.int32)
    v[rng.random((h, w)) < gaps] = -1
    lab, grp, area = islands(v, with_area=True)
    want = merge_small_reference(lab, grp, min_pixels=min_px)
    for got in (merge_small(lab, grp, min_pixels=min_px), merge_small(lab, grp, min_pixels=min_px, areas=area)):
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
    # with_map: each island's new label, the one its pixels now carry
    new, _g, island_region = merge_small(lab, grp, min_pixels=min_px, areas=area, with_map=True)
    np.testing.assert_array_equal(new, want[0])
    on = lab >= 0
    np.testing.assert_array_equal(island_region[lab[on]], new[on])


def test_crease_kernel_equals_numpy_twin():
    from tpath._reference import creases_reference

    rng = np.random.default_rng(3)
    z = np.cumsum(rng.normal(size=(40, 50)), axis=1).astype(np.float32) * 0.05
    mask = rng.random((40, 50)) < 0.85
    got = creases(z, mask, resolution=5.0, angle_rad=0.3)
    want = creases_reference(z, mask, 5.0, 0.3)
    # float32 atan in the kernel: only jumps within rounding of the threshold may differ
    assert (got != want).sum() <= 2


@pytest.mark.parametrize("angle", [0.05, 0.3, 1.2])
def test_differentials_give_the_creases_of_the_numpy_twin_and_the_same_derivatives(angle):
    from tpath._reference import creases_reference

    rng = np.random.default_rng(4)
    z = np.cumsum(rng.normal(size=(40, 50)), axis=1).astype(np.float32) * 0.05
    z[:, 25:] += np.float32(0.8) * np.arange(25, dtype=np.float32)[None, :]  # a ridge line
    mask = rng.random((40, 50)) < 0.85
    plain = differentials(z, mask, resolution=5.0)
    both = differentials(z, mask, resolution=5.0, crease_angle_rad=angle)
    assert plain.crease is None and both.crease.dtype == bool
    want = creases_reference(z, mask, 5.0, angle)
    assert want.any() and not want.all()
    # float32 atan in the kernel: only jumps within rounding of the threshold may differ
    assert (both.crease != want).sum() <= 2
    np.testing.assert_array_equal(creases(z, mask, resolution=5.0, angle_rad=angle), both.crease)
    for name in ("gx", "gy", "theta", "mean_curvature"):
        np.testing.assert_array_equal(getattr(both, name), getattr(plain, name))
    with pytest.raises(ValueError, match="crease_angle_rad"):
        differentials(z, mask, resolution=5.0, crease_angle_rad=2.0)


@pytest.mark.parametrize("h,w,sigma", [(1, 1, 2.0), (1, 40, 3.0), (37, 1, 3.0), (5, 9, 6.0), (13, 30, 1.0), (64, 7, 4.0)])
def test_smoothing_kernel_equals_numpy_twin_on_narrow_images(h, w, sigma):
    """Images narrower than the box, and strips cut short by the padding: the fused walks still match the twin."""
    from tpath._reference import smooth_theta_reference
    from tpath.regions import smooth_theta

    rng = np.random.default_rng(h * 100 + w)
    theta = rng.uniform(0.0, 1.2, (h, w)).astype(np.float32)
    mask = rng.random((h, w)) < 0.85
    mask[0, 0] = True
    theta[~mask] = np.nan
    got = smooth_theta(theta, mask, sigma_px=sigma)
    want = smooth_theta_reference(theta, mask, sigma_px=sigma)
    assert np.array_equal(np.isnan(got), ~mask)
    assert np.max(np.abs(got[mask] - want[mask])) < 2e-6


@pytest.mark.parametrize("barrier", [False, True])
def test_smoothing_kernel_equals_numpy_twin(barrier):
    from tpath._reference import smooth_theta_reference
    from tpath.regions import smooth_theta

    rng = np.random.default_rng(5)
    theta = rng.uniform(0.0, 1.2, (70, 90)).astype(np.float32)
    mask = rng.random((70, 90)) < 0.9
    theta[~mask] = np.nan
    bar = (rng.random((70, 90)) < 0.05) & mask if barrier else None
    got = smooth_theta(theta, mask, sigma_px=3.0, barrier=bar)
    want = smooth_theta_reference(theta, mask, sigma_px=3.0, barrier=bar)
    assert np.array_equal(np.isnan(got), ~mask)
    assert np.max(np.abs(got[mask] - want[mask])) < 2e-6
    if bar is not None:  # barrier pixels keep their own value
        assert np.array_equal(got[bar], theta[bar])


def test_label_stats_equal_numpy():
    from tpath.label_stats import bin_values, label_stats

    rng = np.random.default_rng(8)
    labels = rng.integers(-1, 7, (123, 77)).astype(np.int32)
    labels[labels == 4] = -1  # an empty label
    values = rng.normal(size=(123, 77)).astype(np.float32)
    exclude = rng.random((123, 77)) < 0.2
    st = label_stats(labels, values, 7, exclude=exclude)
    sel = (labels >= 0) & ~exclude
    lab, v = labels[sel], values[sel].astype(np.float64)
    assert np.array_equal(st.count, np.bincount(lab, minlength=7))
    assert np.allclose(st.total, np.bincount(lab, weights=v, minlength=7), rtol=0, atol=1e-9)
    lo, hi = np.full(7, np.inf), np.full(7, -np.inf)
    np.minimum.at(lo, lab, v)
    np.maximum.at(hi, lab, v)
    assert np.array_equal(st.min, lo) and np.array_equal(st.max, hi)
    assert st.count[4] == 0 and np.isnan(st.mean[4])
    g = bin_values(values, labels >= 0, lo=-1.0, width=0.5, k=3)
    t = values.astype(np.float64)
    want = np.where(labels >= 0, np.clip(np.floor((t + 1.0) / 0.5), 0, 2), -1)
    assert np.array_equal(g, want)


@settings(deadline=None, max_examples=30)
@given(st.integers(0, 10_000), st.integers(1, 9), st.integers(1, 20), st.integers(1, 9),
       st.sampled_from([1e-9, 0.07, 0.5, 3.0]))
def test_simd_bins_equal_the_floor_rule(seed, h, w4, k, width):
    # widths that are multiples of 4 take the SIMD kernel (short last blocks included); values below lo, far
    # above the last bin and on bin edges
    from tpath.label_stats import bin_values

    rng = np.random.default_rng(seed)
    w = 4 * w4
    values = (rng.normal(size=(h, w)) * 2.0).astype(np.float32)
    values.ravel()[rng.integers(0, h * w, 3)] = np.float32(-0.5 + width * rng.integers(0, k))  # on an edge
    values.ravel()[0] = 3e9  # 2^31 bins above lo: clamped before the cast to int32
    mask = rng.random((h, w)) < 0.8
    got = bin_values(values, mask, lo=-0.5, width=width, k=k)
    t = values.astype(np.float64)
    with np.errstate(invalid="ignore"):
        want = np.where(mask, np.clip(np.floor((t + 0.5) / width), 0, k - 1), -1)
    assert np.array_equal(got, want)


@settings(deadline=None, max_examples=40)
@given(st.integers(0, 10_000), st.integers(1, 60), st.integers(1, 60), st.integers(1, 5), st.booleans())
def test_island_kernels_equal_one_scipy_label_per_value(seed, h, w, k, smooth):
    from scipy import ndimage

    from tpath._reference import islands_reference
    from tpath.islands import islands

    rng = np.random.default_rng(seed)
    if smooth:  # banded values with long, winding islands (U shapes join late in the scan)
        f = ndimage.uniform_filter(rng.normal(size=(h, w)), 5)
        v = np.digitize(f, np.quantile(f, np.linspace(0, 1, k + 1)[1:-1])).astype(np.int32)
        v[rng.random((h, w)) < 0.05] = -1
    else:
        v = rng.integers(-1, k, (h, w)).astype(np.int32)
    lab, val = islands(v)
    want_lab, want_val = islands_reference(v)
    np.testing.assert_array_equal(lab, want_lab)
    np.testing.assert_array_equal(val, want_val)
    lab2, val2, area = islands(v, with_area=True)  # the areas summed over row runs are the pixel counts
    np.testing.assert_array_equal(lab2, lab)
    np.testing.assert_array_equal(val2, val)
    assert area.dtype == np.int64
    np.testing.assert_array_equal(area, np.bincount(lab.reshape(-1) + 1, minlength=val.size + 1)[1:])


def test_islands_of_a_spiral_and_of_nothing():
    from tpath.islands import islands

    # a spiral: one island whose arms meet only through the scan's later rows
    n = 41
    v = np.full((n, n), -1, np.int32)
    i, j, di, dj, lo, hi = 0, 0, 0, 1, 0, n - 1
    for _ in range(n * n):
        v[i, j] = 0
        ni, nj = i + di, j + dj
        if not (lo <= ni <= hi and lo <= nj <= hi) or (0 <= ni + di < n and 0 <= nj + dj < n and v[ni + di, nj + dj] == 0):
            di, dj = dj, -di
            ni, nj = i + di, j + dj
            if v[ni, nj] == 0:
                break
        i, j = ni, nj
    assert (v == 0).sum() > n * n // 2  # the spiral fills half the square
    lab, val = islands(v)
    assert set(np.unique(lab)) == {-1, 0} and val.tolist() == [0]
    lab, val = islands(np.full((7, 9), -1, np.int32))
    assert (lab == -1).all() and val.size == 0
    lab, val, area = islands(np.full((7, 9), -1, np.int32), with_area=True)
    assert (lab == -1).all() and val.size == 0 and area.size == 0 and area.dtype == np.int64


@pytest.mark.parametrize("angle", [0.0, math.pi / 2, 2.0])
def test_crease_angle_outside_its_range_is_a_config_error(angle):
    from tpath.config import Config
    from tpath.errors import ConfigError

    with pytest.raises(ConfigError, match="planner.crease_angle_rad"):
        Config().replace(**{"planner.crease_angle_rad": angle})


def test_smoothing_of_a_widened_image_stops_at_the_image_edge():
    from tpath.regions import smooth_theta

    rng = np.random.default_rng(4)
    h, w = 40, 37
    theta = rng.random((h, w)).astype(np.float32)
    mask = rng.random((h, w)) < 0.95
    want = smooth_theta(theta, mask, sigma_px=4.0)
    pad = lambda a, v: np.concatenate([a, np.full((h, 11), v, dtype=a.dtype)], axis=1)  # noqa: E731
    got = smooth_theta(pad(theta, np.nan), pad(mask, False), sigma_px=4.0, image_width=w)
    assert np.array_equal(got[:, :w], want, equal_nan=True)
    plain = smooth_theta(pad(theta, np.nan), pad(mask, False), sigma_px=4.0)
    assert not np.array_equal(plain[:, :w], want, equal_nan=True)
    with pytest.raises(ValueError, match="image_width"):
        smooth_theta(theta, mask, sigma_px=4.0, image_width=w + 1)


def test_bins_want_matching_2d_images():
    from tpath.label_stats import bin_values

    with pytest.raises(ValueError, match="shape"):
        bin_values(np.zeros((5, 20), np.float32), np.ones((20, 5), bool), lo=0.0, width=1.0, k=3)
    with pytest.raises(ValueError, match="shape"):
        bin_values(np.zeros(20, np.float32), np.ones(20, bool), lo=0.0, width=1.0, k=3)


@pytest.mark.parametrize("by_island", [True, False])
@pytest.mark.parametrize("with_crease", [False, True])
def test_partition_statistics_equal_direct_per_region_statistics(by_island, with_crease, monkeypatch):
    # the table comes from one pass over the islands (or, with very many islands, two passes): the same counts,
    # ranges and means as taken region by region over the labels, and beta the mean of each region's group
    import tpath.regions as regions_mod

    if not by_island:
        monkeypatch.setattr(regions_mod, "ISLAND_STATS_MAX", 0)
    zm, X, Y = grid_zmap(lambda X, Y: 5.0 - 0.8 * np.abs(X - 10.0) + 0.02 * Y + 0.4 * np.sin(1.1 * Y) * np.cos(0.9 * X),
                         xlim=(0, 20), ylim=(0, 20))
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    cr = creases(zm.z, zm.mask, resolution=zm.resolution, angle_rad=0.26) if with_crease else None
    labels, tab = partition(d.theta, zm.mask, epsilon=0.15, resolution=zm.resolution, min_region_area_mm2=0.5,
                            step_mm=1.9, crease=cr)
    assert len(tab) >= 3
    g, means = regions_mod.groups(d.theta, zm.mask, epsilon=0.15)
    th = d.theta.astype(np.float64)
    for r in tab:
        sel = labels == r["region_id"]
        assert r["pixel_count"] == sel.sum() > 0
        assert r["theta_min_rad"] == th[sel].min() and r["theta_max_rad"] == th[sel].max()
        assert abs(r["theta_mean_rad"] - th[sel].mean()) < 1e-12
        assert abs(r["beta_rad"] - means[r["group_id"]]) < 1e-12


def test_partition_of_a_nan_outside_image_is_the_same_either_way():
    # smooth_theta's image is NaN off the mask: its range over the whole image is the range over the mask
    from tpath.regions import smooth_theta

    zm, X, Y = grid_zmap(lambda X, Y: 0.03 * (X - 9) ** 2 + 0.4 * np.sin(0.5 * Y), xlim=(0, 20), ylim=(0, 16),
                         mask_fn=lambda X, Y: (X - 10) ** 2 / 90 + (Y - 8) ** 2 / 50 < 1)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    th = smooth_theta(d.theta, zm.mask, sigma_px=5.0)
    assert np.isnan(th[~zm.mask]).all()
    kw = dict(epsilon=0.1, resolution=zm.resolution, min_region_area_mm2=2.0, step_mm=1.9)
    la, ta = partition(th, zm.mask, **kw)
    lb, tb = partition(th, zm.mask, nan_outside=True, **kw)
    assert np.array_equal(la, lb) and np.array_equal(ta, tb) and len(ta) > 2


def _faceted_terrain(n=31, size=30.0, seed=7):
    """A coarse terrain mesh: 1 mm facets over relief of a few mm wavelength, whose facet edges bend by more
    than the crease angle (15 deg) between neighbouring pixels."""
    from tpath.surface import Surface

    rng = np.random.default_rng(seed)
    x = np.linspace(0, size, n)
    X, Y = np.meshgrid(x, x)
    Z = 8.0 + sum(rng.uniform(0.8, 1.5) * np.sin(rng.uniform(0.5, 1.2) * X * rng.choice([-1, 1])
                                                  + rng.uniform(0.5, 1.2) * Y + rng.uniform(0, 6.3)) for _ in range(4))
    Z = Z + 0.3 * rng.standard_normal(Z.shape)
    v = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return Surface.from_arrays(v, np.r_[np.c_[a, b, c], np.c_[a, c, d]], name="terrain")


def _regions_and_creases(surface, cfg):
    from tpath import pipeline

    seen = {}
    real = pipeline.partition

    def spy(theta, mask, **kw):
        seen["crease"] = kw["crease"].copy()
        seen["mask"] = mask.copy()
        return real(theta, mask, **kw)

    pipeline.partition = spy
    try:
        r = pipeline.plan(surface, cfg)
    finally:
        pipeline.partition = real
    return r, seen["crease"].sum() / seen["mask"].sum()


def test_faceted_terrain_has_few_regions_at_the_balls_scale():
    from tpath.config import Config

    quick = {"evaluation": {"benchmarks": False, "verify": False}}
    terrain = _faceted_terrain()
    # on the Z-map itself (the paper's spacing plans on it): the facet edges are creases between neighbouring
    # pixels, and few of them lie between flanks the ball's radius wide
    rp, frac_pixel = _regions_and_creases(terrain, Config.from_dict(dict(quick, planner={"spacing": "paper"})))
    _, frac = _regions_and_creases(terrain, Config.from_dict(dict(quick, planner={"spacing": "paper",
                                                                                  "crease_min_flank_mm": 2.0})))
    assert frac_pixel > 0.05
    assert frac < 0.2 * frac_pixel
    # the default plan: regions at the tool's scale, on the surface the ball reaches
    r, _ = _regions_and_creases(terrain, Config.from_dict(dict(quick, planner={"scallop_rounds": 0})))
    assert r.metrics["n_regions"] * 4 <= rp.metrics["n_regions"]
    assert r.regions["area_mm2"].min() >= np.pi * 6.0**2  # pi (3R)^2: every region is at the tool's scale
