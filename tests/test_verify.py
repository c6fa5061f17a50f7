"""Scallop and gouge check: the sweep kernel against its twin, analytic scallops, tangent balls."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tpath import _reference as ref
from tpath.config import MachineConfig
from tpath.errors import ConfigError
from tpath.toolpath import CUT, LINK, RAPID, Toolpath
from tpath.verify import ball_centres, check, interior_mask, sweep, sweep_balls
from conftest import grid_zmap
from tpath.zmap import ZMap

EPS32 = float(np.finfo(np.float32).eps)


def grid(f, *, xlim, ylim, res, mask_fn=None):
    """ZMap of z = f(x, y) sampled at the pixel centres (conftest.grid_zmap with this file's defaults)."""
    return grid_zmap(f, xlim=xlim, ylim=ylim, resolution=float(res), mask_fn=mask_fn)


def path(cc, normal, move, radius):
    """A Toolpath whose ball centres are cc + R normal (tool axis = normal)."""
    cc = np.asarray(cc, dtype=np.float64)
    normal = np.asarray(normal, dtype=np.float64)
    return Toolpath.build(cc=cc, normal=normal, axis=normal, move=move, radius_mm=radius, machine=MachineConfig())


def passes(ys, xs_of, surface, normal_of, radius):
    """Straight passes y = const, cut along x, joined by rapids (so that no link is swept)."""
    cc, nrm, mv = [], [], []
    for y in ys:
        x = xs_of(y)
        if x.size < 2:
            continue
        p = np.stack([x, np.full_like(x, y), surface(x, np.full_like(x, y))], 1)
        cc.append(p)
        nrm.append(normal_of(p))
        m = np.full(x.size, CUT, np.uint8)
        m[0] = RAPID
        mv.append(m)
    return path(np.concatenate(cc), np.concatenate(nrm), np.concatenate(mv), radius)


# -- the kernel and its twin ----------------------------------------------------
@st.composite
def small_paths(draw):
    n = draw(st.integers(2, 7))
    coord = st.floats(-2.0, 8.0, allow_nan=False, width=32)
    pts = np.array([[draw(coord), draw(coord), draw(st.floats(-3.0, 3.0, width=32))] for _ in range(n)])
    move = np.array([RAPID] + [draw(st.sampled_from([CUT, CUT, LINK, RAPID])) for _ in range(n - 1)], np.uint8)
    radius = draw(st.floats(0.2, 2.5))
    res = draw(st.sampled_from([2.0, 3.7, 5.0, 8.0]))
    spacing = draw(st.floats(0.25, 2.0))
    h, w = draw(st.integers(1, 40)), draw(st.integers(1, 40))
    origin = (draw(st.floats(-1.0, 1.0)), draw(st.floats(-1.0, 1.0)))
    return pts, move, radius, res, spacing, (h, w), origin


@settings(deadline=None, max_examples=60)
@given(small_paths())
def test_sweep_kernel_equals_numpy_twin(case):
    pts, move, radius, res, spacing, shape, origin = case
    normal = np.tile([0.0, 0.0, 1.0], (pts.shape[0], 1))
    tp = path(pts - radius * normal, normal, move, radius)
    zm = ZMap(z=np.zeros(shape, np.float32), mask=np.ones(shape, bool), origin_mm=origin, resolution=res)
    got = sweep(zm, tp, radius_mm=radius, spacing_px=spacing, method="balls")

    step = spacing / res
    cen = ref.ball_centres_reference(tp.center, tp.move, max_step_mm=step)
    np.testing.assert_allclose(ball_centres(tp.center, tp.move, max_step_mm=step), cen, rtol=0, atol=1e-12)
    want = ref.sweep_balls_reference(cen, radius_mm=radius, origin_mm=origin, shape=shape, resolution=res)
    assert got.dtype == np.float32 and got.shape == shape
    np.testing.assert_array_equal(got, want)  # bit for bit, NaN where no ball reaches

    # both ends of every swept move are ball positions
    ends = np.flatnonzero((tp.move == CUT) | (tp.move == LINK))
    for i in ends:
        for j in (i - 1, i):
            assert np.min(np.linalg.norm(cen - tp.center[j], axis=1)) < 1e-12


@st.composite
def capsule_paths(draw):
    """Small paths with straight runs, sharp turns, plunges, repeated points and rapids."""
    n = draw(st.integers(2, 9))
    coord = st.floats(-2.0, 8.0, allow_nan=False, width=32)
    pts = np.array([[draw(coord), draw(coord), draw(st.floats(-3.0, 3.0, width=32))] for _ in range(n)])
    kind = draw(st.sampled_from(["free", "walk", "plunge", "repeat"]))
    if kind == "walk":  # a smooth wandering pass: small turns, the gates at their narrowest
        step = np.array([draw(st.floats(-0.4, 0.4)), draw(st.floats(-0.4, 0.4)), draw(st.floats(-0.3, 0.3))])
        bend = draw(st.floats(-0.3, 0.3))
        pts = pts[0] + np.cumsum([step + bend * k * np.array([step[1], -step[0], 0.0]) for k in range(n)], axis=0)
    elif kind == "plunge" and n >= 3:  # a vertical and a nearly vertical segment
        pts[1, :2] = pts[0, :2]
        pts[2, :2] = pts[1, :2] + 1e-8
    elif kind == "repeat":  # a zero-length segment
        pts[1] = pts[0]
    move = np.array([RAPID] + [draw(st.sampled_from([CUT, CUT, CUT, LINK, RAPID])) for _ in range(n - 1)], np.uint8)
    radius = draw(st.floats(0.2, 2.5))
    res = draw(st.sampled_from([2.0, 3.7, 5.0, 8.0]))
    h, w = draw(st.integers(1, 40)), draw(st.integers(1, 40))
    origin = (draw(st.floats(-1.0, 1.0)), draw(st.floats(-1.0, 1.0)))
    return pts, move, radius, res, (h, w), origin


@settings(deadline=None, max_examples=120)
@given(capsule_paths())
def test_capsule_sweep_equals_numpy_twin(case):
    """The gated capsule kernel (each segment only where it can be lowest) gives the twin's
    brute-force envelope over every segment and pixel, bit for bit."""
    pts, move, radius, res, shape, origin = case
    normal = np.tile([0.0, 0.0, 1.0], (pts.shape[0], 1))
    tp = path(pts - radius * normal, normal, move, radius)
    zm = ZMap(z=np.zeros(shape, np.float32), mask=np.ones(shape, bool), origin_mm=origin, resolution=res)
    got = sweep(zm, tp, radius_mm=radius)
    want = ref.capsule_sweep_reference(tp.center, tp.move, radius_mm=radius, origin_mm=origin, shape=shape,
                                       resolution=res)
    assert got.dtype == np.float32 and got.shape == shape
    np.testing.assert_array_equal(got, want)


@settings(deadline=None, max_examples=25)
@given(st.integers(0, 2**32 - 1))
def test_capsule_sweep_is_the_limit_of_dense_balls(seed):
    """Balls sampled s apart along a segment lie inside its capsule and come within
    s^2 / (8 a cos(elevation)) of its envelope, never below it: the envelope's curvature along the
    segment at its lowest point is 1 / (a cos), a = sqrt(R^2 - d^2) at lateral distance d."""
    rng = np.random.default_rng(seed)
    a_xy = rng.uniform(1.0, 7.0, 2)
    b_xy = rng.uniform(1.0, 7.0, 2)
    length_xy = float(np.hypot(*(b_xy - a_xy)))
    slope = float(rng.uniform(-0.5, 0.5))  # tan(elevation)
    pts = np.array([[*a_xy, 0.0], [*b_xy, slope * length_xy]])
    move = np.array([RAPID, CUT], np.uint8)
    radius, res = float(rng.uniform(0.5, 2.0)), 5.0
    normal = np.tile([0.0, 0.0, 1.0], (2, 1))
    tp = path(pts - radius * normal, normal, move, radius)
    zm = ZMap(z=np.zeros((40, 40), np.float32), mask=np.ones((40, 40), bool), origin_mm=(0.0, 0.0), resolution=res)
    exact = sweep(zm, tp, radius_mm=radius)
    spacing_px = 0.05
    balls = sweep(zm, tp, radius_mm=radius, spacing_px=spacing_px, method="balls")
    s = spacing_px / res
    assert not (np.isfinite(balls) & np.isnan(exact)).any()  # the balls reach no further
    both = np.isfinite(balls)
    gap = balls.astype(np.float64) - exact
    assert np.nanmin(gap[both]) >= -2 * EPS32 * 4.0
    px = (np.arange(40) + 0.5) / res
    X, Y = np.meshgrid(px, px)
    u = (b_xy - a_xy) / length_xy
    lateral = np.abs((Y - a_xy[1]) * u[0] - (X - a_xy[0]) * u[1])
    inner = both & (lateral <= radius / 2)
    assert inner.any()
    cos = 1.0 / math.sqrt(1.0 + slope * slope)
    a_min = math.sqrt(radius**2 - (radius / 2) ** 2)
    assert gap[inner].max() <= 1.01 * s * s / (8 * a_min * cos) + 2 * EPS32 * 4.0


def test_sweep_into_lowers_an_earlier_image():
    """Sweeping a path in two parts (the second into the first's image) gives the whole path's image."""
    zm, tp, _, _ = flat_plane_case()
    whole = sweep(zm, tp, radius_mm=R)
    half = tp.n_points // 2
    first = Toolpath.build(cc=tp.cc[:half], normal=tp.normal[:half], axis=tp.axis[:half], move=tp.move[:half],
                           radius_mm=R, machine=MachineConfig())
    mv2 = tp.move[half - 1:].copy()
    mv2[0] = RAPID
    second = Toolpath.build(cc=tp.cc[half - 1:], normal=tp.normal[half - 1:], axis=tp.axis[half - 1:], move=mv2,
                            radius_mm=R, machine=MachineConfig())
    img = sweep(zm, second, radius_mm=R, into=sweep(zm, first, radius_mm=R))
    np.testing.assert_array_equal(img, whole)
    with pytest.raises(ConfigError, match="capsules"):
        sweep(zm, tp, radius_mm=R, method="balls", into=whole)
    with pytest.raises(ConfigError, match="method"):
        sweep(zm, tp, radius_mm=R, method="cones")


def test_ball_centres_split_moves_evenly_and_skip_rapids():
    c = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.3, 0.0], [5.0, 5.0, 5.0], [5.0, 5.0, 4.0]])
    mv = np.array([RAPID, CUT, LINK, RAPID, LINK], np.uint8)
    got = ball_centres(c, mv, max_step_mm=0.25)
    # 1 mm -> 4 steps (5 points), 0.3 mm -> 2 steps (+2), the rapid skipped, 1 mm -> 4 steps (5)
    assert got.shape == (5 + 2 + 5, 3)
    np.testing.assert_allclose(got[:5, 0], [0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(got[5:7], [[1.0, 0.15, 0.0], [1.0, 0.3, 0.0]])
    np.testing.assert_allclose(got[7:, 2], [5.0, 4.75, 4.5, 4.25, 4.0])


@settings(deadline=None, max_examples=30)
@given(st.integers(0, 2**32 - 1), st.integers(1, 90), st.integers(1, 60), st.sampled_from([2.0, 5.0, 10.0]))
def test_banded_and_ball_parallel_kernels_give_the_same_image(seed, h, w, res):
    """The CPU's banded sweep (no atomics) and the GPU's thread-per-ball sweep, both run here, bit for bit."""
    from tpath import runtime
    from tpath.kernels import sweep as ksweep
    from tpath.verify import _bands

    runtime.ensure_init()
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 400))
    extent = np.array([w / res, h / res])
    xy = np.cumsum(rng.normal(scale=0.3, size=(n, 2)), axis=0) % (extent * 1.2) - 0.1 * extent  # a wandering path
    cen = np.ascontiguousarray(np.c_[xy, rng.normal(size=n)])
    radius = float(rng.uniform(0.1, 2.5))
    images = []
    for banded in (False, True):
        out = np.full((h, w), ksweep.EMPTY, dtype=np.float32)
        args = (cen, radius, -0.2, 0.1, res, out, np.empty(w), np.empty(h))
        if banded:
            start, balls = _bands(cen, radius, 0.1, res, h)
            assert start[-1] == balls.shape[0] and np.all(np.diff(start) >= 0)
            ksweep.sweep_bands(*args, ksweep.BAND_ROWS, start, balls, runtime.loop_rep())
        else:
            ksweep.sweep_balls(*args)
        images.append(out)
    np.testing.assert_array_equal(images[0], images[1])
    want = ref.sweep_balls_reference(cen, radius_mm=radius, origin_mm=(-0.2, 0.1), shape=(h, w), resolution=res)
    np.testing.assert_array_equal(np.where(images[1] >= np.float32(ksweep.EMPTY), np.float32(np.nan), images[1]), want)


