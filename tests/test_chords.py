"""No gouge between path points: chord refinement on a rough, terrain-like surface."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import grid_zmap
from tpath._reference import drop_centre_z
from tpath.chords import chord_gouges, refine_chords
from tpath.config import Config
from tpath.errors import PlanningError
from tpath.pipeline import plan
from tpath.surface import Surface
from tpath.toolpath import CUT, LINK, RAPID, Toolpath
from tpath.zmap import ZMap


def terrain(X, Y, seed=3):
    """Ridges and valleys narrower than a 2 mm ball: a sum of sines with a few mm wavelengths."""
    rng = np.random.default_rng(seed)
    z = np.zeros_like(X)
    for _ in range(8):
        k = rng.uniform(0.6, 2.2, 2) * rng.choice([-1, 1], 2)
        z += rng.uniform(0.2, 0.5) * np.sin(k[0] * X + k[1] * Y + rng.uniform(0, 6.3))
    return z + 5.0


def terrain_surface(n=61, size=20.0):
    x = np.linspace(0, size, n)
    X, Y = np.meshgrid(x, x)
    Z = terrain(X, Y)
    v = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    return Surface.from_arrays(v, faces, name="terrain")


def _independent_chord_gouge(zm, tp, radius_mm, spacing_mm):
    """Deepest entry of the balls on every CUT/LINK move, sampled every spacing_mm, by the numpy drop height."""
    c = tp.center
    seg = np.flatnonzero((tp.move[1:] == CUT) | (tp.move[1:] == LINK)) + 1
    a, b = c[seg - 1], c[seg]
    n = np.maximum(np.ceil(np.hypot(*(b - a)[:, :2].T) / spacing_mm).astype(int), 1)
    owner = np.repeat(np.arange(seg.size), n + 1)
    t = np.concatenate([np.arange(k + 1) / k for k in n])  # test code: the samples of each move
    p = a[owner] + t[:, None] * (b - a)[owner]
    drop = drop_centre_z(zm, p[:, 0], p[:, 1], radius_mm=radius_mm)
    return float(np.max(drop - p[:, 2]))


def test_straight_move_across_a_ridge_gets_points_until_no_chord_gouges():
    zm, X, Y = grid_zmap(lambda X, Y: 2.0 * np.exp(-((X - 5.0) ** 2) / 0.5), xlim=(0, 10), ylim=(0, 4),
                         resolution=10.0)
    R = 1.0
    cfg = Config.from_dict({"tool": {"radius_mm": R, "scallop_mm": 0.05}})
    # two balls on the flat either side of the ridge, at their drop height: the move between them cuts it
    x = np.array([1.0, 9.0])
    zc = drop_centre_z(zm, x, np.full(2, 2.0), radius_mm=R)
    cc = np.c_[x, [2.0, 2.0], zc - R]
    up = np.tile([0.0, 0.0, 1.0], (2, 1))
    tp = Toolpath.build(cc=cc, normal=up, axis=up, move=np.array([RAPID, CUT], np.uint8), radius_mm=R,
                        machine=cfg.machine, b_rad=np.zeros(2), c_rad=np.zeros(2))
    before = chord_gouges(zm, tp.center, np.array([1]), radius_mm=R, tol_mm=0.005)
    assert before.seg.tolist() == [1] and before.depth[0] > 1.5  # the ridge is 2 mm high
    out = refine_chords(zm, tp, cfg)
    assert out.n_refined > 0 and out.chord_gouge_mm == 0.0
    assert _independent_chord_gouge(zm, out, R, 0.02) <= 0.01
    # every inserted ball touches the surface (lifted to its drop height), none goes below it
    drop = drop_centre_z(zm, out.center[:, 0], out.center[:, 1], radius_mm=R)
    assert np.all(out.center[:, 2] >= drop - 1e-9)
    assert np.allclose(out.center[1:-1, 2], drop[1:-1], atol=1e-9)
    assert np.all(np.diff(out.center[:, 0]) > 0)  # the ball centres in order along the move


def test_terrain_region_path_and_benchmarks_do_not_gouge():
    cfg = Config.from_dict({"evaluation": {"benchmarks": True}})
    r = plan(terrain_surface(), cfg)
    assert r.status == "ok"
    assert r.metrics["n_chord_points"] > 0  # the terrain's valleys needed them
    assert r.metrics["max_gouge_mm"] <= 0.01
    for b in r.benchmarks.values():
        assert b.metrics["max_gouge_mm"] <= 0.01
    from tpath.zmap import ZMap

    im = r.image
    zm = ZMap(z=im.zmap, mask=im.mask, origin_mm=im.origin_mm, resolution=im.resolution_px_per_mm)
    assert _independent_chord_gouge(zm, r.toolpath, cfg.tool.radius_mm, 0.05) <= 0.01
    # the residual is reported apart: the terrain has valleys narrower than the ball
    assert r.metrics["residual_area_mm2"] > 0 and r.metrics["max_residual_mm"] > 0
    assert r.residual.shape == im.zmap.shape
    # planned on the surface the ball reaches, every path holds the scallop against it, and the region
    # path is the shortest
    h = cfg.tool.scallop_mm
    assert r.metrics["max_scallop_mm"] <= 1.04 * h
    for b in r.benchmarks.values():
        assert b.metrics["max_scallop_mm"] <= 1.04 * h
    assert r.metrics["path_length_mm"] <= 1.05 * min(b.metrics["path_length_mm"] for b in r.benchmarks.values())


def test_a_path_that_still_gouges_fails_the_part():
    cfg = Config.from_dict({"planner": {"gouge_tolerance_mm": 1e-9}, "evaluation": {"benchmarks": False}})
    with pytest.raises(PlanningError, match="gouges the surface"):
        plan(terrain_surface(), cfg)


def test_a_steep_move_beside_a_cliff_is_sampled_along_its_length():
    # a 5 mm step at x = 5; the move comes down from the air 0.04 mm across in plan, within R of the step's edge
    zm, X, Y = grid_zmap(lambda X, Y: np.where(X < 5.0, 5.0, 0.0), xlim=(0, 10), ylim=(0, 4), resolution=10.0)
    R = 1.0
    cfg = Config.from_dict({"tool": {"radius_mm": R, "scallop_mm": 0.05}})
    centre = np.array([[5.92, 2.0, 8.0], [5.96, 2.0, 1.0]])  # both clear of the surface
    assert np.all(centre[:, 2] >= drop_centre_z(zm, centre[:, 0], centre[:, 1], radius_mm=R))
    up = np.tile([0.0, 0.0, 1.0], (2, 1))
    tp = Toolpath.build(cc=centre - R * up, normal=up, axis=up, move=np.array([RAPID, LINK], np.uint8), radius_mm=R,
                        machine=cfg.machine, b_rad=np.zeros(2), c_rad=np.zeros(2))
    assert _independent_chord_gouge(zm, tp, R, 0.001) > 0.5  # the straight move cuts the step's edge
    out = refine_chords(zm, tp, cfg)
    assert out.n_refined > 0 and out.chord_gouge_mm == 0.0
    assert _independent_chord_gouge(zm, out, R, 0.001) <= 0.01


def _sampled_chord_gouges(zm, center, normal, seg, *, radius_mm, tol_mm, spacing_px=0.5):
    """The chord check as samples lifted by tpath.gouge.lift_gouges (itself held to the brute-force drop height):
    per move, the deepest sample's (seg, depth, t, cc, normal) where it exceeds tol_mm."""
    from tpath.arrays import run_offsets
    from tpath.gouge import lift_gouges

    a, b = center[seg - 1], center[seg]
    d = b - a
    n = np.maximum(np.ceil(np.linalg.norm(d, axis=1) * zm.resolution / spacing_px).astype(np.int64) - 1, 0)
    owner = np.repeat(np.arange(seg.size), n)
    t = (run_offsets(n) + 1) / (n[owner] + 1.0)
    c = a[owner] + t[:, None] * d[owner]
    up = np.tile([0.0, 0.0, 1.0], (c.shape[0], 1))
    cc, nrm, _ = lift_gouges(zm, c - radius_mm * up, up, np.ones(c.shape[0], bool), radius_mm=radius_mm, tol_mm=tol_mm)
    depth = (cc[:, 2] + radius_mm * nrm[:, 2]) - c[:, 2]
    hit = np.flatnonzero(depth > tol_mm)
    o = owner[hit]
    order = np.lexsort((-depth[hit], o))
    o, idx = o[order], hit[order]
    pick = idx[np.r_[True, o[1:] != o[:-1]]] if idx.size else idx
    return seg[owner[pick]], depth[pick], t[pick], cc[pick], nrm[pick]


