"""The whole plan on analytic surfaces: exact answers for the tool path (SPEC 2, issue items 6-7)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

import tpath
from tpath.config import Config
from tpath.distance import distance_field
from tpath.errors import ProjectabilityError
from tpath.machine import tool_axis
from tpath.surface import Surface
from tpath.toolpath import CUT, LINK, RAPID

FAST = {"evaluation.benchmarks": False, "evaluation.verify": False}


def cfg(**kw) -> Config:
    return Config().replace(**{**FAST, **kw})


def coverage_px(result) -> np.ndarray:
    """Distance (px) from every pixel centre to the nearest cutting-move sample of the path."""
    im = result.image
    tp = result.toolpath
    res = im.resolution_px_per_mm
    # sample every cutting segment at 0.25 px
    a, b = tp.cc[:-1], tp.cc[1:]
    cut = tp.move[1:] == CUT
    a, b = a[cut], b[cut]
    n = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) * res * 4)).astype(int)
    t = np.concatenate([np.arange(k) / k for k in n])
    rep = np.repeat(np.arange(len(n)), n)
    p = a[rep] + (b[rep] - a[rep]) * t[:, None]
    col = (p[:, 0] - im.origin_mm[0]) * res - 0.5
    row = (p[:, 1] - im.origin_mm[1]) * res - 0.5
    seeds = np.zeros(im.mask.shape, bool)
    seeds[np.rint(row).astype(int), np.rint(col).astype(int)] = True
    return distance_field(seeds)


def assert_covered(r, d):
    """Every region pixel within half a step of a cut (+1 px for rasterising the path); pixels of
    the outer half-step band at convex corners of a region within step/sqrt(2) (tpath.curves)."""
    from tpath.curves import region_field

    idf = region_field(r.image.labels)
    m = r.image.mask
    step = r.regions["step_px"][np.maximum(r.image.labels, 0)]
    band = idf < 0.5 * step
    assert np.all(d[m & ~band] <= 0.5 * step[m & ~band] + 1.0)
    assert np.all(d[m & band] <= step[m & band] / math.sqrt(2) + 1.0)


def test_tilted_plane_exact_path():
    a, b = 0.35, 0.2
    f = lambda x, y: a * x + b * y  # noqa: E731
    s = Surface.from_function(f, (0, 30), (0, 20), 16)
    r = tpath.plan(s, cfg(**{"image.resolution_px_per_mm": 5.0}))
    assert r.ok and r.metrics["n_regions"] == 1
    tp = r.toolpath
    theta = math.atan(math.hypot(a, b))
    cut = tp.move == CUT
    # every CC point on the surface, every normal exact
    assert np.max(np.abs(tp.cc[cut, 2] - f(tp.cc[cut, 0], tp.cc[cut, 1]))) < 1e-4
    n_exact = np.array([-a, -b, 1.0]) / math.sqrt(1 + a * a + b * b)
    assert np.max(np.abs(tp.normal[cut] - n_exact)) < 1e-4
    # B is the inclination, C the normal's azimuth: the axis is the normal
    assert np.allclose(tp.b_rad[tp.region_id >= 0], r.regions["beta_rad"][0])
    assert abs(r.regions["beta_rad"][0] - theta) < 1e-4
    assert r.metrics["max_deviation_rad"] < 1e-3
    assert np.allclose(tp.axis, tool_axis(tp.b_rad, tp.c_rad), atol=1e-12)
    # center and tip as SPEC 6 defines them
    assert np.allclose(tp.center, tp.cc + 2.0 * tp.normal)
    assert np.allclose(tp.tip, tp.center - 2.0 * tp.axis)
    # path length is the sum of the cutting segments
    seg = np.linalg.norm(np.diff(tp.cc, axis=0), axis=1)
    assert math.isclose(r.metrics["path_length_mm"], seg[tp.move[1:] == CUT].sum(), rel_tol=1e-12)
    tip_seg = np.linalg.norm(np.diff(tp.tip, axis=0), axis=1)
    assert math.isclose(r.metrics["link_length_mm"], tip_seg[tp.move[1:] == LINK].sum(), rel_tol=1e-12)
    assert math.isclose(r.metrics["rapid_length_mm"], tip_seg[tp.move[1:] == RAPID].sum(), rel_tol=1e-12)
    assert r.metrics["rapid_length_mm"] > 0.0
    assert [tp.length_mm(k) for k in (CUT, LINK, RAPID)] == [r.metrics[f"{n}_length_mm"] for n in ("path", "link", "rapid")]
    # moves: starts with a rapid, ends with a retract, every curve's first point is reached by a feed move
    assert tp.move[0] == RAPID and tp.move[-1] == RAPID
    assert np.all(tp.move[tp.curves["start"]] == LINK)
    # coverage: every surface pixel within half a step (+ 1 px for rasterising the path) of a cut
    assert_covered(r, coverage_px(r))
    assert r.metrics["uncovered_area_mm2"] == 0.0


def test_sphere_cap_regions_fixed_b_and_on_surface():
    rs = 40.0
    f = lambda x, y: np.sqrt(rs**2 - x**2 - y**2) - 20.0  # noqa: E731
    s = Surface.from_function(f, (-25, 25), (-25, 25), 101)
    r = tpath.plan(s, cfg(**{"image.resolution_px_per_mm": 5.0, "evaluation.verify": True}))
    tp = r.toolpath
    assert r.metrics["n_regions"] >= 2
    for reg in r.regions:
        on = tp.region_id == reg["region_id"]
        assert np.all(tp.b_rad[on] == reg["beta_rad"])  # B fixed per region
        assert reg["theta_max_rad"] - reg["theta_min_rad"] <= 0.4 + 0.05
    cut = tp.move == CUT
    # on the mesh (exact ray casting at the CC points' x, y), up to bilinear interpolation of
    # the Z-map across facet edges (the smoothed iso-scallop vertices lie inside pixel cells, where it
    # errs a little more than on their edges: 2.05e-3 mm on the steep ring at 5 px/mm, 1.7e-3 on the
    # cells' edges); and within the mesh's own chordal error of the sphere
    p = tp.cc[cut]
    loc, ri, _ = s.mesh.ray.intersects_location(
        np.c_[p[:, :2], np.full(len(p), 100.0)], np.tile([0.0, 0.0, -1.0], (len(p), 1)), multiple_hits=False
    )
    z_mesh = np.full(len(p), np.nan)
    z_mesh[ri] = loc[:, 2]
    assert np.nanmax(np.abs(p[:, 2] - z_mesh)) < 2.5e-3
    assert np.max(np.abs(p[:, 2] - f(p[:, 0], p[:, 1]))) < 1e-2
    # B moves monotonically: regions in order of beta
    b_cut = tp.b_rad[cut]
    assert np.all(np.diff(b_cut) >= -1e-12)
    assert np.allclose(tp.axis, tool_axis(tp.b_rad, tp.c_rad), atol=1e-12)
    # the steep outer ring ends in slivers one or two pixels wide where it meets the square's
    # edges; their tips (a few pixels) hold no contour, and the metric says so. With the iso-scallop
    # spacing (default) the outermost pixels at those junctions (24 px at 5 px/mm, in the outer band
    # the ball sweeps) lie a little farther in XY from the first curve than the paper's rule of half
    # a flat step, and the closed loop holds the swept scallop within h
    assert r.metrics["uncovered_area_mm2"] <= (0.5 if r.metrics["spacing"] == "paper" else 1.0)
    if r.metrics["spacing"] == "iso-scallop":
        assert r.metrics["max_scallop_mm"] <= 0.25


def test_c0_ridge_is_never_crossed():
    f = lambda x, y: 12.0 - 0.7 * np.abs(x) + 0.05 * y  # noqa: E731
    s = Surface.from_function(f, (-15, 15), (-10, 10), 61)
    r = tpath.plan(s, cfg(**{"image.resolution_px_per_mm": 5.0}))
    tp = r.toolpath
    assert r.metrics["n_regions"] >= 2
    side = np.sign(tp.cc[:, 0])
    # on the surface: the approach points in the air above a pass beside the crease (the closed loop's
    # supplementary pass, 0.1 mm off it) may lie across x = 0 and do not count
    on = np.abs(tp.cc[:, 2] - f(tp.cc[:, 0], tp.cc[:, 1])) < 0.5  # mm; the approach is 2 mm up
    moving = (tp.move[1:] != RAPID) & on[1:] & on[:-1]
    crossing = moving & (side[1:] * side[:-1] < 0)
    assert not crossing.any()  # no cut or feed link over the surface crosses x = 0
    for c in tp.curves:
        sl = slice(c["start"], c["start"] + c["count"])
        assert len(set(np.sign(tp.cc[sl, 0]))) == 1


def test_dumbbell_tops_get_extra_contours():
    # a flat dumbbell: two discs joined by a neck; the discs' centres are local maxima of Id
    res, pix = 10.0, 0.1
    h, w = 200, 420
    yy, xx = (np.mgrid[0:h, 0:w] + 0.5) * pix
    disc = ((xx - 10) ** 2 + (yy - 10) ** 2 < 8.6**2) | ((xx - 32) ** 2 + (yy - 10) ** 2 < 8.6**2)
    neck = (np.abs(yy - 10) < 2.5) & (xx > 10) & (xx < 32)
    mask = disc | neck
    s = Surface.from_heightmap(np.zeros((h, w)), pixel_mm=pix, mask=mask, name="dumbbell")
    r = tpath.plan(s, cfg(**{"image.resolution_px_per_mm": res}))
    assert r.metrics["uncovered_area_mm2"] == 0.0
    levels = r.toolpath.curves["level_px"]
    step = r.regions["step_px"][0]
    regular = np.isclose((levels / step - 0.5) % 1.0, 0.0, atol=1e-6) | np.isclose((levels / step - 0.5) % 1.0, 1.0, atol=1e-6)
    assert (~regular).any()  # coverage contours were added
    assert_covered(r, coverage_px(r))


def test_closed_solid_top_skin_and_overhang():
    box = trimesh.creation.box(extents=(20, 20, 4))
    top = trimesh.creation.box(extents=(10, 10, 2))
    top.apply_translation([0, 0, 6])  # floats above the middle of the big box
    both = trimesh.util.concatenate([box, top])
    s = Surface.from_arrays(both.vertices, both.faces, name="overhang")
    assert s.watertight
    with pytest.raises(ProjectabilityError) as err:
        tpath.plan(s, cfg(**{"image.resolution_px_per_mm": 5.0}))
    assert "not projectable" in str(err.value)
    # hidden upward area: 10 x 10 of the big box's top out of 400 + 100 of upward area
    assert abs(err.value.overhang_area_fraction - 100 / 500) < 0.02
    r = tpath.plan(s, cfg(**{"image.resolution_px_per_mm": 5.0, "planner.allow_overhang": True}))
    assert r.ok and not r.mesh_info["projectable"] and r.warnings
    single = tpath.plan(Surface.from_arrays(box.vertices, box.faces, name="box"), cfg(**{"image.resolution_px_per_mm": 5.0}))
    assert single.mesh_info["projectable"] and single.mesh_info["overhang_area_fraction"] == 0.0
    cut = single.toolpath.move == CUT
    assert np.allclose(single.toolpath.cc[cut, 2], 2.0)


def test_folded_open_surface_is_rejected_with_fraction():
    # a plane folded back under itself: the lower sheet faces down
    v = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0], [0, 0, -1], [10, 0, -1], [10, 10, -1], [0, 10, -1]], float)
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6]])
    v[4:, 0] *= 0.5  # the folded sheet is half the size
    s = Surface.from_arrays(v, f, name="fold")
    with pytest.raises(ProjectabilityError) as err:
        tpath.plan(s, cfg(**{"image.resolution_px_per_mm": 5.0}))
    assert abs(err.value.overhang_area_fraction - 50 / 150) < 1e-9


def test_a_part_smaller_than_the_tool_fails_with_a_units_hint():
    from tpath.errors import PlanningError

    s = Surface.from_function(lambda x, y: 0.1 * x, (0, 0.2), (0, 0.2), 5, name="tiny")  # metres read as mm
    with pytest.raises(PlanningError, match="0.2 mm across.*metres or inches.*units_scale"):
        tpath.plan(s, cfg())
    r = tpath.plan(Surface.from_function(lambda x, y: 0.1 * x, (0, 6), (0, 6), 7), cfg())
    assert r.ok and any("4 tool radii" in w for w in r.warnings)


@pytest.mark.parametrize("direction", ["ccw", "cw"])
def test_linking_equals_its_curve_by_curve_twin(monkeypatch, direction):
    from tpath import linking, pipeline
    from tpath._reference import link_toolpath_reference

    seen = []

    def both(*args, **kw):
        new = linking.link_toolpath(*args, **kw)
        old = link_toolpath_reference(*args, **kw)
        for name in ("cc", "normal", "axis", "center", "tip", "b_rad", "c_rad", "machine", "move", "region_id", "curve_id"):
            assert np.array_equal(getattr(new, name), getattr(old, name)), name
        assert np.array_equal(new.curves, old.curves)
        seen.append((int(np.sum(new.move == LINK)), int(np.sum(new.move == RAPID))))
        return new

    monkeypatch.setattr(pipeline, "link_toolpath", both)
    rs = 40.0
    cap = Surface.from_function(lambda x, y: np.sqrt(rs**2 - x**2 - y**2) - 20.0, (-25, 25), (-25, 25), 101)
    ridge = Surface.from_function(lambda x, y: 12.0 - 0.7 * np.abs(x) + 0.05 * y, (-15, 15), (-10, 10), 61)
    for s in (cap, ridge):
        r = tpath.plan(s, cfg(**{"image.resolution_px_per_mm": 5.0, "planner.direction": direction}))
        assert r.ok
    # both kinds of link were exercised: feed links over the surface and retracts
    assert len(seen) == 2 and all(n_link > 0 and n_rapid > 3 for n_link, n_rapid in seen)


def _curves(polys, closed):
    """CCCurves from XY polylines (z = 0), one region, level = index."""
    from tpath.curves import CCCurves

    pts = np.concatenate([np.c_[np.asarray(p, float), np.zeros(len(p))] for p in polys])
    count = np.array([len(p) for p in polys])
    k = len(polys)
    return CCCurves(rows=pts[:, 1], cols=pts[:, 0], xyz=pts, normal=np.tile([0.0, 0.0, 1.0], (len(pts), 1)),
                    start=np.cumsum(count) - count, count=count, closed=np.asarray(closed, bool),
                    level_px=np.arange(k, dtype=float), region=np.zeros(k, np.int32), extra=np.zeros(k, bool))


def test_visiting_order_nearest_next_ties_to_the_first():
    from tpath.linking import _visit, point_orders, signed_areas

    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)  # counter-clockwise, area 1
    # curve 0, an open segment, ends at (0, -2); curves 1 and 2 are squares mirrored about x = 0,
    # both 2 away from it: the tie goes to curve 1, the first in the group
    polys = [np.array([[0, -3], [0, -2]]), sq + [2, -2], (sq * [-1, 1]) + [-2, -2], np.array([[5, 5], [9, 5]])]
    cv = _curves(polys, [False, True, True, False])
    assert np.allclose(signed_areas(cv), [0.0, 1.0, -1.0, 0.0])
    order = np.arange(4)
    visit, rev, shift = _visit(cv, order, np.array([0, 1, 4]), True)
    flat, length = point_orders(cv, visit, rev, shift)
    assert visit.tolist()[:2] == [0, 1]
    # curve 1 (ccw already): from its corner nearest (0, -2), i.e. (2, -2), round and back
    o1 = flat[length[0]:length[0] + length[1]]
    assert np.array_equal(cv.xyz[o1, :2], (sq + [2, -2])[[0, 1, 2, 3, 0]])
    # curve 2 is clockwise as stored, so it runs reversed; 4 from (2, -2), it is nearer than
    # curve 3 (7.6), and it starts at its corner nearest to (2, -2), (-2, -2)
    assert visit.tolist() == [0, 1, 2, 3]
    o2 = flat[length[:2].sum():length[:3].sum()]
    assert bool(rev[2]) and cv.xyz[o2[0], :2].tolist() == [-2.0, -2.0] and o2[0] == o2[-1]
    # an open curve starts at its nearer end: (5, 5) is 9.9 from (-2, -2), (9, 5) 13.0
    o3 = flat[length[:3].sum():]
    assert cv.xyz[o3[0], :2].tolist() == [5.0, 5.0] and not rev[3]


def test_visiting_near_ties_go_to_the_first():
    """Distances within TIE_MM (1e-9 mm) are ties: a curve 1e-12 mm nearer does not jump the order,
    and an open curve whose far end is 1e-12 mm nearer keeps its stored direction; 1e-6 mm is not a tie."""
    from tpath.linking import TIE_MM, _visit, point_orders

    assert TIE_MM == 1e-9
    for eps, first_wins in ((1e-12, True), (1e-6, False)):
        # from (0, 0): curve 1 starts 2 away, curve 2 (a segment) is eps nearer at (-2 + eps, 0)
        polys = [np.array([[0.0, -3.0], [0.0, 0.0]]), np.array([[2.0, 0.0], [5.0, 0.0]]),
                 np.array([[-2.0 + eps, 0.0], [-5.0, 0.0]])]
        cv = _curves(polys, [False, False, False])
        visit, rev, shift = _visit(cv, np.arange(3), np.array([0, 1, 3]), True)
        assert visit.tolist() == ([0, 1, 2] if first_wins else [0, 2, 1]), eps
        # an open curve whose two ends are 3 and 3 - eps away from (0, 0)
        polys = [np.array([[0.0, -3.0], [0.0, 0.0]]), np.array([[3.0, 0.0], [0.0, 3.0 - eps]])]
        cv = _curves(polys, [False, False])
        visit, rev, shift = _visit(cv, np.arange(2), np.array([0, 1, 2]), True)
        flat, length = point_orders(cv, visit, rev, shift)
        assert bool(rev[1]) == (not first_wins), eps
        assert cv.xyz[flat[length[0]], :2].tolist() == ([3.0, 0.0] if first_wins else [0.0, 3.0 - eps])


def test_signed_areas_are_the_shoelace_of_each_curve():
    from tpath.linking import signed_areas

    rng = np.random.default_rng(5)
    polys = [rng.normal(size=(int(n), 2)) * 10 for n in rng.integers(1, 12, 40)]
    cv = _curves(polys, [True] * len(polys))
    want = [0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])) for p in polys]
    np.testing.assert_allclose(signed_areas(cv), want, rtol=1e-12, atol=1e-12)
    sq = np.array([[0, 0], [2, 0], [2, 1], [0, 1]], float)
    assert signed_areas(_curves([sq, sq[::-1]], [True, True])).tolist() == [2.0, -2.0]


@settings(deadline=None, max_examples=60)
@given(st.integers(0, 10_000), st.integers(1, 12), st.booleans())
def test_visiting_kernel_equals_its_numpy_twin(seed, k, lattice):
    """kernels.visit.visit_order (CPU) and linking._visit_numpy (the GPU path) take the same decisions,
    ties included (lattice points make many exact and near ties)."""
    from tpath.linking import _visit, _visit_numpy, signed_areas

    rng = np.random.default_rng(seed)
    polys = []
    for _ in range(k):
        n = int(rng.integers(1, 9))
        p = rng.integers(-4, 5, (n, 2)).astype(float) if lattice else rng.normal(0, 3, (n, 2))
        if lattice and rng.random() < 0.3:
            p += rng.choice([0.0, 1e-12, -1e-12, 1e-6], p.shape)  # within and beyond TIE_MM
        polys.append(p)
    closed = rng.random(k) < 0.5
    cv = _curves(polys, closed)
    order = rng.permutation(k)
    cuts = np.sort(rng.choice(np.arange(1, k), size=min(k - 1, int(rng.integers(0, 3))), replace=False)) if k > 1 else []
    group_start = np.concatenate([[0], cuts, [k]]).astype(np.int64)
    for ccw in (True, False):
        got = _visit(cv, order, group_start, ccw)
        flip = cv.closed & ((signed_areas(cv) < 0) == ccw)
        want = _visit_numpy(cv, order, group_start, flip)
        for g, w_ in zip(got, want):
            assert np.array_equal(np.asarray(g), np.asarray(w_))


def _same_part(a, b) -> None:
    """Every array of the two results' tool paths, images and region tables, and every metric, bit for bit."""
    for name, v in vars(a.toolpath).items():
        if isinstance(v, np.ndarray):
            w = getattr(b.toolpath, name)
            assert np.array_equal(v, w, equal_nan=v.dtype.kind == "f"), name
    for name in ("zmap", "mask", "inclination", "mean_curvature", "labels"):
        x, y = getattr(a.image, name), getattr(b.image, name)
        assert x.shape == y.shape and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name
    assert np.array_equal(a.regions, b.regions)
    assert (a.scallop is None) == (b.scallop is None)
    if a.scallop is not None:
        assert np.array_equal(a.scallop, b.scallop, equal_nan=True)
    for name, v in a.metrics.items():
        if not name.endswith("_s"):
            assert v == b.metrics[name] or (v != v and b.metrics[name] != b.metrics[name]), name