def test_sweep_balls_skips_far_and_nonfinite_balls():
    cen = np.array([[1e9, 0.0, 0.0], [np.nan, 1.0, 1.0], [0.5, 0.5, 1.0]])
    out = sweep_balls(cen, radius_mm=0.3, origin_mm=(0.0, 0.0), shape=(4, 4), resolution=4.0)
    want = ref.sweep_balls_reference(cen[2:], radius_mm=0.3, origin_mm=(0.0, 0.0), shape=(4, 4), resolution=4.0)
    np.testing.assert_array_equal(out, want)
    # the pixel (1, 1) centre (0.375, 0.375) is 0.1768 mm from the ball centre
    assert out[1, 1] == np.float32(1.0 - math.sqrt(0.09 - 2 * 0.125**2))


def test_bad_spacing_is_a_config_error():
    zm = ZMap(z=np.zeros((3, 3), np.float32), mask=np.ones((3, 3), bool), origin_mm=(0.0, 0.0), resolution=1.0)
    tp = path(np.zeros((2, 3)), np.tile([0.0, 0.0, 1.0], (2, 1)), np.array([RAPID, CUT], np.uint8), 1.0)
    with pytest.raises(ConfigError, match="sweep_spacing_px"):
        sweep(zm, tp, radius_mm=1.0, spacing_px=0.0, method="balls")


