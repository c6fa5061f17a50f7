"""B-C table-tilting kinematics (SPEC 1)."""

from __future__ import annotations

import numpy as np

from tpath.config import MachineConfig
from tpath.machine import inverse_kinematics, limit_violations, machine_axes, table_rotation, tool_axis


def test_ik_roundtrip_and_ranges():
    rng = np.random.default_rng(1)
    b = rng.uniform(0.01, np.pi - 0.01, 200)
    c = rng.uniform(-np.pi + 0.01, np.pi - 0.01, 200)
    t = tool_axis(b, c)
    b2, c2 = inverse_kinematics(t)
    assert np.allclose(b, b2) and np.allclose(c, c2)


def test_table_rotation_maps_axis_to_plus_z():
    rng = np.random.default_rng(2)
    b = rng.uniform(0, np.pi, 100)
    c = rng.uniform(-np.pi, np.pi, 100)
    m = table_rotation(b, c)
    z = np.einsum("nij,nj->ni", m, tool_axis(b, c))
    assert np.allclose(z, [0, 0, 1])
    assert np.allclose(np.einsum("nij,nkj->nik", m, m), np.eye(3))  # rotations


def test_machine_axes_about_pivot():
    mc = MachineConfig(pivot_mm=(1.0, 2.0, 3.0))
    tip = np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 13.0]])
    out = machine_axes(tip, np.array([0.5, 0.5]), np.array([0.0, 0.0]), mc)
    assert np.allclose(out[0, :3], [1, 2, 3])  # the pivot stays put
    # +Z offset of 10 rotated about Y by -0.5 rad
    assert np.allclose(out[1, :3], [1 + 10 * np.sin(-0.5), 2, 3 + 10 * np.cos(0.5)])
    assert np.allclose(out[:, 3], np.degrees(0.5))


def test_c_is_unwrapped_and_limits_reported():
    c = np.array([3.0, -3.0, 3.0])
    out = machine_axes(np.zeros((3, 3)), np.full(3, 0.2), c, MachineConfig())
    assert np.all(np.abs(np.diff(out[:, 4])) < 180)
    v = limit_violations(np.array([[0, 0, 0, 130.0, 0.0]]), MachineConfig())
    assert v and "B axis" in v[0]


def test_machine_axes_equal_the_table_rotation_matrices():
    rng = np.random.default_rng(3)
    n = 500
    b, c = rng.uniform(0, 2.0, n), np.cumsum(rng.normal(0, 1.0, n))
    tip = rng.normal(0, 50.0, (n, 3))
    mc = MachineConfig(pivot_mm=(5.0, -7.0, 30.0))
    out = machine_axes(tip, b, c, mc)
    cu = np.unwrap(c)
    want = np.einsum("nij,nj->ni", table_rotation(b, cu), tip - mc.pivot_mm) + mc.pivot_mm
    np.testing.assert_allclose(out[:, :3], want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out[:, 4], np.degrees(cu), rtol=0, atol=0)
