"""Gradient, inclination and curvature kernels against exact answers and their numpy twin."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import grid_zmap
from tpath._reference import derivatives_reference
from tpath.inclination import differentials, normals


def test_tilted_plane_exact_to_the_border():
    a, b = 0.3, -0.45
    disk = lambda X, Y: (X - 10) ** 2 + (Y - 10) ** 2 < 64  # noqa: E731  (a round border)
    zm, X, Y = grid_zmap(lambda X, Y: a * X + b * Y + 2.0, mask_fn=disk)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    m = zm.mask
    assert np.max(np.abs(d.gx[m] - a)) < 2e-5
    assert np.max(np.abs(d.gy[m] - b)) < 2e-5
    assert np.max(np.abs(d.theta[m] - np.arctan(np.hypot(a, b)))) < 2e-5
    assert np.all(np.isnan(d.theta[~m])) and np.all(np.isnan(d.gx[~m]))
    n = normals(d.gx[m], d.gy[m])
    exact = np.array([-a, -b, 1.0]) / np.linalg.norm([-a, -b, 1.0])
    assert np.max(np.abs(n - exact)) < 2e-5


def test_normal_signs_follow_wcs_axes():
    # z rises along +Y only: the normal leans towards -Y, whatever the row order
    zm, X, Y = grid_zmap(lambda X, Y: 0.5 * Y)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    n = normals(d.gx, d.gy)
    assert np.all(n[..., 1] < 0) and np.allclose(n[..., 0], 0, atol=1e-5)  # float32 rounding at the border


def test_sphere_cap_inclination_and_curvature():
    rs = 30.0
    zm, X, Y = grid_zmap(
        lambda X, Y: np.sqrt(np.maximum(rs**2 - (X - 10) ** 2 - (Y - 10) ** 2, 0.0)),
        resolution=20.0,
    )
    d = differentials(zm.z.astype(np.float64).astype(np.float32), zm.mask, resolution=zm.resolution)
    r = np.hypot(X - 10, Y - 10)
    exact = np.arcsin(r / rs)  # theta = asin(r / R) on a sphere
    # Sobel's truncation error on a curved surface: O(h^2) with h = 0.05 mm
    assert np.max(np.abs(d.theta - exact)) < 2e-3
    # a dome bends down: H = -1/R, to the float32 noise of second differences at 20 px/mm
    assert abs(np.median(d.mean_curvature) + 1 / rs) < 2e-3


def test_saddle_has_zero_mean_curvature_at_its_centre():
    zm, X, Y = grid_zmap(lambda X, Y: ((X - 10) ** 2 - (Y - 10) ** 2) / 40.0)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    c = zm.z.shape[0] // 2
    assert abs(d.mean_curvature[c, c]) < 1e-2
    # the Sobel derivative of a quadratic is exact: dz/dx = (x - 10)/20, dz/dy = -(y - 10)/20
    assert np.allclose(d.gx[1:-1, 1:-1], ((X - 10) / 20)[1:-1, 1:-1], atol=2e-5)
    assert np.allclose(d.gy[1:-1, 1:-1], (-(Y - 10) / 20)[1:-1, 1:-1], atol=2e-5)


@settings(deadline=None, max_examples=20)
@given(st.integers(0, 10_000), st.integers(3, 30), st.integers(3, 30))
def test_kernel_equals_numpy_twin(seed, h, w):
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(h, w)).astype(np.float32)
    mask = rng.random((h, w)) < 0.7
    d = differentials(z, mask, resolution=3.0)
    ref = derivatives_reference(z, mask, 3.0)
    for got, want in zip((d.gx, d.gy, d.theta, d.mean_curvature), ref):
        assert np.array_equal(np.isnan(got), np.isnan(want))
        assert np.allclose(got[mask], want[mask], rtol=1e-4, atol=1e-4)


@settings(deadline=None, max_examples=25)
@given(st.integers(0, 10_000), st.integers(1, 40), st.sampled_from([16, 32, 48, 64, 80]),
       st.sampled_from([0.6, 0.95, 1.0]), st.booleans())
def test_simd_lanes_give_the_bits_of_one_pixel_at_a_time(seed, h, w, keep, creases):
    # every lane count that divides W, edge rows (h = 1, 2) and holes included, creases too
    rng = np.random.default_rng(seed)
    z = (rng.normal(size=(h, w)) * 3.0 + 20.0).astype(np.float32)
    mask = rng.random((h, w)) < keep
    angle = 0.3 if creases else None
    one = differentials(z, mask, resolution=3.0, lanes=0, crease_angle_rad=angle)
    for lanes in (4, 8, 16):
        d = differentials(z, mask, resolution=3.0, lanes=lanes, crease_angle_rad=angle)
        for got, want in zip((d.gx, d.gy, d.theta, d.mean_curvature), (one.gx, one.gy, one.theta, one.mean_curvature)):
            assert np.array_equal(got, want, equal_nan=True), lanes
        if creases:
            assert np.array_equal(d.crease, one.crease)


def test_gradient_keeps_float32_accuracy_on_high_ground():
    # heights near 40 mm, slopes up to ~1: reassociated Sobel sums lose ~1e-5 mm/mm; differences first keep ~1e-7
    zm, X, Y = grid_zmap(lambda X, Y: 40.0 + 0.02 * (X - 10) ** 2 - 0.03 * (X - 10) * (Y - 10) + np.sin(Y / 3.0),
                         resolution=20.0, xlim=(0.0, 25.6), ylim=(0.0, 25.6))
    assert zm.z.shape[1] % 16 == 0
    q = zm.z.astype(np.float64)
    gx = ((q[:-2, 2:] - q[:-2, :-2]) + 2 * (q[1:-1, 2:] - q[1:-1, :-2]) + (q[2:, 2:] - q[2:, :-2])) * 20.0 / 8
    gy = ((q[2:, :-2] - q[:-2, :-2]) + 2 * (q[2:, 1:-1] - q[:-2, 1:-1]) + (q[2:, 2:] - q[:-2, 2:])) * 20.0 / 8
    for lanes in (0, 16):
        d = differentials(zm.z, zm.mask, resolution=20.0, lanes=lanes)
        assert np.max(np.abs(d.gx[1:-1, 1:-1] - gx)) < 4e-7
        assert np.max(np.abs(d.gy[1:-1, 1:-1] - gy)) < 4e-7
        assert np.max(np.abs(d.theta[1:-1, 1:-1] - np.arctan(np.hypot(gx, gy)))) < 4e-7


def test_lane_count_follows_the_width_and_the_buffers():
    from tpath import runtime
    from tpath.inclination import lane_count

    runtime.ensure_init()
    m = np.ones((8, 2048), dtype=bool)
    z = np.zeros((8, 2048), dtype=np.float32)
    assert lane_count(z, m) == 16
    assert lane_count(z[:, :1016].copy(), m[:, :1016].copy()) == 8
    assert lane_count(z[:, :1020].copy(), m[:, :1020].copy()) == 4
    assert lane_count(z[:, :1021].copy(), m[:, :1021].copy()) == 0
    shifted = np.zeros(8 * 64 + 1, dtype=np.float32)[1:].reshape(8, 64)  # 4 bytes past a 16-byte boundary
    assert lane_count(shifted, np.ones((8, 64), dtype=bool)) == 0
    d = differentials(shifted, np.ones((8, 64), dtype=bool), resolution=1.0)  # falls back, same answer
    assert np.all(d.gx[1:-1, 1:-1] == 0)
    with pytest.raises(ValueError, match="lanes"):
        differentials(z[:, :1020].copy(), m[:, :1020].copy(), resolution=1.0, lanes=8)
    with pytest.raises(ValueError, match="lanes"):
        differentials(shifted, np.ones((8, 64), dtype=bool), resolution=1.0, lanes=4)


@pytest.mark.parametrize("align", [16, 32, 64])
def test_aligned_empty_starts_on_the_boundary(align):
    from tpath.arrays import aligned_empty

    for shape in [(3, 5), (1020, 7), 11]:
        a = aligned_empty(shape, np.float32, align=align)
        assert a.ctypes.data % align == 0 and a.flags.c_contiguous and a.dtype == np.float32
        assert a.shape == ((shape,) if isinstance(shape, int) else shape)


def test_lanes_fit_wants_one_width_a_multiple_of_4_and_aligned_buffers():
    from tpath import runtime
    from tpath.arrays import lanes_fit

    runtime.ensure_init()
    f = np.zeros((3, 8), np.float32)
    u = np.zeros((3, 8), np.uint8)
    assert lanes_fit(f, u) and lanes_fit(u)
    assert not lanes_fit(np.zeros((3, 6), np.float32))  # width
    assert not lanes_fit(f, np.zeros((3, 12), np.uint8))  # two widths
    assert not lanes_fit(np.zeros((0, 8), np.float32)) and not lanes_fit(np.zeros(8, np.float32)) and not lanes_fit()
    off = np.zeros(3 * 8 + 1, np.float32)[1:].reshape(3, 8)  # 4 bytes past a 16-byte boundary
    assert not lanes_fit(off)
    assert lanes_fit(np.zeros(3 * 8 + 4, np.uint8)[4:].reshape(3, 8))  # uint8: 4-byte groups need 4 bytes
    assert not lanes_fit(np.asfortranarray(np.zeros((4, 8), np.float32)))  # not C-contiguous