# -- analytic cases ----------------------------------------------------------------
RES = 20.0  # px/mm
R = 2.0


def flat_plane_case(*, radius=R, n_passes_cut=None):
    """z = 0 over 10 x 10 mm; passes y = const 1 mm (20 px) apart on pixel-centre rows."""
    zm, _, _ = grid(lambda x, y: 0.0 * x, xlim=(0.0, 10.0), ylim=(0.0, 10.0), res=RES)
    ds = 1.0
    rows = np.arange(-30, 230, 20)  # pixel-centre rows of the passes, beyond the image on both sides
    if n_passes_cut is not None:
        rows = rows[:n_passes_cut]
    ys = (rows + 0.5) / RES
    xs = np.arange(-3.0, 13.0 + 1e-9, 0.05)

    def normal_of(p):
        return np.tile([0.0, 0.0, 1.0], (p.shape[0], 1))

    tp = passes(ys, lambda y: xs, lambda x, y: 0.0 * x, normal_of, radius)
    return zm, tp, ds, rows


@pytest.mark.parametrize("method", ["capsules", "balls"])
def test_flat_plane_scallop_is_the_formula(method):
    zm, tp, ds, _ = flat_plane_case()
    spacing_px = 0.5
    res = check(zm, tp, radius_mm=R, scallop_mm=0.1, step_mm=ds, spacing_px=spacing_px, method=method)
    want = R - math.sqrt(R * R - (ds / 2) ** 2)  # 0.063508 mm
    if method == "balls":
        # the cusps lie on pixel-centre rows; ball samples s = 0.025 mm apart along a
        # pass leave the envelope at most (s/2)^2 / (2 sqrt(R^2 - (ds/2)^2)) = 4.0e-5 mm high
        s = spacing_px / RES
        tol = (s / 2) ** 2 / (2 * math.sqrt(R * R - (ds / 2) ** 2)) + 1e-6
        row_tol = (s / 2) ** 2 / (2 * R)
    else:  # the exact sweep: float32 rounding of heights under 2 mm
        tol = row_tol = 4 * EPS32 * 2.0
    assert res.max_scallop_mm == pytest.approx(want, abs=tol)
    assert res.max_scallop_vertical_mm == pytest.approx(res.max_scallop_mm, abs=1e-7)  # level: cos(theta) = 1
    assert res.max_gouge_mm <= (1e-4 if method == "balls" else tol)
    assert res.uncut_area_mm2 == 0.0
    assert res.within_scallop and res.n_balls > 0
    assert res.n_segments == (0 if method == "balls" else int(np.count_nonzero(tp.move == CUT)))
    # the whole image is cut: machined is finite everywhere and never below the plane
    assert np.isfinite(res.machined).all()
    assert np.nanmin(res.scallop) >= -1e-7
    # the scallop image is a function of the row only (passes along x), peaked mid-way
    prof = res.scallop[res.interior.any(axis=1)]
    assert np.ptp(prof, axis=1).max() <= tol
    assert np.nanmax(res.scallop[20]) == pytest.approx(want, abs=tol)  # row 20 is mid-way between passes
    assert np.nanmax(np.abs(res.scallop[10])) <= row_tol  # row 10 is a pass


