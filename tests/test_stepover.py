"""Side step for a scallop height: flat formula and the exact convex-circle geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import grid_zmap
from tpath.inclination import differentials
from tpath.stepover import convex_curvature, step_mm


def cusp_height(r, rho, ds):
    """Scallop between two balls of radius r tangent to a circle of radius rho, ds apart along it."""
    phi = ds / rho
    a = rho + r  # ball centres on a circle of radius a, half-angle phi/2 apart
    # cusp on the bisector at distance t from the centre: |t e - a (cos, sin)| = r
    c = math.cos(phi / 2)
    t = a * c - math.sqrt(r * r - (a * math.sin(phi / 2)) ** 2)  # the lower intersection
    return t - rho


def test_flat_step_is_exact():
    ds = step_mm(2.0, 0.25)
    assert math.isclose(2.0 - math.sqrt(4.0 - (ds / 2) ** 2), 0.25, rel_tol=1e-12)


@pytest.mark.parametrize("rho", [5.0, 20.0, 100.0])
def test_convex_step_leaves_exactly_h(rho):
    ds = step_mm(2.0, 0.25, 1.0 / rho)
    assert ds < step_mm(2.0, 0.25)
    assert math.isclose(cusp_height(2.0, rho, ds), 0.25, rel_tol=1e-9)


@pytest.mark.parametrize("rho", [1e3, 1e5, 2.5e6, 1e9])
def test_nearly_flat_step_leaves_h_and_never_collapses(rho):
    # a curvature of tessellation noise (2.5e6 mm: 4e-7 / mm) once rounded cos(phi / 2) to 1 and gave a
    # quarter of the flat step: now the step leaves h to 1e-9 and lies within kappa (R + h) of flat
    from tpath.eikonal import local_steps

    flat = step_mm(2.0, 0.25)
    ds = step_mm(2.0, 0.25, 1.0 / rho)
    assert flat * (1.0 - 2.25 / rho) <= ds <= flat
    if rho <= 1e5:  # (beyond, the cusp height itself cancels in float64)
        assert math.isclose(cusp_height(2.0, rho, ds), 0.25, rel_tol=1e-9)
    ks = np.array([0.0, 1e-9, 1.0 / rho, 0.3, 50.0])
    assert np.array_equal(local_steps(ks, radius_mm=2.0, scallop_mm=0.25),
                          np.array([step_mm(2.0, 0.25, k) for k in ks], dtype=np.float32))
    grid = np.logspace(-10, 1, 400)
    assert np.all(np.diff([step_mm(2.0, 0.25, k) for k in grid]) <= 1e-15)  # never larger for a tighter bend


@pytest.mark.parametrize("res", [10.0, 40.0])  # 40 px/mm goes through the decimated path
def test_convex_curvature_of_a_sphere_at_ball_scale(res):
    rs = 50.0
    zm, X, Y = grid_zmap(lambda X, Y: np.sqrt(rs**2 - (X - 10) ** 2 - (Y - 10) ** 2), resolution=res)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    k = convex_curvature(d.gx, d.gy, zm.mask, resolution=zm.resolution, scale_mm=2.0)
    q = int(res * 6)
    c = k[q:-q, q:-q]
    assert np.all(np.abs(c - 1 / rs) < 0.1 / rs)  # within 10 %, slightly high (conservative) on slopes
    bowl, *_ = grid_zmap(lambda X, Y: 0.01 * ((X - 10) ** 2 + (Y - 10) ** 2))
    d = differentials(bowl.z, bowl.mask, resolution=bowl.resolution)
    assert np.all(convex_curvature(d.gx, d.gy, bowl.mask, resolution=10.0, scale_mm=2.0) == 0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_curvature_kernel_equals_numpy_twin(seed):
    from tpath._reference import convex_curvature_reference

    rng = np.random.default_rng(seed)
    h, w = rng.integers(30, 90, 2)
    gx = np.cumsum(rng.normal(size=(h, w)), axis=1).astype(np.float32) * 0.02
    gy = np.cumsum(rng.normal(size=(h, w)), axis=0).astype(np.float32) * 0.02
    yy, xx = np.mgrid[0:h, 0:w]
    mask = (yy - h / 2) ** 2 / (h / 2.2) ** 2 + (xx - w / 2) ** 2 / (w / 2.2) ** 2 <= 1.0
    mask &= rng.random((h, w)) < 0.97  # holes: boxes partly off the surface
    gx[~mask] = np.nan
    gy[~mask] = np.nan
    scale = float(rng.uniform(0.5, 2.0))
    got = convex_curvature(gx, gy, mask, resolution=10.0, scale_mm=scale)
    want = convex_curvature_reference(gx, gy, mask, resolution=10.0, scale_mm=scale)
    assert np.array_equal(got > 0, want > 0)  # the same pixels defined and convex
    assert np.max(np.abs(got - want)) <= 1e-5 * max(1.0, float(want.max()))


@pytest.mark.parametrize("res, scale", [(10.0, 2.0), (25.0, 2.0)])  # 25 px/mm: the block-averaged branch
def test_curvature_of_a_widened_image_is_the_same(res, scale):
    # a surface up to the right edge, then background columns added (tpath.zmap.widened): no box centred past the
    # edge has more than half its pixels on the surface, so no value near the edge changes
    rng = np.random.default_rng(3)
    h, w = 90, 61
    y, x = np.mgrid[0:h, 0:w] / res
    gx = (0.2 * x + 0.05 * np.sin(3 * y)).astype(np.float32)
    gy = (-0.1 * y + 0.03 * x * x).astype(np.float32)
    mask = rng.random((h, w)) < 0.97
    want = convex_curvature(gx, gy, mask, resolution=res, scale_mm=scale)
    pad = lambda a, v: np.concatenate([a, np.full((h, 19), v, dtype=a.dtype)], axis=1)  # noqa: E731
    got = convex_curvature(pad(gx, np.nan), pad(gy, np.nan), pad(mask, False), resolution=res, scale_mm=scale)
    assert np.array_equal(got[:, :w], want) and np.any(want > 0)


@pytest.mark.parametrize("f, shape", [(2, (61, 90)), (3, (64, 77)), (5, (23, 41))])
def test_block_means_equal_numpy_twin(f, shape):
    from tpath import runtime
    from tpath._reference import block_means_reference
    from tpath.kernels import blocks

    runtime.ensure_init()
    rng = np.random.default_rng(f)
    h, w = shape
    gx = rng.normal(size=shape).astype(np.float32)
    gy = rng.normal(size=shape).astype(np.float32)
    mask = rng.random(shape) < 0.6
    mask[: 2 * f, : 2 * f] = False  # whole blocks off the surface: NaN means
    gx[~mask] = np.nan
    gy[~mask] = np.nan
    hs, ws = -(-h // f), -(-w // f)
    got = [np.empty((hs, ws), np.float32), np.empty((hs, ws), np.float32), np.empty((hs, ws), np.uint8)]
    blocks.block_means(gx, gy, mask.astype(np.uint8), f, *got)
    want = block_means_reference(gx, gy, mask, f)
    for g, wnt in zip(got[:2], want[:2]):
        assert np.array_equal(np.isnan(g), np.isnan(wnt)) and np.isnan(g[0, 0])
        ok = ~np.isnan(wnt)
        np.testing.assert_allclose(g[ok], wnt[ok], rtol=1e-6, atol=0)
    assert np.array_equal(got[2].view(bool), want[2]) and want[2].any() and not want[2].all()
    small = rng.normal(size=(hs, ws)).astype(np.float32)
    out = np.empty(shape, np.float32)
    blocks.spread_blocks(small, mask.astype(np.uint8), f, out)
    yy, xx = np.mgrid[0:h, 0:w]
    assert np.array_equal(out, np.where(mask, small[yy // f, xx // f], 0).astype(np.float32))


@pytest.mark.parametrize("res", [20.0, 40.0])
def test_decimated_curvature_is_the_twin_on_block_means(res):
    # the decimated path is exactly: block means, the full-resolution kernel on them, each block's value to its pixels
    from tpath._reference import block_means_reference

    zm, X, Y = grid_zmap(lambda X, Y: 5.0 - 0.02 * (X - 3) ** 2 - 0.01 * (Y + 2) ** 2 + 0.3 * np.sin(0.2 * X), resolution=res)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    f = int(2.0 * res // 20)
    assert f >= 2
    got = convex_curvature(d.gx, d.gy, zm.mask, resolution=res, scale_mm=2.0)
    gxs, gys, on = block_means_reference(d.gx, d.gy, zm.mask, f)
    small = convex_curvature(gxs, gys, on, resolution=res / f, scale_mm=2.0)
    h, w = zm.mask.shape
    yy, xx = np.mgrid[0:h, 0:w]
    want = np.where(zm.mask, small[yy // f, xx // f], 0)
    assert np.max(np.abs(got - want)) <= 1e-6 * float(want.max()) and want.max() > 0


@pytest.mark.parametrize("res", [10.0, 23.0, 41.0])  # full-size curvature (f = 1), and on 2 x 2 and 4 x 4 blocks
def test_region_curvature_is_the_per_region_maximum_of_the_image(res):
    from tpath.label_stats import label_stats
    from tpath.stepover import region_curvature

    zm, X, Y = grid_zmap(lambda X, Y: 5.0 - 0.02 * (X - 3) ** 2 - 0.01 * (Y + 2) ** 2 + 0.3 * np.sin(0.5 * X) * np.cos(0.4 * Y),
                         resolution=res)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    h, w = zm.mask.shape
    rng = np.random.default_rng(int(res))
    labels = (np.arange(w)[None, :] * 5 // w + 5 * (np.arange(h)[:, None] * 3 // h)).astype(np.int32) + np.zeros((h, w), np.int32)
    labels[rng.random((h, w)) < 0.05] = -1
    labels[:3, :3] = 1  # a few labelled pixels off the mask count with the value 0 there, as in the image
    mask = zm.mask.copy()
    mask[:3, :3] = False
    exclude = rng.random((h, w)) < 0.3
    n = 16  # label 15 has no pixel: 0
    kappa = convex_curvature(d.gx, d.gy, mask, resolution=res, scale_mm=2.0)
    want = np.maximum(label_stats(labels, kappa, n, exclude=exclude).max, 0.0)
    got = region_curvature(labels, d.gx, d.gy, mask, n, resolution=res, scale_mm=2.0, exclude=exclude)
    assert np.array_equal(got, want) and want[15] == 0 and np.count_nonzero(want) >= 10


def test_curvature_at_the_papers_resolution_is_the_full_size_one():
    # 10 px/mm and R = 2 mm (20 px across the ball): no block averaging, whose coarser curvature let the
    # scallop of the bundled face relief grow from 0.26 to 0.36 mm
    from tpath._reference import convex_curvature_reference

    zm, X, Y = grid_zmap(lambda X, Y: 0.6 * np.sin(1.7 * X) * np.cos(1.3 * Y), resolution=10.0)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    got = convex_curvature(d.gx, d.gy, zm.mask, resolution=10.0, scale_mm=2.0)
    want = convex_curvature_reference(d.gx, d.gy, zm.mask, resolution=10.0, scale_mm=2.0)
    assert np.array_equal(got > 0, want > 0) and np.max(np.abs(got - want)) <= 1e-5 * float(want.max())