@pytest.mark.parametrize("seed", [3, 8])
def test_chord_kernel_equals_the_sampled_drop_cutter(seed):
    # the chord kernel samples, hints and drops each move in one thread: the same moves, depths, parameters,
    # contacts and normals, bit for bit, as sampling in numpy and lifting every sample with lift_gouges
    zm, X, Y = grid_zmap(lambda X, Y: terrain(X, Y, seed=seed), xlim=(0, 20), ylim=(0, 20), resolution=5.0)
    rng = np.random.default_rng(seed)
    R = 2.0
    xy = np.c_[rng.uniform(2, 18, 400), rng.uniform(2, 18, 400)]
    xy = np.cumsum(np.r_[xy[:1], rng.normal(scale=0.6, size=(399, 2))], axis=0).clip(1, 19)  # a random walk
    zc = drop_centre_z(zm, xy[:, 0], xy[:, 1], radius_mm=R)
    center = np.c_[xy, zc]
    normal = rng.normal(size=(400, 3)) * [0.3, 0.3, 0.0] + [0.0, 0.0, 1.0]
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    seg = np.arange(1, 400)
    want = _sampled_chord_gouges(zm, center, normal, seg, radius_mm=R, tol_mm=0.0025, spacing_px=0.25)
    for hint in (normal, None):
        got = chord_gouges(zm, center, seg, radius_mm=R, tol_mm=0.0025, normal=hint, spacing_px=0.25)
        assert want[0].size > 20  # a rough surface: many moves cut in
        for g, w in zip((got.seg, got.depth, got.t, got.cc, got.normal), want):
            assert np.array_equal(g, w)