def test_flat_plane_interior_and_uncut_area():
    # R = 2.01 mm reaches +-40 px (40.2) around a pass row, pixel centres only
    radius = 2.01
    zm, tp, ds, rows = flat_plane_case(radius=radius, n_passes_cut=7)  # last pass row 90
    res = check(zm, tp, radius_mm=radius, scallop_mm=0.1, step_mm=ds, spacing_px=0.5)
    interior = interior_mask(zm.mask, min_distance_px=ds * RES)
    np.testing.assert_array_equal(res.interior, interior)
    assert interior.sum() == (200 - 2 * 19) ** 2  # distance to the padded border >= 20 px
    rr = np.arange(200)[:, None] * np.ones((1, 200), int)
    want_uncut = np.count_nonzero(interior & (rr > rows[-1] + 40)) / RES**2
    assert res.uncut_area_mm2 == pytest.approx(want_uncut, rel=0, abs=1e-12)
    assert np.isnan(res.machined[rr > rows[-1] + 40]).all()
    assert np.isfinite(res.machined[rr <= rows[-1] + 40]).all()


def test_nothing_swept_reports_no_scallop_and_no_gouge():
    zm, _, _ = grid(lambda x, y: 0.0 * x, xlim=(0.0, 5.0), ylim=(0.0, 5.0), res=4.0)
    tp = path(np.zeros((2, 3)), np.tile([0.0, 0.0, 1.0], (2, 1)), np.array([RAPID, RAPID], np.uint8), 1.0)
    res = check(zm, tp, radius_mm=1.0, scallop_mm=0.1, step_mm=0.5, spacing_px=0.5)
    assert math.isnan(res.max_scallop_mm) and res.max_gouge_mm == 0.0 and res.n_balls == 0
    assert res.uncut_area_mm2 == pytest.approx(res.interior.sum() / 16.0)
    assert np.isnan(res.machined).all() and np.isnan(res.scallop).all()


