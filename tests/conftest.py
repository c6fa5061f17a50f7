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


_RUN_DEPENDENT = {"host", "command", "started_utc", "finished_utc", "elapsed_s", "stage_seconds_json", "arch"}


def assert_same_part(p1, p2) -> None:
    """Two part files hold every dataset and attribute equal, except the provenance of the run itself."""
    import h5py

    with h5py.File(p1, "r") as f1, h5py.File(p2, "r") as f2:
        names1, names2 = [], []
        f1.visit(names1.append)
        f2.visit(names2.append)
        assert names1 == names2
        for obj in [""] + names1:
            o1, o2 = (f1[obj], f2[obj]) if obj else (f1, f2)
            skip = _RUN_DEPENDENT if obj == "provenance" else set()
            assert set(o1.attrs) - skip == set(o2.attrs) - skip
            for k in set(o1.attrs) - skip:
                np.testing.assert_array_equal(o1.attrs[k], o2.attrs[k], err_msg=f"{p1}:{obj}@{k}")
            if isinstance(o1, h5py.Dataset):
                a, b = o1[()], o2[()]
                if a.dtype.names:
                    assert a.tobytes() == b.tobytes(), f"{p1}:{obj}"
                else:
                    np.testing.assert_array_equal(a, b, err_msg=f"{p1}:{obj}")
