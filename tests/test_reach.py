"""The reachable surface (opening of the Z-map by the ball): kernel vs numpy twin, closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import grid_zmap
from tpath.reach import FILL, dilate_ball, opening_at, reachable


def dilate_ball_numpy(z: np.ndarray, *, radius_mm: float, resolution: float) -> np.ndarray:
    """Numpy twin of ``kernels.reach.dilate_ball``: one shifted copy of the image per offset in the disc."""
    z = np.where(np.isfinite(z) & (z > -1e30), z.astype(np.float64), -np.inf)
    h, w = z.shape
    rp = radius_mm * resolution
    k = int(np.floor(rp))
    zp = np.pad(z, k, constant_values=-np.inf)
    out = np.full((h, w), -np.inf)
    for dy in range(-k, k + 1):  # the disc's offsets; each step is a whole-image operation
        for dx in range(-k, k + 1):
            q = rp * rp - dx * dx - dy * dy
            if q >= 0:
                out = np.maximum(out, zp[k + dy:k + dy + h, k + dx:k + dx + w] + np.sqrt(q) / resolution)
    return np.where(np.isfinite(out), out, FILL)


@settings(deadline=None, max_examples=12)
@given(st.integers(0, 10_000), st.integers(1, 30), st.integers(1, 30), st.floats(0.3, 2.5))
def test_dilate_kernel_equals_numpy_twin(seed, h, w, radius):
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(h, w))
    z[rng.random((h, w)) < 0.3] = np.nan  # pixels that hold nothing
    got = dilate_ball(z, radius_mm=radius, resolution=3.0)
    want = dilate_ball_numpy(z, radius_mm=radius, resolution=3.0)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def _whole_opening(z, mask, radius, res):
    """The opening at every pixel by its definition: the unmasked dilation of the padded Z-map, then the
    unmasked erosion, at least z, on the mask (float32, NaN off it)."""
    h, w = mask.shape
    pad = int(np.floor(radius * res)) + 1
    zp = np.full((h + 2 * pad, w + 2 * pad), FILL)
    zp[pad:pad + h, pad:pad + w] = np.where(mask, z, FILL)
    c = dilate_ball(zp, radius_mm=radius, resolution=res)
    opened = -dilate_ball(np.where(c > -1.0e30, -c, FILL), radius_mm=radius, resolution=res)[pad:pad + h, pad:pad + w]
    return np.where(mask, np.maximum(opened, z), np.nan).astype(np.float32)


@settings(deadline=None, max_examples=10)
@given(st.integers(0, 10_000), st.integers(5, 40), st.integers(5, 40), st.floats(0.3, 2.5), st.floats(0.002, 0.3))
def test_opening_at_some_pixels_is_the_whole_openings_there(seed, h, w, radius, frac):
    # rough heights with holes, the opening asked at a random few pixels: each of them the whole opening's
    # value bit for bit, NaN elsewhere; and the masked dilation gives the whole dilation where it computes
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(h, w)).cumsum(axis=1) * 0.3
    mask = rng.random((h, w)) > 0.15
    at = rng.random((h, w)) < frac
    whole = _whole_opening(z, mask, radius, 3.0)
    got = opening_at(z, mask, at, radius_mm=radius, resolution=3.0)
    on = at & mask
    assert np.array_equal(got[on].view(np.uint32), whole[on].view(np.uint32))
    assert np.all(np.isnan(got[~on]))
    need = rng.random((h, w)) < 0.5
    full = dilate_ball(np.where(mask, z, np.nan), radius_mm=radius, resolution=3.0)
    part = dilate_ball(np.where(mask, z, np.nan), radius_mm=radius, resolution=3.0, need=need)
    assert np.array_equal(part[need], full[need]) and np.all(part[~need] == FILL)


def test_plane_is_reachable_everywhere():
    zm, X, Y = grid_zmap(lambda X, Y: 0.3 * X - 0.2 * Y + 5.0, xlim=(0, 12), ylim=(0, 10), resolution=10.0)
    r = reachable(zm.z, zm.mask, radius_mm=2.0, resolution=10.0)
    assert np.nanmax(np.abs(r.residual)) < 2e-5
    assert r.residual_area_mm2 == 0.0 and r.max_residual_mm == 0.0


def test_convex_sphere_is_reachable_everywhere():
    rho = 8.0
    zm, X, Y = grid_zmap(lambda X, Y: np.sqrt(np.maximum(rho**2 - (X - 10) ** 2 - (Y - 10) ** 2, 0.0)),
                         xlim=(4, 16), ylim=(4, 16), resolution=10.0,
                         mask_fn=lambda X, Y: (X - 10) ** 2 + (Y - 10) ** 2 < 5.5**2)
    r = reachable(zm.z, zm.mask, radius_mm=2.0, resolution=10.0)
    assert np.nanmin(r.residual) >= 0.0
    assert np.nanmax(r.residual) <= r.tolerance_mm  # only the grid's own gap
    assert r.residual_area_mm2 == 0.0


def test_v_groove_leaves_the_ball_shape():
    R, k = 2.0, 1.5  # flanks z = k |x|: the ball rests on both, centre at R sqrt(1 + k^2)
    zm, X, Y = grid_zmap(lambda X, Y: k * np.abs(X - 5.05), xlim=(0, 10.1), ylim=(0, 6), resolution=10.0)
    r = reachable(zm.z, zm.mask, radius_mm=R, resolution=10.0)
    x = X[0] - 5.05
    c = R * np.sqrt(1 + k * k)
    xt = R * k / np.sqrt(1 + k * k)  # tangent points
    want = np.where(np.abs(x) <= xt, c - np.sqrt(np.maximum(R * R - x * x, 0.0)), k * np.abs(x))
    mid = slice(25, 35)  # rows away from the image's ends in y
    assert np.max(np.abs(r.surface[mid] - want[None, :])) < 2e-3
    assert abs(r.max_residual_mm - (c - R)) < 2e-3
    # the residual covers the ball's footprint of the groove's bottom, 2 xt wide
    gap = want - k * np.abs(x)  # the closed form's residual
    clear = np.abs(gap - r.tolerance_mm) > 2e-3  # columns not within the surface's error of the threshold
    assert np.all(((r.residual[mid] > r.tolerance_mm) == (gap > r.tolerance_mm)[None, :])[:, clear])


def test_slot_narrower_than_the_ball_keeps_its_bottom():
    R, a = 2.0, 1.0  # slot pixels |x| <= a, rim pixel centres at |x| = a + 0.1
    zm, X, Y = grid_zmap(lambda X, Y: np.where(np.abs(X - 5.05) <= a + 1e-9, -5.0, 0.0),
                         xlim=(0, 10.1), ylim=(0, 8), resolution=10.0)
    r = reachable(zm.z, zm.mask, radius_mm=R, resolution=10.0)
    rim = a + 0.1
    bottom = np.sqrt(R * R - rim * rim) - R  # the ball resting on both rims
    col = 50  # x = 5.05, the slot's centre line
    assert np.allclose(r.surface[20:60, col], bottom, atol=1e-6)
    assert np.all(r.surface >= zm.z - 1e-6)
    slot = np.abs(X - 5.05) <= a + 1e-9
    assert np.all(r.residual[20:60][slot[20:60]] > 1.0)  # far above the slot's floor everywhere
    assert np.all(r.residual[~slot] <= r.tolerance_mm)  # the top is reached
    # past the image's ends nothing stands, so the ball drops into the slot's ends there; the rest is residual
    assert slot[20:60].sum() / 100.0 < r.residual_area_mm2 <= slot.sum() / 100.0


def test_off_mask_does_not_hold_the_ball():
    # a plateau with a drop-off outside the mask: the ball goes down past the edge, the plateau is reached
    zm, X, Y = grid_zmap(lambda X, Y: np.full_like(X, 3.0), xlim=(0, 8), ylim=(0, 8), resolution=10.0,
                         mask_fn=lambda X, Y: (X > 2) & (X < 6) & (Y > 2) & (Y < 6))
    r = reachable(zm.z, zm.mask, radius_mm=2.0, resolution=10.0)
    assert np.all(np.isnan(r.surface[~zm.mask]))
    assert np.nanmax(np.abs(r.residual)) < 1e-6


def _gradient(z, resolution):
    gy, gx = np.gradient(np.asarray(z, dtype=np.float64), 1.0 / resolution)
    return gx, gy


def test_touched_prefilter_gives_the_full_opening():
    # a wavy floor with a slot and a V-groove: the pixels the tangent ball touches have no residual, and the
    # window opening of the others gives the whole image's metrics and, above the tolerance, its surface
    from tpath.reach import reachable_zmap, touched

    def f(X, Y):
        z = 0.4 * np.sin(X / 1.7) * np.cos(Y / 2.3)
        z = np.where(np.abs(X - 6.05) <= 0.8 + 1e-9, -3.0, z)  # slot narrower than the ball
        return z + np.where((Y > 9) & (Y < 13), -1.2 * np.maximum(0, 1.0 - np.abs(X - 14.0) / 1.0), 0.0)

    zm, X, Y = grid_zmap(f, xlim=(0, 20), ylim=(0, 16), resolution=10.0)
    g = _gradient(zm.z, 10.0)
    full = reachable(zm.z, zm.mask, radius_mm=2.0, resolution=10.0)
    fast = reachable_zmap(zm, g, radius_mm=2.0)
    free = touched(zm, g, radius_mm=2.0, tol_mm=full.tolerance_mm)
    assert 0 < (~free & zm.mask).sum() < zm.mask.sum()  # the prefilter leaves some pixels, not all
    assert np.all(full.residual[free] <= full.tolerance_mm + 1e-6)  # touched pixels: no residual, by the full opening
    assert fast.residual_area_mm2 == full.residual_area_mm2
    assert abs(fast.max_residual_mm - full.max_residual_mm) < 1e-6  # the fast one from the float32 surface
    over = full.residual > full.tolerance_mm
    np.testing.assert_array_equal(fast.surface[over], full.surface[over])


def test_touched_prefilter_skips_the_opening_on_a_convex_cap():
    from tpath.reach import reachable_zmap, touched

    rho = 8.0
    zm, X, Y = grid_zmap(lambda X, Y: np.sqrt(np.maximum(rho**2 - (X - 10) ** 2 - (Y - 10) ** 2, 0.0)),
                         xlim=(4, 16), ylim=(4, 16), resolution=10.0,
                         mask_fn=lambda X, Y: (X - 10) ** 2 + (Y - 10) ** 2 < 5.5**2)
    zc = np.sqrt(np.maximum(rho**2 - (X - 10) ** 2 - (Y - 10) ** 2, 1.0))  # the exact gradient on the mask
    g = tuple(np.where(zm.mask, -(a - 10) / zc, 0.0) for a in (X, Y))
    assert touched(zm, g, radius_mm=2.0, tol_mm=0.005)[zm.mask].all()
    r = reachable_zmap(zm, g, radius_mm=2.0)
    assert r.residual_area_mm2 == 0.0 and np.nanmax(r.residual) == 0.0


def _touched_by_lifting(zm, d, sel, *, radius_mm, tol_mm):
    """The pixels of ``sel`` whose tangent ball (centre = surface point + R n, n from the gradient of the
    differentials d) tpath.gouge.lift_gouges leaves where it is, built and lifted in numpy: ((H, W) bool, the
    number lifted)."""
    from tpath.gouge import lift_gouges

    iy, ix = np.nonzero(sel)
    x, y = zm.xy_of(iy, ix)
    gx, gy = d.gx[iy, ix].astype(np.float64), d.gy[iy, ix].astype(np.float64)
    cc = np.stack([x, y, zm.z[iy, ix].astype(np.float64)], 1)
    n = np.stack([-gx, -gy, np.ones_like(gx)], 1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cc2, _, k = lift_gouges(zm, cc, n, np.ones(iy.size, bool), radius_mm=radius_mm, tol_mm=tol_mm)
    want = np.zeros_like(zm.mask)
    want[iy, ix] = ~np.any(cc2 != cc, axis=1)
    return want, k


def test_touched_kernel_equals_lifting_every_tangent_ball():
    # tpath.reach.touched drops every pixel's tangent ball in one kernel: the same pixels as building the
    # balls in numpy and lifting them with tpath.gouge.lift_gouges (held to the brute-force drop height)
    from tpath.inclination import differentials
    from tpath.reach import touched

    zm, X, Y = grid_zmap(lambda X, Y: 0.6 * np.sin(1.7 * X) * np.cos(1.3 * Y) + 0.1 * X, xlim=(0, 12), ylim=(0, 9),
                         resolution=8.0, mask_fn=lambda X, Y: (X - 6) ** 2 + (Y - 4.5) ** 2 < 16)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    got = touched(zm, (d.gx, d.gy), radius_mm=1.0, tol_mm=1e-3)
    want, k = _touched_by_lifting(zm, d, zm.mask, radius_mm=1.0, tol_mm=1e-3)
    assert 0 < k < zm.mask.sum()  # both kinds: balls that touch and balls raised off a valley's far side
    assert np.array_equal(got, want)


@pytest.mark.parametrize("amp", [0.02, 0.4])
def test_touched_groups_equal_lifting_each_tangent_ball_on_rough_ground(amp):
    # the kernel drops a group of neighbouring pixels' balls over one list of candidate quarters (and each ball
    # over all tiles where the list overflows, on rough ground): the same pixels as lifting every tangent ball
    # alone, among any subset of the mask
    from tpath.inclination import differentials
    from tpath.reach import touched

    rng = np.random.default_rng(7)
    bumps = rng.normal(size=(64, 64))
    rough = lambda X, Y: 0.3 * np.sin(0.9 * X) + amp * bumps[(7 * Y).astype(int) % 64, (7 * X).astype(int) % 64]  # noqa: E731
    zm, X, Y = grid_zmap(rough, xlim=(0, 9), ylim=(0, 7), resolution=7.0,
                         mask_fn=lambda X, Y: (X - 4.5) ** 2 + 2 * (Y - 3.5) ** 2 < 16)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    where = rng.random(zm.mask.shape) < 0.7
    got = touched(zm, (d.gx, d.gy), radius_mm=0.8, tol_mm=1e-3, where=where)
    sel = zm.mask & where & np.isfinite(d.gx) & np.isfinite(d.gy)
    want, k = _touched_by_lifting(zm, d, sel, radius_mm=0.8, tol_mm=1e-3)
    assert 0 < k < sel.sum() and not got[~(zm.mask & where)].any()
    assert np.array_equal(got[sel], want[sel])


def test_reach_surface_at_some_pixels_is_the_full_one_there():
    # the scallop loop asks for the reachable surface only where it finds a scallop above h: at those pixels
    # it is the whole part's reachable surface, elsewhere the Z-map itself
    from tpath.inclination import differentials
    from tpath.reach import reach_surface_at, reachable_zmap

    R, k = 2.0, 1.5
    zm, X, Y = grid_zmap(lambda X, Y: k * np.abs(X - 5.05) + 0.05 * Y, xlim=(0, 10.1), ylim=(0, 6), resolution=10.0)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    full = reachable_zmap(zm, (d.gx, d.gy), radius_mm=R)
    where = np.zeros_like(zm.mask)
    where[20:40, 30:70] = True  # a window across the groove's bottom and its flanks
    surface, opened = reach_surface_at(zm, (d.gx, d.gy), where, radius_mm=R)
    assert opened.any() and not opened[~where].any()
    assert np.array_equal(surface[where], full.surface[where])
    assert np.array_equal(surface[~where], zm.z[~where].astype(np.float32))
    assert (full.residual[where] > full.tolerance_mm).any()  # the window holds residual


def test_planning_surface_is_the_zmap_itself_where_the_ball_reaches_everything():
    from tpath.reach import planning_surface, reachable_zmap

    zm, X, Y = grid_zmap(lambda X, Y: np.sqrt(np.maximum(900.0 - (X - 10) ** 2 - (Y - 10) ** 2, 0.0)))
    d = _gradient(zm.z, zm.resolution)
    assert planning_surface(zm, reachable_zmap(zm, d, radius_mm=2.0)) is zm


def test_planning_surface_rounds_a_groove_and_keeps_the_ball_centres():
    # a V groove narrower than the ball: the paths are planned on its opening, which the ball fills, and a ball
    # dropped on either surface stops at the same height (the opening of a dilation is the dilation itself)
    from tpath._reference import drop_centre_z
    from tpath.reach import planning_surface, reachable_zmap

    R, k = 2.0, 1.5
    zm, X, Y = grid_zmap(lambda X, Y: k * np.abs(X - 5.05) + 0.1 * Y, xlim=(0, 10.1), ylim=(0, 6), resolution=10.0)
    rc = reachable_zmap(zm, _gradient(zm.z, zm.resolution), radius_mm=R)
    zp = planning_surface(zm, rc)
    up = rc.residual > rc.tolerance_mm
    assert up.sum() > 0.2 * up.size  # the groove's bottom, 2 xt wide of 10.1 mm
    np.testing.assert_array_equal(zp.z[up], rc.surface[up])
    np.testing.assert_array_equal(zp.z[~up], zm.z[~up])
    assert np.all(zp.z >= zm.z)
    inner = (X > R + 0.2) & (X < 10.1 - R - 0.2) & (Y > R + 0.2) & (Y < 6 - R - 0.2)
    on_z = drop_centre_z(zm, X[inner], Y[inner], radius_mm=R)
    on_p = drop_centre_z(zp, X[inner], Y[inner], radius_mm=R)
    assert np.max(np.abs(on_p - on_z)) < 2e-3