def _pass_x(radius_disc, dx):
    def xs_of(y):
        half = math.sqrt(max(radius_disc**2 - y * y, 0.0))
        n = int(math.floor(half / dx))
        return np.arange(-n, n + 1) * dx

    return xs_of


def _max_centre_step(tp):
    seg = tp.segment_lengths("center")
    return float(seg[tp.move == CUT].max())


def test_tangent_balls_on_a_sphere_cap_do_not_gouge():
    rs, off, rc = 10.0, 5.0, 6.0  # z = sqrt(Rs^2 - r^2) - off over r <= rc

    def f(x, y):
        return np.sqrt(rs * rs - x * x - y * y) - off

    zm, _, _ = grid(f, xlim=(-7.0, 7.0), ylim=(-7.0, 7.0), res=RES, mask_fn=lambda X, Y: X**2 + Y**2 <= rc**2)

    def normal_of(p):
        c = np.array([0.0, 0.0, -off])
        return (p - c) / rs

    dx = 1.0 / RES
    tp = passes(np.arange(-5.9, 5.95, 0.8), _pass_x(rc, dx), f, normal_of, R)
    res = check(zm, tp, radius_mm=R, scallop_mm=0.25, step_mm=0.8, spacing_px=0.5)
    # Tangent balls outside a convex sphere never cut it; what is left is the chord
    # of the ball-centre circle between path points (radius >= sqrt((Rs+R)^2 - yc^2),
    # yc = 5.9 (Rs+R)/Rs) and float32 heights.
    yc = 5.9 * (rs + R) / rs
    rho_c = math.sqrt((rs + R) ** 2 - yc * yc)
    bound = _max_centre_step(tp) ** 2 / (8 * rho_c) + 4 * EPS32 * 5.0
    assert bound < 1e-4
    assert res.max_gouge_mm <= bound
    assert res.uncut_area_mm2 == 0.0
    assert 0.0 < res.max_scallop_mm < res.max_scallop_vertical_mm  # inclined: normal < vertical


