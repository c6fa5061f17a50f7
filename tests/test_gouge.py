"""Local gouge avoidance: the drop-cutter kernel and the lifted region path."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import tpath
from conftest import grid_zmap
from tpath.config import Config
from tpath._reference import drop_centre_z, drop_grid_reference
from tpath.gouge import BLOCK, _drop_grid, _drop_planes, lift_gouges
from tpath.zmap import ZMap
from tpath.surface import Surface


@settings(deadline=None, max_examples=15)
@given(st.integers(0, 10_000), st.integers(1, 37), st.integers(1, 37))
def test_drop_grid_kernel_equals_numpy_twin(seed, h, w):
    # every shape, including ones that are not a multiple of the block
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(h, w)).astype(np.float32)
    mask = rng.random((h, w)) < 0.7
    zm = ZMap(z=z, mask=mask, origin_mm=(0.0, 0.0), resolution=1.0)
    got = _drop_grid(zm)
    want = drop_grid_reference(z, mask, block=BLOCK)
    assert got[3] == BLOCK
    q = BLOCK // 2
    tiles = got[0]  # (QH, QW, q q): each quarter's pixels in row-major order, -3e38 past the image
    qh, qw = tiles.shape[:2]
    flat = tiles.reshape(qh, qw, q, q).transpose(0, 2, 1, 3).reshape(qh * q, qw * q)
    np.testing.assert_array_equal(flat[:h, :w], want[0])
    assert np.all(flat[h:] == np.float32(-3.0e38)) and np.all(flat[:, w:] == np.float32(-3.0e38))
    for a, b in zip(got[1:3], want[1:]):
        np.testing.assert_array_equal(a, b)
    assert _drop_grid(zm) is got  # cached per Z-map


@settings(deadline=None, max_examples=15)
@given(st.integers(0, 10_000))
def test_drop_kernel_equals_numpy_twin(seed):
    rng = np.random.default_rng(seed)
    zm, X, Y = grid_zmap(lambda X, Y: np.sin(X) * np.cos(0.7 * Y), xlim=(0, 6), ylim=(0, 5), resolution=5.0,
                         mask_fn=lambda X, Y: (X - 3) ** 2 + (Y - 2.5) ** 2 < 6)
    pts = np.c_[rng.uniform(0, 6, 50), rng.uniform(0, 5, 50)]
    cc = np.c_[pts, np.full(50, -5.0)]
    n = np.tile([0.0, 0.0, 1.0], (50, 1))
    # a ball far below the surface is lifted exactly to the twin's drop height
    out_cc, out_n, k = lift_gouges(zm, cc, n, np.ones(50, bool), radius_mm=1.0)
    want = drop_centre_z(zm, pts[:, 0], pts[:, 1], radius_mm=1.0)
    reach = np.isfinite(want)
    centre = out_cc + 1.0 * out_n
    assert np.allclose(centre[reach, 2], want[reach], atol=1e-6)
    assert np.allclose(np.linalg.norm(out_n, axis=1), 1.0)
    assert k == reach.sum()


def _tangent_balls_case(seed):
    """Balls tangent to a wavy surface, lifted by the kernel, against the brute-force drop height: (lifted, n)."""
    rng = np.random.default_rng(seed)
    k = rng.uniform(0.6, 1.6)
    zm, X, Y = grid_zmap(lambda X, Y: 0.8 * np.sin(k * X) * np.cos(0.7 * Y) + 0.3 * X, xlim=(0, 8), ylim=(0, 6),
                         resolution=10.0)
    from tpath.inclination import differentials

    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    rows, cols = rng.uniform(5, 55, 200), rng.uniform(5, 75, 200)
    from tpath.curves import bilinear_many
    from tpath.inclination import normals

    z, gx, gy = bilinear_many((zm.z, d.gx, d.gy), rows, cols)
    x, y = zm.xy_of(rows, cols)
    cc = np.c_[x, y, z]
    n = normals(gx, gy)
    out_cc, out_n, lifted = lift_gouges(zm, cc, n, np.ones(200, bool), radius_mm=1.0)
    centre_in = cc + n
    want = drop_centre_z(zm, centre_in[:, 0], centre_in[:, 1], radius_mm=1.0)
    centre_in = centre_in[:, 2]
    up = want > centre_in + 1e-6
    centre = out_cc + out_n
    assert lifted == up.sum()
    assert np.allclose(centre[up, 2], want[up], atol=1e-6)
    assert np.array_equal(out_cc[~up], cc[~up])
    return int(lifted), 200


@settings(deadline=None, max_examples=10)
@given(st.integers(0, 10_000))
def test_drop_kernel_prunes_exactly_for_tangent_balls(seed):
    # most balls are clear (pruned), some touch elsewhere (lifted), on some surfaces none:
    # every one must match the brute-force drop height over every pixel
    lifted, n = _tangent_balls_case(seed)
    assert lifted < n


def test_tangent_balls_exercise_both_kinds():
    # on these surfaces both kinds occur: balls left where they are and balls lifted
    counts = [_tangent_balls_case(seed)[0] for seed in (0, 1, 2)]
    assert all(0 < c < 200 for c in counts), counts


def test_narrow_valley_is_lifted_not_gouged():
    # a V-groove narrower than the ball: a ball tangent on one flank would cut the other
    f = lambda x, y: 3.0 + 0.9 * np.abs(x - 10.0) ** 1.2  # noqa: E731
    s = Surface.from_function(lambda x, y: np.minimum(f(x, y), 8.0), (0, 20), (0, 12), 81)
    r = tpath.plan(s, Config().replace(**{"image.resolution_px_per_mm": 5.0}))
    assert r.metrics["n_gouge_lifted"] == r.toolpath.n_lifted > 0
    for name, bm in r.benchmarks.items():  # the iso-planar paths run the same check and count it too
        assert bm.toolpath.n_lifted > 0, name
    assert r.metrics["max_gouge_mm"] < 0.02  # the residue between lifted points, against mm without lifting
    tp = r.toolpath
    assert np.allclose(tp.center, tp.cc + 2.0 * tp.normal)


@settings(deadline=None, max_examples=8)
@given(st.integers(0, 10_000))
def test_drop_lanes_kernel_equals_one_pixel_kernel(seed):
    # the lanes kernel only skips quarter rows that the pixel test would skip: the same heights and pixels, bit for bit
    from tpath import runtime
    from tpath.curves import bilinear_many
    from tpath.inclination import differentials, normals
    from tpath.kernels import dropcutter

    rng = np.random.default_rng(seed)
    k = rng.uniform(0.6, 1.6)
    zm, X, Y = grid_zmap(lambda X, Y: 0.8 * np.sin(k * X) * np.cos(0.7 * Y) + 0.3 * X, xlim=(0, 8), ylim=(0, 6),
                         resolution=10.0, mask_fn=lambda X, Y: (X - 4) ** 2 + (Y - 3) ** 2 < 9 + 3 * np.sin(5 * X))
    w = zm.z.shape[1] - 3  # any width: the quarters' tiles are padded
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    rows, cols = rng.uniform(0, zm.z.shape[0], 300), rng.uniform(0, w, 300)
    z, gx, gy = bilinear_many((zm.z, d.gx, d.gy), rows, cols)
    ok = np.isfinite(z) & np.isfinite(gx) & np.isfinite(gy)
    x, y = zm.xy_of(rows[ok], cols[ok])
    centre = np.c_[x, y, z[ok]] + normals(gx[ok], gy[ok])
    centre[::3, 2] -= rng.uniform(0, 2, centre[::3].shape[0])  # some balls well inside the surface
    zm = ZMap(z=np.ascontiguousarray(zm.z[:, :w]), mask=np.ascontiguousarray(zm.mask[:, :w]), origin_mm=zm.origin_mm,
              resolution=zm.resolution)
    zg, bmax, qmax, block = _drop_grid(zm)
    assert block == 8 and zg.shape[2] == 16 and zg.ctypes.data % 64 == 0
    smax, qplane, bplane, splane = _drop_planes(zm)
    h = zm.z.shape[0]
    nrm = normals(gx[ok], gy[ok])
    hints = {"normal": np.ascontiguousarray(nrm / np.linalg.norm(nrm, axis=1, keepdims=True)),
             "none": np.zeros_like(nrm),  # no tangent plane: every tile on its maxima alone
             "random": rng.normal(size=nrm.shape) * [1.0, 1.0, 0.0] + [0.0, 0.0, 0.3]}  # any normal: still exact
    hints["random"] = np.ascontiguousarray(hints["random"] / np.linalg.norm(hints["random"], axis=1, keepdims=True))
    out = []
    for lanes in (False, True):
        for hint in hints.values():
            zc, pix = np.empty(centre.shape[0]), np.empty((centre.shape[0], 2), np.int32)
            sup = block * dropcutter.SUPER
            xs, ys = np.empty(smax.shape[1] * sup), np.empty(smax.shape[0] * sup)
            args = (h, w, bmax, qmax, smax, qplane, bplane, splane, block, zm.origin_mm[0], zm.origin_mm[1],
                    zm.resolution, 1.0, zc, pix, xs, ys)
            with runtime.kernel_settings(lanes=lanes):
                dropcutter.drop(np.ascontiguousarray(centre), hint, zg, zg, *args, lanes)
            out.append((zc, pix))
    for zc, pix in out[1:]:  # lanes or not, tangent planes or not: the same bits
        assert np.array_equal(out[0][0], zc) and np.array_equal(out[0][1], pix)
    lifted = out[0][1][:, 0] >= 0
    assert 0 < lifted.sum() < lifted.size  # both kinds: balls left where they are and balls lifted


def test_surface_top_is_the_highest_masked_height():
    from tpath.gouge import surface_top

    rng = np.random.default_rng(5)
    z = rng.normal(size=(37, 45)).astype(np.float32)
    mask = rng.random((37, 45)) < 0.5
    z[~mask] += 100.0  # heights off the mask never count
    zm = ZMap(z=z, mask=mask, origin_mm=(0.0, 0.0), resolution=1.0)
    assert surface_top(zm) == float(z[mask].max())
    assert surface_top(ZMap(z=z, mask=np.zeros_like(mask), origin_mm=(0.0, 0.0), resolution=1.0)) == 0.0


def test_grids_are_kept_per_zmap_arrays():
    # the drop-cutter's grid is made once per Z-map and made again for new height or mask arrays
    from tpath.zmap import kept

    rng = np.random.default_rng(2)
    zm = ZMap(z=rng.normal(size=(20, 24)).astype(np.float32), mask=np.ones((20, 24), bool), origin_mm=(0.0, 0.0),
              resolution=1.0)
    first = _drop_grid(zm)
    assert _drop_grid(zm) is first
    zm.z = zm.z + np.float32(1.0)
    again = _drop_grid(zm)
    assert again is not first and np.array_equal(again[1], first[1] + np.float32(1.0))
    calls = []
    assert kept(zm, "x", lambda: calls.append(1) or 5, key=1) == 5 == kept(zm, "x", lambda: calls.append(1) or 6, key=1)
    assert kept(zm, "x", lambda: 7, key=2) == 7 and calls == [1]
