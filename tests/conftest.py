"""Shared fixtures: Taichi on the CPU once per test session, analytic surfaces."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("TPATH_ARCH", "cpu")


@pytest.fixture(scope="session", autouse=True)
def _taichi():
    import tpath.runtime as rt

    return rt.init(os.environ.get("TPATH_ARCH", "cpu"))


def grid_zmap(f, *, xlim=(0.0, 20.0), ylim=(0.0, 20.0), resolution=10.0, mask_fn=None):
    """A ZMap sampled from z = f(x, y) at the pixel centres of a grid over the limits."""
    from tpath.zmap import ZMap

    w = int(round((xlim[1] - xlim[0]) * resolution))
    h = int(round((ylim[1] - ylim[0]) * resolution))
    x = xlim[0] + (np.arange(w) + 0.5) / resolution
    y = ylim[0] + (np.arange(h) + 0.5) / resolution
    X, Y = np.meshgrid(x, y)
    z = f(X, Y).astype(np.float32)
    mask = np.ones((h, w), bool) if mask_fn is None else mask_fn(X, Y)
    z = np.where(mask, z, np.nan).astype(np.float32)
    return ZMap(z=z, mask=mask, origin_mm=(xlim[0], ylim[0]), resolution=resolution), X, Y