def test_tangent_balls_in_a_bowl_do_not_gouge():
    rb, off, rc = 10.0, 12.0, 6.0  # z = off - sqrt(Rb^2 - r^2), lower half of a sphere, Rb > R

    def f(x, y):
        return off - np.sqrt(rb * rb - x * x - y * y)

    zm, _, _ = grid(f, xlim=(-7.0, 7.0), ylim=(-7.0, 7.0), res=RES, mask_fn=lambda X, Y: X**2 + Y**2 <= rc**2)

    def normal_of(p):
        return (np.array([0.0, 0.0, off]) - p) / rb

    tp = passes(np.arange(-5.9, 5.95, 0.8), _pass_x(rc, 1.0 / RES), f, normal_of, R)
    res = check(zm, tp, radius_mm=R, scallop_mm=0.25, step_mm=0.8, spacing_px=0.5)
    # Every ball lies inside the sphere of radius Rb (its centre is Rb - R from the
    # sphere's centre), and so does every ball on a chord between two centres:
    # no gouge at all but float32 rounding of the heights (|z| < 4.1 mm).
    assert res.max_gouge_mm <= 4 * EPS32 * 4.1
    assert res.uncut_area_mm2 == 0.0
    assert 0.0 < res.max_scallop_mm <= 0.25


@settings(deadline=None, max_examples=40)
@given(st.integers(0, 2**32 - 1), st.integers(1, 50), st.integers(1, 50), st.booleans(), st.booleans(),
       st.sampled_from([-np.inf, 0.1, 0.25]))
