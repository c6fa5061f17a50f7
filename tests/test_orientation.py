"""Tool axes: Taichi tilt search vs closed form, pole hold, unwrap, Eq. 11 smoothing."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tpath._reference import tilt_reference
from tpath.orientation import hold_free, orient_curves, smooth_curves, tilt_search, unwrap_curves


@settings(deadline=None, max_examples=20)
@given(st.integers(0, 10_000))
def test_search_equals_closed_form(seed):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(500, 3))
    n[:, 2] = np.abs(n[:, 2]) + 0.05
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    b = rng.uniform(0.01, 1.5, 500)
    g, dev, free = tilt_search(n, b)
    gr, devr = tilt_reference(n, b)
    assert not free.any()
    assert np.max(np.abs((g - gr + np.pi) % (2 * np.pi) - np.pi)) < 1e-12  # N_NEWTON steps converge to float64
    assert np.max(np.abs(dev - devr)) < 1e-6


def test_pole_is_free_and_held():
    n = np.array([[0.3, 0.0, 0.954], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.3, 0.954]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    g, dev, free = tilt_search(n, np.full(4, 0.3))
    assert list(free) == [False, True, True, False]
    held = hold_free(g, free, np.array([0]), np.array([4]))
    assert np.allclose(held, [0.0, 0.0, 0.0, np.pi / 2])
    # a curve that starts at the pole takes its first determined value
    held = hold_free(g[1:], free[1:], np.array([0]), np.array([3]))
    assert np.allclose(held, [np.pi / 2] * 3)


def test_unwrap_and_circular_smoothing_keep_full_turns():
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    wrapped = np.angle(np.exp(1j * t))
    u = unwrap_curves(wrapped, np.array([0]), np.array([40]))
    assert np.allclose(u, t)
    s = smooth_curves(u, np.array([0]), np.array([40]), np.array([True]))
    # a linear ramp is its own moving average, also across the seam of a closed curve
    assert np.allclose(s, t, atol=1e-12)


def test_smoothing_is_eq11_on_open_curves():
    g = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    s = smooth_curves(g, np.array([0]), np.array([7]), np.array([False]))
    assert np.isclose(s[2], 0.2) and np.isclose(s[0], 0.2) and np.isclose(s[4], 0.2) and s[5] == 0


def test_orient_curves_on_a_cone_follows_the_normal_azimuth():
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    n = np.stack([0.5 * np.cos(t), 0.5 * np.sin(t), np.full(60, np.sqrt(0.75))], 1)
    g = orient_curves(n, np.full(60, 0.5), np.array([0]), np.array([60]), np.array([True]))
    assert np.max(np.abs(g - t)) < 1e-9
