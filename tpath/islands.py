"""8-connected islands of equal value (Taichi kernels ``tpath.kernels.islands``).

Labels every island of every value of an image in one pass, numbered as
one ``scipy.ndimage.label`` call per value would number them, value after
value: value 0's islands first, each value's in raster order of their
first pixel.
"""

from __future__ import annotations

import numpy as np

from . import runtime


def islands(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Islands of ``values`` (H, W) int (< 0: background): labels (H, W) int32 (-1 outside) and each island's value (n,) int32."""
    from .kernels import islands as ik

    runtime.ensure_init()
    v = np.ascontiguousarray(values, dtype=np.int32)
    if v.ndim != 2:
        raise ValueError(f"values: expected an (H, W) image, got shape {v.shape}")
    h, w = v.shape
    if v.size == 0:
        return np.full(v.shape, -1, dtype=np.int32), np.zeros(0, dtype=np.int32)
    counts = np.empty(h, dtype=np.int32)
    ik.count_runs(v, counts)
    offsets = np.zeros(h + 1, dtype=np.int32)
    np.cumsum(counts, out=offsets[1:])
    n_runs = int(offsets[-1])
    m = max(n_runs, 1)
    start = np.empty(m, dtype=np.int32)
    end = np.empty(m, dtype=np.int32)
    value = np.empty(m, dtype=np.int32)
    parent = np.empty(m, dtype=np.int32)
    if n_runs:
        ik.emit_runs(v, offsets, start, end, value)
        ik.join_runs(offsets, start[:n_runs], end[:n_runs], value[:n_runs], parent[:n_runs])
    roots = np.flatnonzero(parent[:n_runs] == np.arange(n_runs))  # raster order of first pixels
    order = roots[np.argsort(value[roots], kind="stable")]  # value after value
    rank = np.empty(n_runs if n_runs else 1, dtype=np.int32)
    rank[order] = np.arange(order.size, dtype=np.int32)
    run_label = np.ascontiguousarray(rank[parent[:n_runs]]) if n_runs else rank
    labels = np.empty((h, w), dtype=np.int32)
    ik.paint_runs(offsets, start, end, run_label, labels)
    return labels, value[order].astype(np.int32)
