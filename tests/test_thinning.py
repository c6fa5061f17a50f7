"""Tool-path thinning: both tolerances hold for every dropped point, kernel vs twin, curves re-indexed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpath._reference import thin_runs_reference
from tpath.config import Config, MachineConfig
from tpath.machine import tool_axis
from tpath.thinning import cut_runs, thin_mask, thin_toolpath
from tpath.toolpath import CURVE_DTYPE, CUT, LINK, RAPID, Toolpath

M = MachineConfig()


def make_path(cc, b_deg, c_deg, moves, curves=None) -> Toolpath:
    b, c = np.radians(b_deg), np.radians(c_deg)
    ax = tool_axis(b, c)
    return Toolpath.build(cc=np.asarray(cc, float), normal=ax, axis=ax, move=moves, radius_mm=2.0, machine=M,
                          b_rad=b, c_rad=c, curves=curves)


def wavy(n=400, seed=0):
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, 40.0, n)
    cc = np.c_[x, 3.0 * np.sin(x / 7.0) + 1e-3 * rng.standard_normal(n), 0.05 * x**1.5 / 10]
    b = 20.0 + 15.0 * np.sin(x / 9.0)
    c = 30.0 * np.cos(x / 13.0)
    moves = np.full(n, CUT, dtype=np.uint8)
    moves[0] = RAPID
    moves[n // 3] = LINK
    return make_path(cc, b, c, moves)


def check_dropped_within(tp: Toolpath, keep: np.ndarray, tol_mm: float, tol_rad: float) -> int:
    """Assert every dropped point is within both tolerances of the chord of kept points around it."""
    kept = np.flatnonzero(keep)
    dropped = np.flatnonzero(~keep)
    pos = np.searchsorted(kept, dropped)
    a, e = kept[pos - 1], kept[pos]
    pa, pe, p = tp.cc[a], tp.cc[e], tp.cc[dropped]
    ab, ap = pe - pa, p - pa
    t = np.clip(np.einsum("ij,ij->i", ap, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    dist = np.linalg.norm(ap - t[:, None] * ab, axis=1)
    assert (dist <= tol_mm * (1 + 1e-9)).all(), dist.max()
    bc = np.radians(tp.machine[:, 3:5])
    interp = (1 - t)[:, None] * bc[a] + t[:, None] * bc[e]
    got = np.einsum("ij,ij->i", tool_axis(interp[:, 0], interp[:, 1]), tool_axis(bc[dropped, 0], bc[dropped, 1]))
    assert (np.arccos(np.clip(got, -1, 1)) <= tol_rad + 1e-9).all()
    # and only points between two feed moves of one kind were dropped
    assert (tp.move[dropped] != RAPID).all() and (tp.move[dropped + 1] == tp.move[dropped]).all()
    return dropped.size


@pytest.mark.parametrize("tol_mm, tol_rad", [(0.005, 0.01), (0.05, 0.002), (0.02, 0.05)])
def test_every_dropped_point_lies_within_both_tolerances(tol_mm, tol_rad):
    tp = wavy()
    keep = thin_mask(tp, chordal_tolerance_mm=tol_mm, axis_tolerance_rad=tol_rad)
    n_dropped = check_dropped_within(tp, keep, tol_mm, tol_rad)
    assert n_dropped > 0
    out = thin_toolpath(tp, chordal_tolerance_mm=tol_mm, axis_tolerance_rad=tol_rad)
    assert out.n_points == int(keep.sum())
    np.testing.assert_array_equal(out.machine, tp.machine[keep])


def test_kernel_matches_twin():
    tp = wavy(300, seed=3)
    start, count = cut_runs(tp)
    want = thin_runs_reference(tp.cc, np.radians(tp.machine[:, 3:5]), start, count, tolerance_mm=0.01,
                               axis_tolerance_rad=0.01)
    got = thin_mask(tp, chordal_tolerance_mm=0.01, axis_tolerance_rad=0.01)
    inside = np.zeros(tp.n_points, dtype=bool)
    for s, n in zip(start, count):
        inside[s:s + n] = True
    np.testing.assert_array_equal(got[inside], want[inside])
    assert got[~inside].all()


def test_straight_line_keeps_its_ends_and_a_swinging_axis_keeps_more():
    n = 101
    cc = np.c_[np.linspace(0, 50, n), np.zeros(n), np.zeros(n)]
    moves = np.r_[RAPID, np.full(n - 1, CUT)].astype(np.uint8)
    flat = make_path(cc, np.full(n, 10.0), np.zeros(n), moves)
    assert thin_mask(flat, chordal_tolerance_mm=0.005, axis_tolerance_rad=0.01).sum() == 2
    # B along a parabola: linear interpolation of B over k steps misses by about (k h)^2 / 8 * curvature
    b = 0.02 * (np.arange(n) - 50.0) ** 2
    swing = make_path(cc, b, np.zeros(n), moves)
    keep = thin_mask(swing, chordal_tolerance_mm=0.005, axis_tolerance_rad=0.01)
    assert 2 < keep.sum() < n
    check_dropped_within(swing, keep, 0.005, 0.01)
    assert thin_mask(swing, chordal_tolerance_mm=0.005, axis_tolerance_rad=1e-9).all()


def test_curve_table_is_reindexed_and_curve_ends_stay():
    tp0 = wavy(200)
    curves = np.array([(0, -1, 1, 100, 0.0, 0), (1, -1, 100, 100, 1.0, 0)], dtype=CURVE_DTYPE)
    tp = Toolpath(**{**tp0.__dict__, "curves": curves})
    out = thin_toolpath(tp, chordal_tolerance_mm=0.02, axis_tolerance_rad=0.05)
    assert out.n_points < tp.n_points
    for old, new in zip(curves, out.curves):
        np.testing.assert_array_equal(out.cc[new["start"]], tp.cc[old["start"]])
        np.testing.assert_array_equal(out.cc[new["start"] + new["count"] - 1], tp.cc[old["start"] + old["count"] - 1])
    assert (out.move != CUT).sum() == (tp.move != CUT).sum()


def test_bad_tolerances_are_refused():
    from tpath.errors import ConfigError, PlanningError

    with pytest.raises(PlanningError, match="axis_tolerance_rad"):
        thin_mask(wavy(10), chordal_tolerance_mm=0.01, axis_tolerance_rad=math.pi)
    with pytest.raises(ConfigError, match="planner.axis_tolerance_rad"):
        Config.from_dict({"planner": {"axis_tolerance_rad": -1.0}})