def test_moves_beside_walls_and_edges_are_sampled_finer():
    # a plateau with a vertical wall: moves within a ball of the wall (or of the mask's edge) take the fine
    # spacing, moves on the gentle slope far from both the coarse one
    from tpath.chords import move_spacing

    zm, X, Y = grid_zmap(lambda X, Y: np.where(X > 15.0, 6.0, 0.2 * X), xlim=(0, 30), ylim=(0, 30), resolution=5.0)
    R = 2.0
    y = np.full(4, 15.0)
    a = np.c_[[7.0, 13.5, 20.0, 0.5], y, np.full(4, 5.0)]
    b = a + [1.0, 0.0, 0.0]
    sp = move_spacing(zm, a, b, R, 0.5, 0.125)
    # far from the wall and the edges; within R of the wall; on the plateau beside it; at the mask's edge
    assert sp.tolist() == [0.5, 0.125, 0.125, 0.125]
    far = np.c_[[8.0], [15.0], [5.0]]
    assert move_spacing(zm, far, far + [1.0, 0.0, 0.0], R, 0.5, 0.125).tolist() == [0.5]


def _random_walk(zm, seed, radius_mm):
    """200 ball centres of a random walk over the 20 x 20 mm patch, each at its drop height, and the indices
    of its 199 moves' end points."""
    rng = np.random.default_rng(seed)
    xy = np.cumsum(np.r_[[[10.0, 10.0]], rng.normal(scale=0.6, size=(199, 2))], axis=0).clip(1, 19)
    return np.c_[xy, drop_centre_z(zm, xy[:, 0], xy[:, 1], radius_mm=radius_mm)], np.arange(1, 200)


def test_chord_results_are_kept_per_move_and_reused():
    # relinking checks most moves again: a move checked before on the same Z-map (the same end centres)
    # takes its kept result, the same bits as checking it afresh; a changed move is checked again
    from tpath.chords import _ChordCache

    zm, X, Y = grid_zmap(lambda X, Y: terrain(X, Y, seed=5), xlim=(0, 20), ylim=(0, 20), resolution=5.0)
    R = 2.0
    center, seg = _random_walk(zm, 5, R)
    first = chord_gouges(zm, center, seg, radius_mm=R, tol_mm=0.0025)
    cache = _ChordCache.of(zm, (R, 0.0025, None, 0.5, 0.125))
    assert cache.lookup(center[seg - 1], center[seg])[2].size == 0  # every move is known now
    again = chord_gouges(zm, center, seg, radius_mm=R, tol_mm=0.0025)
    moved = center.copy()
    moved[100, 2] += 0.3  # two moves change
    _, _, todo = cache.lookup(moved[seg - 1], moved[seg])
    assert todo.tolist() == [99, 100]
    fresh = chord_gouges(ZMap(z=zm.z.copy(), mask=zm.mask.copy(), origin_mm=zm.origin_mm, resolution=zm.resolution),
                         center, seg, radius_mm=R, tol_mm=0.0025)
    assert first.seg.size > 10
    for x in (again, fresh):
        for f in ("seg", "depth", "t", "cc", "normal"):
            assert np.array_equal(getattr(x, f), getattr(first, f))
    assert isinstance(cache, _ChordCache)


def test_one_pixel_kernels_equal_the_lanes_kernels(monkeypatch):
    # the chord check and the tangent-ball test have a one-pixel variant (the GPU's, and the CPU's for tiles
    # off 64-byte boundaries): the same results, bit for bit, as the lanes kernels
    import tpath.gouge as gouge
    from tpath.inclination import differentials
    from tpath.reach import touched

    zm, X, Y = grid_zmap(lambda X, Y: terrain(X, Y, seed=11), xlim=(0, 20), ylim=(0, 20), resolution=5.0)
    R = 2.0
    center, seg = _random_walk(zm, 11, R)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    assert gouge.tiles_take_lanes(gouge._drop_grid(zm)[0], 8)  # this Z-map's tiles take the lanes kernels
    lanes = (chord_gouges(zm, center, seg, radius_mm=R, tol_mm=0.0025), touched(zm, (d.gx, d.gy), radius_mm=R, tol_mm=1e-3))
    monkeypatch.setattr(gouge, "tiles_take_lanes", lambda tiles, block: False)
    zm2 = ZMap(z=zm.z.copy(), mask=zm.mask.copy(), origin_mm=zm.origin_mm, resolution=zm.resolution)  # no kept results
    one = (chord_gouges(zm2, center, seg, radius_mm=R, tol_mm=0.0025), touched(zm2, (d.gx, d.gy), radius_mm=R, tol_mm=1e-3))
    assert lanes[0].seg.size > 10 and 0 < lanes[1].sum() < zm.mask.sum()
    for f in ("seg", "depth", "t", "cc", "normal"):
        assert np.array_equal(getattr(one[0], f), getattr(lanes[0], f))
    assert np.array_equal(one[1], lanes[1])
