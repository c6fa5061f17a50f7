"""Units: a part far smaller than the tool fails with a hint; a stated or configured unit scales it to mm."""

from __future__ import annotations

import numpy as np
import pytest

from tpath.config import Config
from tpath.errors import ConfigError, PlanningError
from tpath.pipeline import plan
from tpath.surface import Surface


def _dome(size):
    return Surface.from_function(lambda x, y: 0.05 * size - 0.5 * ((x - size / 2) ** 2 + (y - size / 2) ** 2) / size,
                                 (0, size), (0, size), 25, name="dome")


def test_a_part_under_two_tool_radii_fails_with_a_units_hint():
    with pytest.raises(PlanningError, match=r"only 0\.02 mm across.*metres or inches.*units_scale"):
        plan(_dome(0.02), Config())


def test_units_scale_plans_the_part_at_its_stated_size():
    cfg = Config.from_dict({"image": {"units_scale": 1000.0}, "evaluation": {"benchmarks": False, "verify": False}})
    r = plan(_dome(0.02), cfg)  # 0.02 m = 20 mm
    assert r.status == "ok"
    b = r.mesh_info["bounds_mm"]
    np.testing.assert_allclose(b[1, :2] - b[0, :2], [20.0, 20.0], rtol=1e-12)
    assert any("scaled by 1000" in w for w in r.warnings)


def test_a_unit_the_file_states_scales_it():
    s = _dome(0.8)
    s.meta["units"] = "inch"
    r = plan(s, Config.from_dict({"evaluation": {"benchmarks": False, "verify": False}}))
    b = r.mesh_info["bounds_mm"]
    np.testing.assert_allclose(b[1, :2] - b[0, :2], [0.8 * 25.4] * 2, rtol=1e-12)
    s.meta["units"] = "furlong"
    with pytest.raises(PlanningError, match="furlong.*units_scale"):
        plan(s, Config())


def test_units_scale_must_be_positive():
    with pytest.raises(ConfigError, match="units_scale"):
        Config.from_dict({"image": {"units_scale": 0.0}})
