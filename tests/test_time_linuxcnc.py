"""The default time model ("linuxcnc"): closed forms, kernel vs twin, and LinuxCNC's own planner."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import tpath
from tpath._reference import parabolic_blend_times_reference
from tpath.config import Config, MachineConfig
from tpath.gcode import gcode_text, inverse_time_f
from tpath.kinematics import estimate_time, linuxcnc_segments, parabolic_blend_times
from tpath.machine import tool_axis
from tpath.surface import Surface
from tpath.toolpath import CUT, RAPID, Toolpath

M = MachineConfig()
F = M.feed_mm_min / 60.0  # mm/s


def machine_path(mach, moves) -> Toolpath:
    """A path given by its machine positions (N, 5): pivot at the origin, B = C = 0 means tip = X Y Z."""
    mach = np.asarray(mach, dtype=np.float64)
    b, c = np.radians(mach[:, 3]), np.radians(mach[:, 4])
    ax = tool_axis(b, c)
    # the tip whose machine position is mach: M^-1 applied to X Y Z (table rotation, pivot at 0)
    from tpath.machine import table_rotation

    tip = np.einsum("nji,nj->ni", table_rotation(b, c), mach[:, :3])
    tp = Toolpath.build(cc=tip, normal=ax, axis=ax, move=moves, radius_mm=2.0, machine=M, b_rad=b, c_rad=c)
    np.testing.assert_allclose(tp.machine, mach, atol=1e-9)
    return tp


def g94(tp) -> float:
    return estimate_time(tp, M, feed_mode="mm_per_min").total_s


def test_line_from_rest_to_rest_at_half_acceleration():
    a = 0.5 * M.max_acceleration[0]
    for length in (0.05, 2.0, 40.0):  # a triangle and two trapezoids
        tp = machine_path([[0, 0, 0, 0, 0], [length, 0, 0, 0, 0]], [RAPID, CUT])
        want = length / F + F / a if length >= F * F / a else 2.0 * math.sqrt(length / a)
        assert g94(tp) == pytest.approx(want, rel=1e-12)


def test_pure_rotation_runs_in_degrees():
    tp = machine_path([[0, 0, 0, 10.0, 0], [0, 0, 0, 40.0, 0]], [RAPID, CUT])
    v = min(M.feed_mm_min / 60.0, M.max_velocity[3] / 60.0)  # G94: the angular feed is F deg/min
    a = 0.5 * M.max_acceleration[3]
    assert g94(tp) == pytest.approx(30.0 / v + v / a, rel=1e-12)


def test_arc_with_c_turning_blends_to_one_ramp():
    """A circle in X Y with C turning along: every segment C-limited alike and long enough to cruise, so the
    parabolic blends hand the speed on in full and the whole arc takes (chord sum) / v + v / a."""
    r, n = 50.0, 30
    th = np.radians(np.linspace(0.0, 120.0, n + 1))
    mach = np.c_[r * np.cos(th), r * np.sin(th), np.zeros(n + 1), np.full(n + 1, 10.0), np.degrees(th)]
    tp = machine_path(mach, [RAPID] + [CUT] * n)
    chord = 2.0 * r * math.sin(0.5 * (th[1] - th[0]))
    a = 0.5 * min(M.max_acceleration[4] * chord / math.degrees(th[1] - th[0]), M.max_acceleration[0])
    v = F
    assert chord >= v * v / a  # long segments: the closed form holds
    assert g94(tp) == pytest.approx(n * chord / v + v / a, rel=1e-4)  # positions rounded to 4 decimals


def test_inverse_time_speeds_are_the_blended_block_times():
    n = 40
    x = np.cumsum(np.r_[0.0, np.full(n, 1.5)])
    mach = np.c_[x, np.zeros(n + 1), np.zeros(n + 1), np.linspace(0.0, 8.0, n + 1), np.zeros(n + 1)]
    tp = machine_path(mach, [RAPID] + [CUT] * n)
    blended = estimate_time(tp, M, model="blended")
    length, vel, acc, moving, _dir, _rot = linuxcnc_segments(tp, M, blended.segment_s)
    f = np.round(inverse_time_f(blended.segment_s), 4)
    np.testing.assert_allclose(vel[1:], np.minimum(length[1:] * f[1:] / 60.0, length[1:] / 1.02e-3), rtol=1e-12)
    assert moving[1:].all() and not moving[0]
    # acceleration: the binding axis (B here) over its share of the planner length
    np.testing.assert_allclose(acc[1:], M.max_acceleration[3] * 1.5 / (8.0 / n), rtol=1e-9)


def test_kernel_matches_twin_on_random_segments():
    rng = np.random.default_rng(7)
    for m in (1, 2, 17, 400):
        L = rng.uniform(0.001, 5.0, m)
        V = rng.uniform(0.5, 40.0, m)
        A = rng.uniform(5.0, 1500.0, m)
        corner = np.where(rng.random(m) < 0.4, rng.uniform(0.0, 60.0, m), -1.0)  # tangent and parabolic mixed
        got = parabolic_blend_times(L, V, A, corner)
        want = parabolic_blend_times_reference(L, V, A, corner)
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-15)
        seg_t, start, end = got
        assert (seg_t > 0).all() and (start <= V + 1e-12).all() and (end[corner < 0] == 0).all()
        assert seg_t.sum() >= (L / V).sum() * (1 - 1e-12)  # no segment beats its cap


def test_tangent_chain_is_one_trapezoid():
    """Collinear X Y Z segments (no rotation) are tangent: one ramp up at full acceleration, cruise, and the
    last segment's ramp down at half (it ends the program in a parabolic blend)."""
    n, step = 50, 2.0
    mach = np.c_[np.arange(n + 1) * step, np.zeros((n + 1, 2)), np.full(n + 1, 10.0), np.zeros(n + 1)]
    tp = machine_path(mach, [RAPID] + [CUT] * n)
    a = M.max_acceleration[0]
    want = (n * step - F * F / (2 * a) - F * F / a) / F + F / a + 2 * F / a  # up at a, cruise, down at a / 2
    assert g94(tp) == pytest.approx(want, rel=1e-9)