@pytest.mark.parametrize("res, extra", [
    (4.33, {}),  # W = 174: one pixel at a time unwidened
    (5.0, {}),  # W = 200: blocks of 8
    (4.9, {"planner.smooth_theta_mm": 1.5, "image.margin_mm": 0.0}),  # the boxes reach past the image's edge
])
def test_widened_image_plans_the_same_part(monkeypatch, res, extra):
    # a C0 ridge with a slope: creases, several regions, coverage contours; benchmarks and checks on
    import tpath.pipeline as pipeline

    f = lambda x, y: 12.0 - 0.7 * np.abs(x) + 0.05 * y + 0.02 * y * y  # noqa: E731
    s = Surface.from_function(f, (-19, 19), (-12, 12), 77)
    c = Config().replace(**{"image.resolution_px_per_mm": res, "evaluation.sweep_spacing_px": 2.0, **extra})
    wide = tpath.plan(s, c)
    assert wide.image.zmap.shape[1] % 16 != 0  # the results keep the SPEC width
    monkeypatch.setattr(pipeline, "LANE_COLUMNS", 1)  # the raster at the SPEC width W
    plain = tpath.plan(s, c)
    _same_part(wide, plain)


@pytest.mark.parametrize("part", ["concave", "saddle"])
def test_region_path_takes_less_time_than_both_benchmarks(part):
    # the product's promise on the two bundled parts where the region path lost before its level sets were
    # smoothed (concave: 1,071 s against iso-planar X's 1,025 s; saddle: 1,149 s against Y's 1,030 s): by
    # the default ("linuxcnc") time model, the region path now takes 9 % and 4 % less than the faster
    # benchmark, every path within h
    from pathlib import Path

    s = tpath.load(Path(__file__).resolve().parents[1] / "datasets" / f"{part}.stl", name=part)
    r = tpath.plan(s, Config())  # the defaults: benchmarks and verification on
    t = r.metrics["est_time_s"]
    bench = {k: b.metrics["est_time_s"] for k, b in r.benchmarks.items()}
    assert set(bench) == {"isoplanar_x", "isoplanar_y"}
    assert t < 0.98 * min(bench.values()), (t, bench)
    assert r.metrics["max_scallop_mm"] <= 0.25


def test_uncovered_px_follows_the_curves_between_their_kept_vertices():
    # a 41 x 200 px region with one straight curve along its middle, kept as its two end vertices, and a
    # step of 40 px: every pixel lies within half a step of the curve, so none is uncovered, though the
    # pixels halfway along lie 100 px from either vertex
    from tpath.curves import CCCurves, _coverage, region_field, uncovered_px

    labels = np.zeros((41, 200), dtype=np.int32)
    field = region_field(labels)
    step = np.array([40.0])
    rows, cols = np.array([20.0, 20.0]), np.array([0.0, 199.0])
    curves = CCCurves(rows=rows, cols=cols, xyz=np.zeros((2, 3)), normal=np.tile([0.0, 0.0, 1.0], (2, 1)),
                      start=np.array([0]), count=np.array([2]), closed=np.array([False]), level_px=np.array([20.0]),
                      region=np.array([0], dtype=np.int32), extra=np.array([False]))
    assert uncovered_px(curves, labels, field, step) == 0
    assert _coverage(labels, field, rows, cols, step)[:, 100].all()  # the vertices alone leave the middle
