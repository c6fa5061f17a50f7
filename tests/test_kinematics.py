"""Kinematic feed model: exact answers for lines and rotations, kernel vs twin, travel sums."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tpath._reference import knot_speeds_reference
from tpath.config import MachineConfig
from tpath.errors import PlanningError
from tpath.kinematics import (
    _check,
    _time_model,
    estimate_time,
    knot_limits,
    knot_speeds,
    segment_limits,
    segment_times,
)
from tpath.machine import tool_axis
from tpath.toolpath import CUT, LINK, RAPID, Toolpath

MACHINE = MachineConfig(time_model="blended")  # these tests pin the "blended" model (tests/test_time_linuxcnc.py the default)
F = MACHINE.feed_mm_min / 60.0  # mm/s
A_LIN = MACHINE.max_acceleration[0]  # mm/s^2
V_B, V_C = MACHINE.max_velocity[3] / 60.0, MACHINE.max_velocity[4] / 60.0  # deg/s
A_B, A_C = MACHINE.max_acceleration[3], MACHINE.max_acceleration[4]  # deg/s^2


def path(tips, moves, *, b_deg=None, c_deg=None, machine=MACHINE) -> Toolpath:
    """Tool tips (N, 3) mm; normal = axis so that cc = tip."""
    tips = np.asarray(tips, dtype=np.float64).reshape(-1, 3)
    n = tips.shape[0]
    b = np.zeros(n) if b_deg is None else np.radians(np.asarray(b_deg, dtype=np.float64))
    c = np.zeros(n) if c_deg is None else np.radians(np.asarray(c_deg, dtype=np.float64))
    ax = tool_axis(b, c)
    return Toolpath.build(
        cc=tips, normal=ax, axis=ax, move=moves, radius_mm=2.0, machine=machine, b_rad=b, c_rad=c
    )


def straight(length, n=2, direction=(1.0, 0.0, 0.0), kind=CUT):
    d = np.asarray(direction, dtype=np.float64)
    d /= np.linalg.norm(d)
    t = np.linspace(0.0, length, n)
    return path(t[:, None] * d, [RAPID] + [kind] * (n - 1))


@pytest.mark.parametrize("length", [0.5, 10.0, 123.4])
@pytest.mark.parametrize("n", [2, 7])
def test_straight_line_at_feed_is_exact(length, n):
    assert length >= F**2 / A_LIN
    est = estimate_time(straight(length, n), MACHINE)
    assert est.total_s == pytest.approx(length / F + F / A_LIN, rel=1e-12)
    assert est.cut_s == pytest.approx(est.total_s, rel=1e-15)
    assert est.link_s == 0.0 and est.rapid_s == 0.0
    assert est.segment_s[0] == 0.0 and est.segment_s.shape == (n,)
    assert est.speed[0] == 0.0 and est.speed[-1] == 0.0
    np.testing.assert_allclose(est.speed[1:-1], F, rtol=1e-12)  # cruising at every inner point
    assert est.b_travel_deg == 0.0 and est.c_travel_deg == 0.0


def test_diagonal_line_gets_the_acceleration_of_two_axes():
    """Along X = Y each linear axis carries 1/sqrt 2 of the tangential acceleration."""
    length = 20.0
    est = estimate_time(straight(length, 2, direction=(1.0, 1.0, 0.0)), MACHINE)
    assert est.total_s == pytest.approx(length / F + F / (math.sqrt(2.0) * A_LIN), rel=1e-12)


def test_rapid_runs_at_rapid_speed():
    r = MACHINE.rapid_mm_min / 60.0
    length = 100.0
    assert length >= r**2 / A_LIN
    est = estimate_time(straight(length, 5, kind=RAPID), MACHINE)
    assert est.rapid_s == pytest.approx(length / r + r / A_LIN, rel=1e-12)
    assert est.cut_s == 0.0


@pytest.mark.parametrize("n", [2, 4])
def test_short_line_never_reaches_feed(n):
    length = 0.05
    assert length < F**2 / A_LIN
    est = estimate_time(straight(length, n), MACHINE)
    assert est.total_s == pytest.approx(2.0 * math.sqrt(length / A_LIN), rel=1e-12)
    assert est.speed.max() <= math.sqrt(A_LIN * length) * (1.0 + 1e-12) < F  # the triangle's peak


@pytest.mark.parametrize("db", [15.0, 60.0, 110.0])
def test_b_rotation_is_limited_by_b(db):
    """A pure B rotation about the pivot: dB / vB + vB / aB (trapezoid since dB >= vB^2 / aB)."""
    assert db >= V_B**2 / A_B
    tp = path(np.zeros((2, 3)), [RAPID, CUT], b_deg=[0.0, db])
    np.testing.assert_allclose(tp.machine[:, :3], 0.0, atol=1e-12)
    est = estimate_time(tp, MACHINE)
    assert est.total_s == pytest.approx(db / V_B + V_B / A_B, rel=1e-12)
    assert est.b_travel_deg == pytest.approx(db, rel=1e-12)


def test_small_b_rotation_is_a_triangle():
    db = 4.0
    assert db < V_B**2 / A_B
    est = estimate_time(path(np.zeros((2, 3)), [RAPID, CUT], b_deg=[10.0, 10.0 + db]), MACHINE)
    assert est.total_s == pytest.approx(2.0 * math.sqrt(db / A_B), rel=1e-12)


def test_c_rotation_is_limited_by_c():
    """C turns 300 deg in 10 deg steps at B = 30 deg, tip on the pivot."""
    c = np.arange(0.0, 301.0, 10.0)
    n = c.shape[0]
    tp = path(np.zeros((n, 3)), [RAPID] + [CUT] * (n - 1), b_deg=np.full(n, 30.0), c_deg=c)
    np.testing.assert_allclose(tp.machine[:, 4], c, atol=1e-9)
    est = estimate_time(tp, MACHINE)
    assert est.total_s == pytest.approx(300.0 / V_C + V_C / A_C, rel=1e-12)
    assert est.c_travel_deg == pytest.approx(300.0, rel=1e-12)
    assert est.b_travel_deg == 0.0


def test_slow_b_axis_caps_the_linear_feed():
    """10 mm along X while B tilts 30 deg: B sets both the speed and the acceleration."""
    length, db = 10.0, 30.0
    tp = path([[0.0, 0.0, 0.0], [length, 0.0, 0.0]], [RAPID, CUT], b_deg=[0.0, db])
    est = estimate_time(tp, MACHINE)
    assert est.total_s == pytest.approx(db / V_B + V_B / A_B, rel=1e-12)  # 1.5 s
    assert est.total_s > 2.0 * (length / F + F / A_LIN)  # the feed alone would take 0.608 s


def test_stops_at_kind_change_and_sharp_corner_only():
    pts = [[0, 0, 0], [10, 0, 0], [20, 0, 0], [30, 5, 0], [20, 5, 0], [10, 5, 0]]
    #      rapid,     cut,        cut,        cut(45d),  cut(rev)   link
    moves = [RAPID, CUT, CUT, CUT, CUT, LINK]
    est = estimate_time(path(pts, moves), MACHINE)
    # knot 2 turns by atan(5/10) = 26.6 deg: no stop; knot 3 turns by 153.4 deg: stop;
    # knot 4 (straight on) changes CUT -> LINK: stop
    assert est.speed[2] == pytest.approx(F, rel=1e-12)
    assert est.speed[3] == 0.0 and est.speed[4] == 0.0 and est.speed[-1] == 0.0
    assert est.n_stops == 4
    assert est.link_s == pytest.approx(10.0 / F + F / A_LIN, rel=1e-12)
    # a 90 deg corner does not stop (turn must exceed corner_stop_deg), an 80 deg threshold does
    sq = path([[0, 0, 0], [10, 0, 0], [10, 10, 0]], [RAPID, CUT, CUT])
    assert estimate_time(sq, MACHINE).speed[1] > 0.0
    assert estimate_time(sq, MACHINE, corner_stop_deg=80.0).speed[1] == 0.0


def test_out_and_back_through_a_repeated_point():
    """The reversal stops even with a zero-length segment between; that segment takes 0 s."""
    tp = path([[0, 0, 0], [10, 0, 0], [10, 0, 0], [0, 0, 0]], [RAPID, CUT, CUT, CUT])
    est = estimate_time(tp, MACHINE)
    assert est.segment_s[2] == 0.0
    assert est.total_s == pytest.approx(2.0 * (10.0 / F + F / A_LIN), rel=1e-12)


def test_travel_sums():
    b = [0.0, 30.0, 10.0, 10.0, 45.0]
    c = [0.0, 90.0, -45.0, 120.0, 120.0]
    tp = path(np.zeros((5, 3)), [RAPID, CUT, CUT, LINK, RAPID], b_deg=b, c_deg=c)
    est = estimate_time(tp, MACHINE)
    assert est.b_travel_deg == pytest.approx(30 + 20 + 0 + 35, rel=1e-12)
    assert est.c_travel_deg == pytest.approx(90 + 135 + 165 + 0, rel=1e-12)
    assert est.total_s == pytest.approx(est.cut_s + est.link_s + est.rapid_s, rel=1e-12)
    assert np.all(est.segment_s[1:] > 0.0)


def test_empty_and_single_point():
    for n in (0, 1):
        tp = path(np.zeros((n, 3)), [RAPID] * n)
        est = estimate_time(tp, MACHINE)
        assert est.total_s == 0.0 and est.segment_s.shape == (n,) and est.speed.shape == (n,)


def test_bad_move_code_raises():
    tp = straight(5.0, 3)
    tp.move[1] = 7
    with pytest.raises(PlanningError, match="toolpath.move"):
        estimate_time(tp, MACHINE)


@settings(deadline=None, max_examples=40)
@given(
    n=st.integers(min_value=0, max_value=60),
    seed=st.integers(min_value=0, max_value=2**32 - 1),
    zero_frac=st.floats(min_value=0.0, max_value=0.5),
)
def test_kernel_equals_twin_on_random_inputs(n, seed, zero_frac):
    rng = np.random.default_rng(seed)
    s = rng.exponential(1.0, n)
    s[rng.random(n) < zero_frac] = 0.0
    acc = rng.uniform(0.1, 3000.0, n)
    lim = rng.uniform(0.0, 200.0, n)
    lim[rng.random(n) < 0.2] = 0.0
    if n:
        s[0], lim[0], lim[-1] = 0.0, 0.0, 0.0
    got = knot_speeds(s, acc, lim)
    want = knot_speeds_reference(s, acc, lim)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)


@settings(deadline=None, max_examples=25)
@given(n=st.integers(min_value=2, max_value=80), seed=st.integers(min_value=0, max_value=2**32 - 1))
def test_random_paths_kernel_twin_and_model_invariants(n, seed):
    rng = np.random.default_rng(seed)
    tips = np.cumsum(rng.normal(0.0, 2.0, (n, 3)), axis=0)
    rep = np.flatnonzero(rng.random(n) < 0.1)
    rep = rep[rep > 0]
    tips[rep] = tips[rep - 1]
    b = np.clip(np.cumsum(rng.normal(0.0, 5.0, n)), 0.0, 110.0)
    c = np.cumsum(rng.normal(0.0, 20.0, n))
    moves = rng.choice([CUT, LINK, RAPID], n, p=[0.7, 0.2, 0.1])
    moves[0] = RAPID
    tp = path(tips, moves, b_deg=b, c_deg=c)
    s, vlim, acc, tip_len = segment_limits(tp, MACHINE)
    lim = knot_limits(tp, vlim, tip_len)
    np.testing.assert_allclose(knot_speeds(s, acc, lim), knot_speeds_reference(s, acc, lim), rtol=1e-13, atol=1e-13)

    est = estimate_time(tp, MACHINE)
    u = est.speed
    assert u[0] == 0.0 and u[-1] == 0.0 and np.all(u <= lim + 1e-12)
    # every knot pair is reachable with the segment acceleration
    du2 = np.abs(u[1:] ** 2 - u[:-1] ** 2)
    assert np.all(du2 <= 2.0 * acc[1:] * s[1:] * (1 + 1e-9) + 1e-12)
    # time never beats cruising at the segment limit, and the kinds add up
    moving = s[1:] > 0
    assert np.all(est.segment_s[1:][moving] >= s[1:][moving] / vlim[1:][moving] * (1 - 1e-12))
    assert np.all(est.segment_s[1:][~moving] == 0.0)
    assert np.all(np.isfinite(est.segment_s))
    assert est.total_s == pytest.approx(est.cut_s + est.link_s + est.rapid_s, rel=1e-12)
    np.testing.assert_allclose(est.b_travel_deg, np.abs(np.diff(tp.machine[:, 3])).sum(), rtol=1e-12)
    np.testing.assert_allclose(est.c_travel_deg, np.abs(np.diff(tp.machine[:, 4])).sum(), rtol=1e-12)


@settings(deadline=None, max_examples=40)
@given(
    n=st.integers(min_value=3, max_value=120),
    seed=st.integers(min_value=0, max_value=2**32 - 1),
    corner=st.sampled_from([90.0, 30.0, 150.0]),
)
def test_fused_kernel_equals_the_numpy_chain(n, seed, corner):
    """kernels.feed.time_model gives what segment_limits -> knot_limits -> knot_speeds -> segment_times give."""
    rng = np.random.default_rng(seed)
    tips = np.cumsum(rng.normal(0.0, 2.0, (n, 3)), axis=0)
    tips[rng.random(n) < 0.2] = 0.0  # some repeated points (no direction) ...
    tips[1:][np.all(tips[1:] == 0.0, axis=1)] = tips[:-1][np.all(tips[1:] == 0.0, axis=1)]  # ... as repeats
    axis_steps = rng.random(n) < 0.3  # some pure rotations
    b = np.clip(np.cumsum(rng.normal(0.0, 5.0, n) * axis_steps), 0.0, 110.0)
    c = np.cumsum(rng.normal(0.0, 20.0, n) * axis_steps)
    moves = rng.choice([CUT, LINK, RAPID], n, p=[0.7, 0.2, 0.1])
    moves[0] = RAPID
    tp = path(tips, moves, b_deg=b, c_deg=c)
    s, vlim, acc, tip_len = segment_limits(tp, MACHINE, rho_mm_per_rad=2.0)
    lim = knot_limits(tp, vlim, tip_len, corner_stop_deg=corner)
    u = knot_speeds(s, acc, lim)
    t = segment_times(s, vlim, acc, u)
    got = _time_model(*_check(tp), MACHINE, rho_mm_per_rad=2.0, corner_stop_deg=corner)
    for name, g, w in zip(("s", "vlim", "acc", "tip_len", "limit", "speed", "segment_s"), got, (s, vlim, acc, tip_len, lim, u, t)):
        assert np.array_equal(g == 0.0, w == 0.0), name  # the same stops and standstills
        assert np.array_equal(np.isinf(g), np.isinf(w)), name
        fin = np.isfinite(w)
        np.testing.assert_allclose(g[fin], w[fin], rtol=1e-12, atol=0.0, err_msg=name)
    est = estimate_time(tp, MACHINE, rho_mm_per_rad=2.0, corner_stop_deg=corner)
    assert est.total_s == pytest.approx(float(t.sum()), rel=1e-12)