def test_default_model_is_linuxcnc_and_blended_stays_selectable():
    tp = machine_path([[0, 0, 0, 0, 0], [5, 0, 0, 1, 0], [10, 0, 0, 2, 0]], [RAPID, CUT, CUT])
    assert MachineConfig().time_model == "linuxcnc"
    assert estimate_time(tp, M).total_s == estimate_time(tp, M, model="linuxcnc").total_s
    blended = dataclasses.replace(M, time_model="blended")
    assert estimate_time(tp, blended).total_s == estimate_time(tp, M, model="blended").total_s
    assert estimate_time(tp, M).total_s > estimate_time(tp, blended).total_s  # rotary moves stop and blend


# -- against LinuxCNC itself ------------------------------------------------------------------------
linuxcnc = pytest.importorskip("tpath.linuxcnc")
needs_lcnc = pytest.mark.skipif(not linuxcnc.available(), reason=str(linuxcnc.unavailable_reason()))


def _head(tp: Toolpath, n: int) -> Toolpath:
    kw = {f.name: getattr(tp, f.name) for f in dataclasses.fields(tp)}
    for k, v in kw.items():
        if isinstance(v, np.ndarray) and v.shape[:1] == (tp.n_points,):
            kw[k] = v[:n]
    kw["curves"] = tp.curves[:0]
    return Toolpath(**kw)


@pytest.fixture(scope="module")
def dome_part():
    s = Surface.from_function(lambda x, y: 8.0 - 0.004 * (x * x + 1.5 * y * y), (-30, 30), (-25, 25), 61, name="dome")
    cfg = Config.from_dict({"image": {"resolution_px_per_mm": 5.0}, "evaluation": {"verify": False}})
    return tpath.plan(s, cfg), cfg


@needs_lcnc
@pytest.mark.parametrize("which", ["region", "isoplanar_x"])
def test_model_within_10_percent_of_linuxcnc(dome_part, which):
    r, cfg = dome_part
    tp = r.toolpath if which == "region" else r.benchmarks[which].toolpath
    tp = _head(tp, 300)
    text = gcode_text(tp, cfg, part_id="dome")
    got = linuxcnc.run_program(text, cfg.machine, speedup=20.0, timeout_s=300.0)
    model = estimate_time(tp, cfg.machine).total_s
    assert got.motion_s > 0
    assert abs(model / got.motion_s - 1.0) < 0.10, (model, got.motion_s)


@needs_lcnc
def test_linuxcnc_line_closed_form():
    """A lone straight G94 line: LinuxCNC's planner takes L / F + F / a at half the X acceleration."""
    text = "G21 G90 G94\nG0 X0 Y0 Z0 B0 C0\nG1 X40 Y0 Z0 B0 C0 F1000\nM2\n"
    got = linuxcnc.run_program(text, M, lines=(3, 3), speedup=10.0, timeout_s=120.0)
    tp = machine_path([[0, 0, 0, 0, 0], [40, 0, 0, 0, 0]], [RAPID, CUT])
    assert got.motion_s == pytest.approx(g94(tp), rel=0.02)


@pytest.mark.parametrize("feed_mode", ["inverse_time", "mm_per_min"])
def test_blocks_kernel_matches_numpy_twins(feed_mode):
    from tpath.kinematics import _linuxcnc_blocks, linuxcnc_corners

    rng = np.random.default_rng(11)
    n = 300
    steps = rng.normal(0.0, 1.0, (n, 5)) * [0.8, 0.8, 0.3, 0.4, 1.5]
    steps[rng.random(n) < 0.3, 3:] = 0.0  # X Y Z-only blocks: tangent junctions
    steps[rng.random(n) < 0.05] = 0.0  # repeated points: dropped blocks
    steps[rng.random(n) < 0.05, :3] = 0.0  # pure rotations
    mach = np.cumsum(steps, axis=0) + [0, 0, 0, 20, 0]
    moves = np.where(rng.random(n) < 0.1, RAPID, CUT).astype(np.uint8)
    tp = machine_path(mach, moves)
    blended = estimate_time(tp, M, model="blended")
    block_s = blended.segment_s if feed_mode == "inverse_time" else None
    idx, L, V, A, C = _linuxcnc_blocks(tp, M, block_s, feed_mode=feed_mode, decimals=4)
    length, vel, acc, moving, direction, rotary = linuxcnc_segments(tp, M, block_s, feed_mode=feed_mode)
    np.testing.assert_array_equal(idx, np.flatnonzero(moving))
    np.testing.assert_allclose(L, length[idx], rtol=1e-13)
    np.testing.assert_allclose(V, vel[idx], rtol=1e-12)
    np.testing.assert_allclose(A, acc[idx], rtol=1e-12)
    want = linuxcnc_corners(length[idx], acc[idx], direction[idx], rotary[idx])
    np.testing.assert_array_equal(C < 0, want < 0)
    assert (C >= 0).sum() > 10
    np.testing.assert_allclose(C, want, rtol=1e-6)  # acos of a cosine near 1 amplifies its last bits (FMA)
