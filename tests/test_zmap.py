"""Z-map kernel: exact ray casting heights, fill rule, image geometry."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from tpath.surface import Surface
from tpath.zmap import image_geometry, rasterise, zmap


def ray_zmap(mesh: trimesh.Trimesh, zm):
    """Highest hit of a ray along -Z through every pixel centre (trimesh's exact ray caster)."""
    xs, ys = zm.centres()
    X, Y = np.meshgrid(xs, ys)
    top = mesh.bounds[1, 2] + 10.0
    orig = np.stack([X.ravel(), Y.ravel(), np.full(X.size, top)], 1)
    d = np.tile([0.0, 0.0, -1.0], (X.size, 1))
    loc, ri, _ = mesh.ray.intersects_location(orig, d, multiple_hits=True)
    z = np.full(X.size, -np.inf)
    np.maximum.at(z, ri, loc[:, 2])
    return z.reshape(X.shape)


def test_geometry_follows_spec():
    x0, y0, w, h = image_geometry((0.0, 0.0, 10.0, 5.0), 10.0, 1.0)
    assert (x0, y0, w, h) == (-1.0, -1.0, 120, 70)
    x0, y0, w, h = image_geometry((0.0, 0.0, 10.01, 5.0), 10.0, 1.0)
    assert w == 121  # ceil


def test_sphere_matches_ray_casting():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    mesh.apply_translation([0.31, 0.17, 2.0])
    s = Surface.from_arrays(mesh.vertices, mesh.faces, name="sphere")
    zm = zmap(s, 4.0, 1.0)
    zr = ray_zmap(mesh, zm)
    hit = np.isfinite(zr)
    assert np.array_equal(hit, zm.mask)
    assert np.max(np.abs(zm.z[hit] - zr[hit].astype(np.float32))) <= 4 * np.finfo(np.float32).eps * 12
    assert np.all(np.isnan(zm.z[~zm.mask]))


def test_grid_aligned_edges_have_no_holes_or_double_hits():
    # vertices exactly on pixel centres, so every shared edge runs through pixel centres:
    # the top-left rule gives each centre to exactly one triangle
    from tpath.zmap import ZMap, hidden_faces

    res = 2.0
    xs = (np.arange(11) + 0.5) / res
    X, Y = np.meshgrid(xs, xs)
    s = Surface.from_function(lambda x, y: 0.1 * x + 0.2 * y, (xs[0], xs[-1]), (xs[0], xs[-1]), 11)
    z, mask = rasterise(s.vertices, s.faces, origin_mm=(0.0, 0.0), shape=(12, 12), resolution=res)
    # centres on the outer boundary: top and left edges are owned, bottom and right are not
    expect = np.zeros((12, 12), bool)
    expect[1:11, 0:10] = True
    assert np.array_equal(mask, expect)
    assert np.allclose(z[mask], (0.1 * X + 0.2 * Y).astype(np.float32)[expect[:11, :11]], atol=1e-6)
    zm = ZMap(z=z, mask=mask, origin_mm=(0.0, 0.0), resolution=res)
    covered, hidden = hidden_faces(s, zm)
    assert covered.sum() == mask.sum()  # no double hits
    assert hidden.sum() == 0


def test_closed_solid_top_skin_is_first_hit():
    box = trimesh.creation.box(extents=(10, 8, 4))  # z in [-2, 2]
    s = Surface.from_arrays(box.vertices, box.faces, name="box")
    zm = zmap(s, 5.0, 1.0)
    assert np.allclose(zm.z[zm.mask], 2.0)
    assert zm.mask.sum() == 50 * 40


@settings(deadline=None, max_examples=15)
@given(st.integers(min_value=1, max_value=40), st.integers(min_value=0, max_value=10_000))
def test_random_soup_properties(n_tri, seed):
    rng = np.random.default_rng(seed)
    v = rng.uniform(0, 10, size=(3 * n_tri, 3))
    f = np.arange(3 * n_tri).reshape(-1, 3)
    z, mask = rasterise(v, f, origin_mm=(0.0, 0.0), shape=(20, 20), resolution=2.0)
    # never above the vertex range; adding triangles never lowers a pixel
    assert np.all(z[mask] <= v[:, 2].max() + 1e-5) and np.all(z[mask] >= v[:, 2].min() - 1e-5)
    z2, mask2 = rasterise(v[: 3 * max(1, n_tri // 2)], f[: max(1, n_tri // 2)], origin_mm=(0.0, 0.0), shape=(20, 20), resolution=2.0)
    assert np.all(mask[mask2])
    assert np.all(z[mask2] >= z2[mask2])
    # equals the numpy twin
    from tpath._reference import rasterise_reference

    zr, mr = rasterise_reference(v, f, origin_mm=(0.0, 0.0), shape=(20, 20), resolution=2.0)
    assert np.array_equal(mr, mask)
    assert np.allclose(zr[mr], z[mask], atol=1e-5)


def test_max_pixels_is_refused():
    from tpath.errors import ConfigError

    with pytest.raises(ConfigError, match="max_pixels"):
        image_geometry((0, 0, 1000, 1000), 100.0, 1.0, max_pixels=1000)


def test_widened_adds_background_columns_only():
    from tpath.zmap import ZMap, widened

    z = np.arange(3 * 21, dtype=np.float32).reshape(3, 21)
    mask = z % 3 != 0
    zm = ZMap(z=np.where(mask, z, np.nan).astype(np.float32), mask=mask, origin_mm=(1.5, -2.0), resolution=4.0,
              margin_mm=0.5)
    wz = widened(zm)
    assert wz.shape == (3, 32) and wz.origin_mm == zm.origin_mm and wz.resolution == 4.0 and wz.margin_mm == 0.5
    assert np.array_equal(wz.z[:, :21], zm.z, equal_nan=True) and np.array_equal(wz.mask[:, :21], mask)
    assert np.all(np.isnan(wz.z[:, 21:])) and not wz.mask[:, 21:].any()
    assert widened(wz) is wz and widened(zm, 7) is zm  # already whole blocks
    assert widened(zm, 4).shape == (3, 24)


def test_widened_raster_is_the_widened_image():
    # rasterising the wider grid gives the W-wide Z-map with background columns added, bit for bit
    from tpath.zmap import cropped, image_shape, widened, zmap

    s = Surface.from_function(lambda x, y: 3 + 0.2 * np.sin(x) * y, (0, 10.3), (0, 8), (23, 17), name="hf")
    plain = zmap(s, 5.0, 1.0)
    wide = zmap(s, 5.0, 1.0, columns_multiple=16)
    assert plain.shape[1] % 16 != 0 and wide.shape[1] % 16 == 0 and image_shape(s, 5.0, 1.0) == plain.shape
    ref = widened(plain)
    assert wide.shape == ref.shape and wide.origin_mm == ref.origin_mm
    assert np.array_equal(wide.z, ref.z, equal_nan=True) and np.array_equal(wide.mask, ref.mask)
    back = cropped(wide, plain.shape[1])
    assert np.array_equal(back.z, plain.z, equal_nan=True) and np.array_equal(back.mask, plain.mask)
