"""Local gouge avoidance: the drop-cutter kernel and the lifted region path."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import tpath
from conftest import grid_zmap
from tpath.config import Config
from tpath.isoplanar import drop_centre_z
from tpath.gouge import lift_gouges
from tpath.surface import Surface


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


def test_narrow_valley_is_lifted_not_gouged():
    # a V-groove narrower than the ball: a ball tangent on one flank would cut the other
    f = lambda x, y: 3.0 + 0.9 * np.abs(x - 10.0) ** 1.2  # noqa: E731
    s = Surface.from_function(lambda x, y: np.minimum(f(x, y), 8.0), (0, 20), (0, 12), 81)
    r = tpath.plan(s, Config().replace(**{"evaluation.benchmarks": False, "image.resolution_px_per_mm": 5.0}))
    assert r.metrics["n_gouge_lifted"] > 0
    assert r.metrics["max_gouge_mm"] < 0.02  # the residue between lifted points, against mm without lifting
    tp = r.toolpath
    assert np.allclose(tp.center, tp.cc + 2.0 * tp.normal)
