"""Iso-planar zig-zag benchmarks: pass spacing, contact points, lead angle, links, coverage, scallop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from tpath.config import Config
from tpath.errors import ConfigError, PlanningError
from tpath.inclination import Differentials, differentials, normals
from tpath.isoplanar import isoplanar
from tpath.machine import tool_axis
from tpath.toolpath import CUT, LINK, RAPID
from tpath.verify import check, interior_mask
from conftest import grid_zmap
from tpath.zmap import ZMap

A, B = 0.25, -0.5  # tilted plane z = A x + B y
RES = 10.0


def grid(f, *, xlim, ylim, res=RES, mask_fn=None):
    """ZMap of z = f(x, y) sampled at the pixel centres (conftest.grid_zmap with this file's defaults)."""
    return grid_zmap(f, xlim=xlim, ylim=ylim, resolution=float(res), mask_fn=mask_fn)


def exact_plane_diffs(zm):
    """Differentials of z = A x + B y given exactly (not estimated)."""
    full = lambda v: np.where(zm.mask, np.float32(v), np.float32(np.nan))  # noqa: E731
    return Differentials(full(A), full(B), full(math.atan(math.hypot(A, B))), full(0.0))


@pytest.fixture(scope="module")
def plane():
    zm, _, _ = grid(lambda x, y: A * x + B * y, xlim=(0.0, 30.0), ylim=(0.0, 20.0))
    return zm, exact_plane_diffs(zm)


@pytest.mark.parametrize("direction", ["x", "y"])
def test_tilted_plane_spacing_surface_axis_and_moves(plane, direction):
    zm, diffs = plane
    cfg = Config()
    ds = cfg.tool.step_mm
    lam = math.radians(cfg.evaluation.lead_angle_deg)
    tp = isoplanar(zm, diffs, cfg, direction=direction)

    # -- pass positions: exactly ds cos(atan |cross slope|) apart -----------------
    cross = abs(B) if direction == "x" else abs(A)
    spacing = ds * math.cos(math.atan(cross))
    lv = (tp.curves["level_px"] + 0.5) / RES  # cross position (mm) of each pass
    gaps = np.diff(lv)
    np.testing.assert_allclose(gaps[:-1], spacing, rtol=0, atol=1e-12 * ds * len(lv))
    assert 0 < gaps[-1] <= spacing + 1e-12
    extent = 20.0 if direction == "x" else 30.0  # the mask's pixel centres span [0.05, extent - 0.05]
    assert lv[0] - 0.05 == pytest.approx(0.5 * spacing, abs=1e-12)  # half a step in
    assert (extent - 0.05) - lv[-1] <= 0.5 * spacing + 1e-12
    np.testing.assert_array_equal(tp.curves["curve_id"], np.arange(len(lv)))
    assert (tp.curves["region_id"] == -1).all() and (tp.region_id == -1).all()

    # -- move structure ----------------------------------------------------------
    assert tp.move[0] == RAPID and tp.move[-1] == RAPID
    on_curve = tp.curve_id >= 0
    for row in tp.curves:
        s, n = int(row["start"]), int(row["count"])
        assert tp.move[s] == LINK and (tp.move[s + 1 : s + n] == CUT).all()
        assert (tp.curve_id[s : s + n] == row["curve_id"]).all()
    assert on_curve.sum() == tp.curves["count"].sum()
    assert np.isin(tp.move[~on_curve], [LINK, RAPID]).all()
    # short pass-to-pass connections (<= 2 ds) are feed links: only the first
    # approach (traverse, descent to approach_mm above the start) and the final retract are rapids
    assert np.count_nonzero(tp.move == RAPID) == 3

    # -- contact points on the plane, normals exact --------------------------------
    cut = on_curve
    cc = tp.cc[cut]
    np.testing.assert_allclose(cc[:, 2], A * cc[:, 0] + B * cc[:, 1], rtol=0, atol=1e-4)
    n_exact = normals(np.float32(A), np.float32(B))
    np.testing.assert_allclose(tp.normal[cut], np.broadcast_to(n_exact, cc.shape), rtol=0, atol=1e-12)
    # samples at the pixel centres along the feed direction, pass on a constant cross coordinate
    feed, crossc = (0, 1) if direction == "x" else (1, 0)
    pix = (cc[:, feed] * RES - 0.5)
    np.testing.assert_allclose(pix, np.round(pix), rtol=0, atol=1e-9)
    for row in tp.curves:
        s, n = int(row["start"]), int(row["count"])
        assert np.ptp(tp.cc[s : s + n, crossc]) == 0.0
        step = np.diff(tp.cc[s : s + n, feed])
        # a plane's pass is straight with a constant axis: thinning (tpath.thinning) keeps its two ends,
        # which lie on pixel centres (a whole number of pixels apart)
        assert n == 2
        np.testing.assert_allclose(np.abs(step) * RES, np.round(np.abs(step) * RES), rtol=0, atol=1e-9)
        # zig-zag: even passes run towards +feed, odd passes towards -feed
        want = 1.0 if row["curve_id"] % 2 == 0 else -1.0
        assert (np.sign(step) == want).all()

    # -- the tool axis: lead angle lambda towards the feed, in the plane of n and t --
    ax = tp.axis[cut]
    nn = tp.normal[cut]
    np.testing.assert_allclose(np.linalg.norm(ax, axis=1), 1.0, rtol=0, atol=1e-12)
    ang = np.arccos(np.clip(np.sum(ax * nn, axis=1), -1.0, 1.0))
    np.testing.assert_allclose(ang, lam, rtol=0, atol=1e-9)
    slope = A if direction == "x" else B
    sign = np.where(tp.curve_id[cut] % 2 == 0, 1.0, -1.0)
    t = np.zeros_like(cc)
    t[:, feed] = sign
    t[:, 2] = sign * slope
    t /= np.linalg.norm(t, axis=1, keepdims=True)  # the pass's unit tangent in the feed direction
    np.testing.assert_allclose(np.sum(ax * np.cross(nn, t), axis=1), 0.0, atol=1e-12)  # coplanar
    np.testing.assert_allclose(np.sum(ax * t, axis=1), math.sin(lam), atol=1e-12)  # tilted forwards

    # -- machine angles reproduce the axis; ball centres, tips -------------------------
    np.testing.assert_allclose(tool_axis(tp.b_rad, tp.c_rad), tp.axis, atol=1e-9)
    np.testing.assert_allclose(tp.center, tp.cc + cfg.tool.radius_mm * tp.normal, atol=1e-12)
    assert np.abs(np.diff(tp.c_rad)).max() < math.pi  # continuous C


def test_retracts_reach_the_clearance_height(plane):
    zm, diffs = plane
    cfg = Config().replace(**{"planner.max_link_mm": 0.5})  # every connection retracts
    tp = isoplanar(zm, diffs, cfg, direction="x")
    n_curves = len(tp.curves)
    rapid = np.flatnonzero(tp.move == RAPID)
    # up + across + down to the approach point per connection; across + down first; up last
    assert rapid.size == 3 * (n_curves - 1) + 3
    starts = tp.curves["start"].astype(int)
    top = float(np.nanmax(zm.z)) + cfg.planner.clearance_mm + cfg.tool.radius_mm
    clear = np.setdiff1d(rapid, starts - 1)
    np.testing.assert_allclose(tp.center[clear, 2], top, atol=1e-9)
    # each plunge is a vertical LINK of approach_mm onto the start of the next pass
    assert (tp.move[starts] == LINK).all() and (tp.move[starts - 1] == RAPID).all()
    np.testing.assert_allclose(tp.center[starts - 1, :2], tp.center[starts, :2], atol=1e-12)
    np.testing.assert_allclose(tp.cc[starts - 1, 2] - tp.cc[starts, 2], cfg.planner.approach_mm, atol=1e-9)


def test_split_passes_hop_with_a_retract():
    # a plane with a 6 mm wide slot through the middle along Y: every X pass splits in two
    zm, _, _ = grid(
        lambda x, y: 0.1 * x, xlim=(0.0, 20.0), ylim=(0.0, 10.0), mask_fn=lambda X, Y: np.abs(X - 10.0) > 3.0
    )
    diffs = differentials(zm.z, zm.mask, resolution=RES)
    cfg = Config()
    tp = isoplanar(zm, diffs, cfg, direction="x")
    ids, counts = np.unique(tp.curves["curve_id"], return_counts=True)
    assert (counts == 2).all() and len(ids) >= 4
    for pid in ids:
        rows = tp.curves[tp.curves["curve_id"] == pid]
        first, second = rows[0], rows[1]
        end = int(first["start"] + first["count"])
        assert second["start"] == end + 3
        np.testing.assert_array_equal(tp.move[end : end + 4], [RAPID, RAPID, RAPID, LINK])
        # no cutting point in the slot
        assert np.all(np.abs(tp.cc[tp.curve_id == pid, 0] - 10.0) > 3.0)
    res = check(zm, tp, radius_mm=cfg.tool.radius_mm, scallop_mm=cfg.tool.scallop_mm, step_mm=cfg.tool.step_mm)
    assert res.max_gouge_mm <= 1e-4


def test_pole_holds_the_previous_c():
    # on z = tan(lambda) x the axis of the +X passes is vertical (a pole); C must hold
    lam = 10.0
    slope = math.tan(math.radians(lam))
    zm, _, _ = grid(lambda x, y: slope * x, xlim=(0.0, 20.0), ylim=(0.0, 10.0))
    full = lambda v: np.full(zm.shape, np.float32(v))  # noqa: E731
    diffs = Differentials(full(slope), full(0.0), full(math.radians(lam)), full(0.0))
    cfg = Config().replace(**{"evaluation.lead_angle_deg": lam})
    tp = isoplanar(zm, diffs, cfg, direction="x")
    pole = np.hypot(tp.axis[:, 0], tp.axis[:, 1]) < cfg.planner.pole_tolerance
    first = int(np.flatnonzero(~pole)[0])
    # the approach and the whole first pass (thinned to its two ends: a straight pass with a constant axis)
    assert pole[0] and first >= 4 and pole[:first].all()
    np.testing.assert_array_equal(tp.c_rad[:first], tp.c_rad[first])  # leading poles: the first defined C
    i = np.flatnonzero(pole)
    i = i[i > first]
    assert i.size >= 2
    np.testing.assert_array_equal(tp.c_rad[i], tp.c_rad[i - 1])
    assert np.isfinite(tp.machine).all()


def dome(rho=25.0, top=10.0, r_mask=18.0):
    return grid(
        lambda x, y: top - (x * x + y * y) / (2 * rho),
        xlim=(-20.0, 20.0),
        ylim=(-20.0, 20.0),
        mask_fn=lambda X, Y: X**2 + Y**2 <= r_mask**2,
    )


@pytest.fixture(scope="module")
def dome_paths():
    zm, X, Y = dome()
    diffs = differentials(zm.z, zm.mask, resolution=RES)
    cfg = Config()
    return zm, diffs, cfg, {d: isoplanar(zm, diffs, cfg, direction=d) for d in "xy"}


@pytest.mark.parametrize("direction", ["x", "y"])
def test_dome_is_covered(dome_paths, direction):
    zm, _, cfg, paths = dome_paths
    tp = paths[direction]
    ds = cfg.tool.step_mm
    # every mask pixel lies within half a step of a pass plane (the far edge included)
    rows, cols = np.nonzero(zm.mask)
    px, py = zm.xy_of(rows, cols)
    across = py if direction == "x" else px
    levels = np.unique(tp.curves["level_px"] + 0.5) / RES + (zm.origin_mm[1] if direction == "x" else zm.origin_mm[0])
    to_plane = np.abs(across[:, None] - levels[None, :]).min(axis=1)
    assert to_plane.max() <= ds / 2 + 1e-9
    # every interior pixel (>= ds from the mask border, as in the check) within
    # half a step plus a pixel of a cutting point of a pass
    inner = interior_mask(zm.mask, min_distance_px=ds * RES)
    rows, cols = np.nonzero(inner)
    px, py = zm.xy_of(rows, cols)
    cut = tp.curve_id >= 0
    dist, _ = cKDTree(tp.cc[cut, :2]).query(np.stack([px, py], 1))
    assert dist.max() <= ds / 2 + 1.0 / RES
    # passes get closer where the cross slope is steep, never further than ds
    gaps = np.diff(np.unique(tp.curves["level_px"])) / RES
    assert gaps.max() <= ds + 1e-12 and gaps.min() >= 0.05 * ds


def convex_scallop(ds, r, rho):
    """Scallop between two balls of radius r tangent to a cylinder of radius rho at arc length ds apart."""
    half = ds / (2 * rho)
    c = rho + r
    return c * math.cos(half) - math.sqrt(r * r - (c * math.sin(half)) ** 2) - rho


@pytest.mark.parametrize("direction", ["x", "y"])
def test_dome_scallop_and_gouge(dome_paths, direction):
    zm, _, cfg, paths = dome_paths
    r, h, ds = cfg.tool.radius_mm, cfg.tool.scallop_mm, cfg.tool.step_mm
    res = check(zm, paths[direction], radius_mm=r, scallop_mm=h, step_mm=ds, spacing_px=0.5)
    # ds keeps a flat-plane scallop of exactly h; on a convex surface (curvature radius >= rho = 25 mm)
    # the same 3D step would leave up to the cylinder value (0.2747 mm): the passes are spaced from the
    # convex cross-feed curvature too, so the scallop stays within h (plus the check's sampling, < 2e-3)
    assert h < convex_scallop(ds, r, 25.0) < 0.275
    assert 0.9 * h < res.max_scallop_mm <= h + 2e-3
    # the thinned pass cuts chords: a chord of contact points within the chordal tolerance t of a
    # convex surface of radius rho puts the ball centres' chord at most t (1 + R / rho) inside (+ sampling)
    assert res.max_gouge_mm <= cfg.planner.chordal_tolerance_mm * (1 + r / 25.0) + 2e-3
    assert res.uncut_area_mm2 == 0.0


@pytest.mark.parametrize("direction", ["x", "y"])
def test_c0_ridge_between_passes_holds_the_scallop_height(direction):
    # a convex crease (slopes 0 and -0.8: 0.67 rad) along the passes of one direction and across those of
    # the other: the strip between two passes holds the crease, whose bend the spacing counts
    f = lambda x, y: 10.0 - 0.4 * np.abs(x - 0.3) + 0.4 * (x - 0.3) - 0.01 * y * y  # noqa: E731
    zm, _, _ = grid(f, xlim=(-15.0, 15.0), ylim=(-12.0, 12.0))
    diffs = differentials(zm.z, zm.mask, resolution=RES)
    cfg = Config()
    tp = isoplanar(zm, diffs, cfg, direction=direction)
    res = check(zm, tp, radius_mm=cfg.tool.radius_mm, scallop_mm=cfg.tool.scallop_mm, step_mm=cfg.tool.step_mm)
    assert 0.8 * cfg.tool.scallop_mm < res.max_scallop_mm <= 1.04 * cfg.tool.scallop_mm
    assert res.max_gouge_mm <= 0.01 and res.uncut_area_mm2 == 0.0


def test_cross_curvature_of_a_cylinder_and_a_plane():
    from tpath.isoplanar import cross_curvature

    rho = 30.0
    y = (np.arange(200) + 0.5) / RES - 10.0
    g = -y / np.sqrt(rho * rho - y * y)  # z = sqrt(rho^2 - y^2): the cross slope of X passes
    gc = np.repeat(g[:, None], 5, axis=1)
    ok = np.ones(gc.shape, dtype=bool)
    k = cross_curvature(gc, ok, resolution=RES, scale_mm=2.0)
    # the slope is averaged over 21 rows and differenced over 20: the rows 20 or more from either end
    np.testing.assert_allclose(k[20:-20], 1.0 / rho, rtol=3e-3)
    assert (k[:20] == 0.0).all() and (k[-20:] == 0.0).all()  # no whole window: no curvature
    assert (cross_curvature(-gc, ok, resolution=RES, scale_mm=2.0) == 0.0).all()  # concave: none
    assert cross_curvature(np.full(gc.shape, 0.3), ok, resolution=RES, scale_mm=2.0).max() < 1e-9  # plane (rounding)


def test_bowl_holds_the_scallop_height():
    zm, _, _ = grid(
        lambda x, y: (x * x + y * y) / 50.0,
        xlim=(-20.0, 20.0),
        ylim=(-20.0, 20.0),
        mask_fn=lambda X, Y: X**2 + Y**2 <= 18.0**2,
    )
    diffs = differentials(zm.z, zm.mask, resolution=RES)
    cfg = Config()
    tp = isoplanar(zm, diffs, cfg, direction="y")
    res = check(zm, tp, radius_mm=cfg.tool.radius_mm, scallop_mm=cfg.tool.scallop_mm, step_mm=cfg.tool.step_mm)
    # concave: the same step leaves less than on the plane
    assert 0.8 * cfg.tool.scallop_mm < res.max_scallop_mm <= cfg.tool.scallop_mm + 2e-3
    assert res.max_gouge_mm <= 1e-4 and res.uncut_area_mm2 == 0.0


def test_bad_direction_and_empty_mask(plane):
    zm, diffs = plane
    with pytest.raises(ConfigError, match="direction"):
        isoplanar(zm, diffs, Config(), direction="z")
    nan = np.full((5, 5), np.nan, np.float32)
    empty = ZMap(z=nan, mask=np.zeros((5, 5), bool), origin_mm=(0.0, 0.0), resolution=1.0)
    d = Differentials(*(np.full((5, 5), np.nan, np.float32) for _ in range(4)))
    with pytest.raises(PlanningError, match="mask is empty"):
        isoplanar(empty, d, Config(), direction="x")


# -- the kernels (tpath.kernels.isoplanar) against their numpy twins, bit for bit ---------------------------------


def _noisy_images(seed, shape=(157, 203)):
    """A bumpy height and slopes (float32) with holes in the mask and NaN heights and slopes inside it."""
    rng = np.random.default_rng(seed)
    h, w = shape
    z = (rng.standard_normal(shape).cumsum(0) * 0.1).astype(np.float32)
    gx = (rng.standard_normal(shape).cumsum(0) * 0.1).astype(np.float32)
    gy = (rng.standard_normal(shape).cumsum(1) * 0.1).astype(np.float32)
    mask = rng.random(shape) < 0.97
    mask[:, : w // 7] = False  # bands with no sample at all: frame rows of both directions
    mask[h - h // 9:, :] = False
    z[rng.random(shape) < 0.005] = np.nan
    gx[rng.random(shape) < 0.005] = np.nan
    gy[rng.random(shape) < 0.005] = np.inf
    gy[3, :] = -0.0
    return z, mask, gx, gy


def _same(a, b):
    """Equal arrays bit for bit (NaN where NaN, the sign of every zero)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a.view(np.uint8), b.view(np.uint8))


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("transposed", [False, True])
@pytest.mark.parametrize("scale_mm", [None, 0.05, 0.3, 2.0])
def test_row_limits_equal_the_numpy_twin(seed, transposed, scale_mm):
    from tpath._reference import isoplanar_row_limits_reference
    from tpath.isoplanar import row_limits

    z, mask, gx, gy = _noisy_images(seed)
    gf, gc = (gy, gx) if transposed else (gx, gy)
    t = (lambda a: a.T) if transposed else (lambda a: a)  # noqa: E731
    got = row_limits(z, mask, gf, gc, transposed=transposed, resolution=RES, scale_mm=scale_mm)
    want = isoplanar_row_limits_reference(t(z), t(mask), t(gf), t(gc), resolution=RES, scale_mm=scale_mm)
    assert _same(got.row_cos, want.row_cos)
    np.testing.assert_array_equal(got.rows_masked, want.rows_masked)
    np.testing.assert_array_equal(got.rows_sampled, want.rows_sampled)
    assert math.isnan(got.z_max) and math.isnan(want.z_max)  # a NaN height inside the mask
    assert not got.rows_sampled.all() and got.rows_sampled.any()
    if scale_mm is None:
        assert got.k_row is None and want.k_row is None
    else:
        np.testing.assert_array_equal(got.k_row, want.k_row)  # the same bits (up to the sign of zeros)
        assert (got.k_row > 0).sum() > 20  # the bumps bend convexly in many rows
    z[np.isnan(z)] = 1.0
    got = row_limits(z, mask, gf, gc, transposed=transposed, resolution=RES, scale_mm=scale_mm)
    assert got.z_max == float(np.max(z[mask].astype(np.float64)))


@pytest.mark.parametrize("transposed", [False, True])
def test_sample_passes_equal_the_numpy_twin(transposed):
    from tpath._reference import isoplanar_sample_reference
    from tpath.isoplanar import sample_passes

    z, mask, gx, gy = _noisy_images(3)
    gf, gc = (gy, gx) if transposed else (gx, gy)
    t = (lambda a: a.T) if transposed else (lambda a: a)  # noqa: E731
    n = t(z).shape[0]
    i0 = np.array([-1, 0, 2, 3, 5, n - 2, n - 1, 10, 40], dtype=np.int32)
    f = np.array([0.0, 0.0, 0.5, 0.25, 0.0, 0.5, 0.0, 0.999, 1e-3])
    got = sample_passes(z, mask, gf, gc, i0, f, transposed=transposed)
    want = isoplanar_sample_reference(t(z), t(mask), t(gf), t(gc), i0, f)
    for a, b in zip(got, want):
        assert _same(a, b)
    assert not got[0][0].any() and got[0][1:].any()  # outside the image: no samples


def _paths_equal(a, b):
    for k in ("cc", "normal", "axis", "b_rad", "c_rad", "move", "curve_id", "region_id", "machine"):
        assert _same(getattr(a, k), getattr(b, k)), k
    np.testing.assert_array_equal(a.curves, b.curves)
    assert a.n_lifted == b.n_lifted


@pytest.mark.parametrize("direction", ["x", "y"])
@pytest.mark.parametrize(
    "case", ["dome", "slot", "ridge", "retracts", "exact-step", "pole"]
)
def test_isoplanar_equals_its_pass_by_pass_twin(direction, case):
    # the kernels' planner (row limits, samples, runs, links and the path at once) against the pass-by-pass
    # numpy planner, bit for bit
    from tpath._reference import isoplanar_reference

    cfg = Config()
    if case == "dome":
        zm, _, _ = dome()
    elif case == "slot":
        zm, _, _ = grid(lambda x, y: 0.1 * x + 0.02 * y * y, xlim=(0.0, 20.0), ylim=(0.0, 10.0),
                        mask_fn=lambda X, Y: np.abs(X - 10.0) + np.abs(Y - 5.0) > 3.0)
    elif case == "ridge":
        zm, _, _ = grid(lambda x, y: 10.0 - 0.4 * np.abs(x - 0.3) + 0.4 * (x - 0.3) - 0.01 * y * y,
                        xlim=(-15.0, 15.0), ylim=(-12.0, 12.0))
    elif case == "retracts":
        zm, _, _ = dome()
        cfg = cfg.replace(**{"planner.max_link_mm": 0.5})
    elif case == "exact-step":
        zm, _, _ = dome()
        cfg = cfg.replace(**{"tool.step_formula": "exact"})
    else:
        lam = 10.0
        zm, _, _ = grid(lambda x, y: math.tan(math.radians(lam)) * x + 0.01 * y * y, xlim=(0.0, 20.0), ylim=(0.0, 10.0))
        cfg = cfg.replace(**{"evaluation.lead_angle_deg": lam})
    diffs = differentials(zm.z, zm.mask, resolution=zm.resolution)
    got = isoplanar(zm, diffs, cfg, direction=direction)
    want = isoplanar_reference(zm, diffs, cfg, direction=direction)
    _paths_equal(got, want)
    assert len(got.curves) >= 4
    if case == "retracts":
        assert np.count_nonzero(got.move == RAPID) > 3 * (len(got.curves) - 1)


def test_crease_row_factor_marks_the_rows_of_a_convex_crease_across_the_passes():
    from tpath.isoplanar import CREASE_BEND_RAD, CREASE_STEP_FACTOR, crease_row_factor

    res, m = 10.0, 0.5
    y = (np.arange(200) + 0.5) / res
    ridge = np.broadcast_to((30.0 - m * np.abs(y - 10.05))[:, None], (200, 150)).astype(np.float32)  # crease along x
    f = crease_row_factor(ridge, transposed=False, resolution=res, angle_rad=0.2618)  # X passes: rows across
    want = np.interp(2 * np.arctan(m), CREASE_BEND_RAD, CREASE_STEP_FACTOR)
    k = np.flatnonzero(f < 1.0)
    assert 2 <= k.size <= 6 and np.all(np.abs(y[k] - 10.05) < 0.35)  # the crease's rows and their neighbours
    np.testing.assert_allclose(f[k], want, rtol=1e-3)  # float32 heights: the bend within 1e-4 rad
    # Y passes run across the crease (no bend in their cross-section), and a valley bends the other way
    assert np.all(crease_row_factor(ridge, transposed=True, resolution=res, angle_rad=0.2618) == 1.0)
    assert np.all(crease_row_factor(-ridge, transposed=False, resolution=res, angle_rad=0.2618) == 1.0)
    # a bend below the crease angle is the ball-scale curvature's to count
    assert np.all(crease_row_factor(ridge, transposed=False, resolution=res, angle_rad=1.0) == 1.0)


def test_benchmark_passes_along_a_steep_convex_crease_hold_the_scallop():
    # a 0.93 rad ridge along Y with Y passes along it: without the crease factor the pass beside the crease
    # left 0.283 mm on the far flank (1.13 h); the checks measure both benchmarks
    from tpath.pipeline import plan
    from tpath.surface import Surface

    s = Surface.from_function(lambda x, y: 40 - 0.5 * np.abs(x - 2) + y * y / 500, (-45, 45), (-45, 45), 91, name="r")
    cfg = Config.from_dict({"planner": {"scallop_rounds": 0}})
    r = plan(s, cfg)
    for b in r.benchmarks.values():
        assert b.metrics["max_scallop_mm"] <= 1.04 * cfg.tool.scallop_mm
        assert b.metrics["max_gouge_mm"] <= 0.01
