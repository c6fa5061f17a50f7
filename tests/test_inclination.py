"""Gradient, inclination and curvature kernels against exact answers and their numpy twin."""

from __future__ import annotations

import numpy as np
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
