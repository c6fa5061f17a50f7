"""Per-label pixel statistics of an image (Taichi kernel ``tpath.kernels.labels``).

One pass over the label image instead of ``np.bincount`` plus
``np.minimum.at`` / ``np.maximum.at`` on boolean-indexed copies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import runtime
from .arrays import aligned_empty, lanes_fit, mask_u8

N_BANDS = 32  # row bands with their own partial results (see kernels/labels.py)


@dataclass
class LabelStats:
    """Per label (n,): pixel count (int64), sum, min and max (float64; +inf/-inf for an empty label)."""

    count: np.ndarray
    total: np.ndarray
    min: np.ndarray
    max: np.ndarray

    @property
    def mean(self) -> np.ndarray:
        """Mean per label (NaN for an empty label)."""
        return np.divide(self.total, self.count, out=np.full(self.count.shape, np.nan), where=self.count > 0)


def label_stats(labels: np.ndarray, values: np.ndarray, n: int, *, exclude: np.ndarray | None = None) -> LabelStats:
    """Count, sum, min and max of ``values`` over the pixels of each label 0..n-1.

    labels : (H, W) int32 (< 0: no label; >= n: ignored); values : (H, W)
    float32 (finite where labelled); exclude : (H, W) bool, optional: pixels
    left out.
    """
    from .kernels import labels as lk

    runtime.ensure_init()
    n = int(n)
    lab = np.ascontiguousarray(labels, dtype=np.int32)
    val = np.ascontiguousarray(values, dtype=np.float32)
    if lab.shape != val.shape or lab.ndim != 2:
        raise ValueError(f"labels and values: expected the same (H, W) shape, got {lab.shape} and {val.shape}")
    ex = mask_u8(exclude) if exclude is not None else np.zeros(lab.shape, np.uint8)
    bands = max(1, min(N_BANDS, lab.shape[0]))
    m = max(n, 1)
    count = np.zeros((bands, m), dtype=np.int64)
    total = np.zeros((bands, m), dtype=np.float64)
    lo = np.full((bands, m), np.inf)
    hi = np.full((bands, m), -np.inf)
    if n and lab.size:
        lk.label_stats(lab, val, ex, count, total, lo, hi, runtime.loop_rep())
    return LabelStats(count.sum(axis=0)[:n], total.sum(axis=0)[:n], lo.min(axis=0)[:n], hi.max(axis=0)[:n])


def bin_values(values: np.ndarray, mask: np.ndarray, *, lo: float, width: float, k: int) -> np.ndarray:
    """(H, W) int32: min(floor((v - lo)/width), k - 1) inside the mask (values >= lo), -1 outside."""
    from .kernels import labels as lk

    runtime.ensure_init()
    val = np.ascontiguousarray(values, dtype=np.float32)
    m = mask_u8(mask)
    if val.ndim != 2 or m.shape != val.shape:
        raise ValueError(f"values and mask: expected the same (H, W) shape, got {val.shape} and {m.shape}")
    out = aligned_empty(val.shape, np.int32)
    h, w = val.shape
    if lanes_fit(val, m, out):
        q = lambda a: a.reshape(h, w // 4, 4)  # noqa: E731
        with runtime.kernel_settings(lanes=True):
            lk.bin_values_lanes()(q(val), q(m), float(lo), float(width), int(k), q(out))
    else:
        lk.bin_values(val, m, float(lo), float(width), int(k), out)
    return out