def test_assess_kernel_equals_numpy_twin(seed, h, w, with_reference, nan_gradient, normal_from):
    """kernels.assess (verify.assess) against its numpy twin, bit for bit: unreached pixels (NaN and EMPTY),
    pixels off the mask, non-finite design, gouges, a reference surface, NaN gradients inside."""
    from tpath.kernels import sweep as ksweep
    from tpath.verify import assess

    rng = np.random.default_rng(seed)
    design = rng.uniform(-2, 2, (h, w)).astype(np.float32)
    design[rng.random((h, w)) < 0.05] = np.nan
    machined = (design + rng.uniform(-0.05, 0.4, (h, w))).astype(np.float32)
    machined[rng.random((h, w)) < 0.1] = np.nan
    machined[rng.random((h, w)) < 0.1] = np.float32(ksweep.EMPTY)
    mask = rng.random((h, w)) < 0.85
    gx = rng.normal(0, 1, (h, w)).astype(np.float32)
    gy = rng.normal(0, 1, (h, w)).astype(np.float32)
    if nan_gradient:
        gx[rng.random((h, w)) < 0.02] = np.nan
    reference = (design + rng.uniform(0, 0.1, (h, w))).astype(np.float32) if with_reference else None
    zm = ZMap(z=design, mask=mask, origin_mm=(0.0, 0.0), resolution=2.0)
    step_mm = float(rng.choice([0.0, 0.6, 2.0]))
    got = assess(zm, machined, scallop_mm=0.25, step_mm=step_mm, gradient_xy=(gx, gy), reference=reference,
                 normal=True, normal_from_mm=normal_from)
    want = ref.assess_reference(machined, design, mask, got.interior, gx, gy, reference, normal_from)
    assert np.array_equal(got.interior, interior_mask(mask, min_distance_px=step_mm * 2.0))
    for name in ("machined", "scallop"):
        assert getattr(got, name).dtype == np.float32
        assert np.array_equal(getattr(got, name).view(np.uint32), want[name].view(np.uint32))  # NaNs' bits too
    np.testing.assert_array_equal(got.normal_scallop, want["normal"])
    for name in ("max_scallop_mm", "max_scallop_vertical_mm"):
        assert (getattr(got, name) == want[name]) or (getattr(got, name) != getattr(got, name) and want[name] != want[name])
    assert got.max_gouge_mm == max(0.0, -want["gouge_min"])
    assert got.uncut_area_mm2 == want["uncut"] * zm.pixel_area_mm2
    plain = assess(zm, machined, scallop_mm=0.25, step_mm=step_mm, gradient_xy=(gx, gy), reference=reference)
    assert plain.normal_scallop is None
    for name in ("max_scallop_mm", "max_scallop_vertical_mm", "max_gouge_mm", "uncut_area_mm2"):
        a, b = getattr(plain, name), getattr(got, name)
        assert a == b or (a != a and b != b)


@settings(deadline=None, max_examples=40)
@given(capsule_paths())
def test_capsule_kernels_thread_per_segment_and_banded_agree(case):
    """The GPU's capsule kernel (a thread per segment, atomic minima), run here on the CPU, gives the banded
    kernel's image bit for bit."""
    from tpath import runtime
    from tpath.kernels import sweep as ksweep
    from tpath.verify import segments, sweep_segments

    pts, move, radius, res, shape, origin = case
    normal = np.tile([0.0, 0.0, 1.0], (pts.shape[0], 1))
    tp = path(pts - radius * normal, normal, move, radius)
    seg = segments(tp.center, tp.move, radius_mm=radius)
    banded = sweep_segments(seg, radius_mm=radius, origin_mm=origin, shape=shape, resolution=res)
    out = np.full(shape, ksweep.EMPTY, dtype=np.float32)
    runtime.ensure_init()
    with runtime.kernel_settings():
        ksweep.sweep_capsules(seg, float(radius), float(origin[0]), float(origin[1]), float(res), out,
                              np.empty(shape[1]), np.empty(shape[0]))
    out[out >= np.float32(ksweep.EMPTY)] = np.nan
    np.testing.assert_array_equal(out, banded)
