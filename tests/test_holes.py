"""Holes in scanned Z-maps: small ones bridged from their rim, large ones kept as boundaries."""

from __future__ import annotations

import numpy as np

from tpath.config import Config
from tpath.holes import bridge_holes, harmonic_fill, holes
from tpath.pipeline import plan
from tpath.surface import Surface
from tpath.zmap import ZMap


def _disc(h, w, cy, cx, r):
    yy, xx = np.mgrid[:h, :w]
    return (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r


def test_holes_are_enclosed_components_only():
    mask = np.ones((40, 50), bool)
    mask[:, :3] = False  # touches the border: outside, not a hole
    mask[_disc(40, 50, 10, 20, 2)] = False
    mask[_disc(40, 50, 28, 35, 5)] = False
    lab, n = holes(mask)
    assert n == 2
    assert np.all(lab[:, :3] == 0)
    assert {int((lab == k).sum()) for k in (1, 2)} == {int(_disc(40, 50, 10, 20, 2).sum()),
                                                       int(_disc(40, 50, 28, 35, 5).sum())}


def test_harmonic_fill_reproduces_a_plane():
    yy, xx = np.mgrid[:30, :30].astype(np.float64)
    z = 0.3 * xx - 0.1 * yy + 2.0  # harmonic: the discrete Laplace fill is exact
    fill = _disc(30, 30, 15, 14, 6)
    out = harmonic_fill(np.where(fill, 0.0, z), fill)
    np.testing.assert_allclose(out[fill], z[fill], atol=1e-5)
    np.testing.assert_array_equal(out[~fill], z[~fill].astype(np.float32))


def test_bridge_holes_fills_those_below_the_ball_only():
    res, R = 10.0, 2.0
    h, w = 120, 160
    yy, xx = np.mgrid[:h, :w]
    z = (0.02 * xx + 0.01 * yy).astype(np.float32)
    mask = np.ones((h, w), bool)
    small = _disc(h, w, 30, 30, 12)  # 1.2 mm < R: bridged
    large = _disc(h, w, 70, 100, 30)  # 3 mm > R: kept
    mask[small | large] = False
    zm = ZMap(z=np.where(mask, z, np.nan).astype(np.float32), mask=mask, origin_mm=(0.0, 0.0), resolution=res)
    out, br = bridge_holes(zm, radius_mm=R)
    assert br.n_bridged == 1 and br.n_kept == 1
    np.testing.assert_array_equal(br.bridged, small)
    assert br.area_mm2 == small.sum() / res**2
    np.testing.assert_array_equal(out.mask, mask | small)
    np.testing.assert_allclose(out.z[small], z[small], atol=1e-4)  # a plane, filled exactly
    assert np.all(np.isnan(out.z[large]))


def scan_surface():
    """A scan-like patch: a dome with noise, two small holes (bridged) and one larger than the ball (kept)."""
    n = 241
    pix = 0.1
    yy, xx = np.mgrid[:n, :n] * pix
    rng = np.random.default_rng(5)
    z = 6.0 - 0.02 * ((xx - 12) ** 2 + (yy - 12) ** 2) + 0.01 * rng.standard_normal((n, n))
    mask = np.ones((n, n), bool)
    for cx, cy, r in ((6.0, 6.0, 0.6), (17.0, 7.0, 0.9), (14.0, 16.0, 3.5)):
        mask &= (xx - cx) ** 2 + (yy - cy) ** 2 > r * r
    return Surface.from_heightmap(z, pixel_mm=pix, mask=mask, name="scan")


def test_scan_with_holes_plans_without_gouge():
    r = plan(scan_surface(), Config.from_dict({"evaluation": {"benchmarks": False}}))
    assert r.status == "ok"
    assert r.mesh_info["n_holes_bridged"] == 2 and r.mesh_info["n_holes_kept"] == 1
    # the two small holes' area, up to a pixel ring of the Z-map's and the mesh's own sampling
    want = np.pi * (0.6**2 + 0.9**2)
    assert abs(r.mesh_info["bridged_area_mm2"] - want) < 0.35 * want
    assert r.image.mask.sum() > 0 and r.metrics["max_gouge_mm"] <= 0.01
    assert r.metrics["max_scallop_mm"] <= 1.04 * Config().tool.scallop_mm  # against the reachable surface
