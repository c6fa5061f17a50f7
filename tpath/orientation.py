"""Tool orientation per CC point (SPEC 2.7, paper Eq. 10-11).

beta is fixed per region; gamma per point minimises the angle between the
surface normal n and T(beta, gamma) (Taichi search, ``tpath.kernels.tilt``).
Where the normal has no horizontal component gamma holds its neighbour's
value (no C-axis spin at the pole). gamma is unwrapped along each curve (C is
continuous) and smoothed by the 5-point moving average of Eq. 11, circular
on closed curves (with the curve's full turns carried across the seam) and
with the end points repeated on open ones.

Curves are given as ``start`` (K,), ``count`` (K,) into the point arrays and
``closed`` (K,) bool; a closed curve does not repeat its first point.
"""

from __future__ import annotations

import numpy as np

from . import runtime

TWO_PI = 2.0 * np.pi


def tilt_search(normal: np.ndarray, beta: np.ndarray, *, pole_tolerance: float = 1e-6):
    """Per-point gamma (rad, (-pi, pi]) minimising angle(n, T); deviation (rad); free (bool).

    normal : (N, 3) unit normals; beta : (N,) rad.
    """
    from .kernels import tilt

    runtime.ensure_init()
    n = np.ascontiguousarray(normal, dtype=np.float64).reshape(-1, 3)
    b = np.ascontiguousarray(np.broadcast_to(beta, (n.shape[0],)), dtype=np.float64)
    gamma = np.empty(n.shape[0])
    dev = np.empty(n.shape[0])
    free = np.empty(n.shape[0], dtype=np.uint8)
    if n.shape[0]:
        tilt.search(n, b, float(pole_tolerance), gamma, dev, free)
    return gamma, dev, free.astype(bool)


def _curve_index(start: np.ndarray, count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each point: its curve and its position in that curve."""
    cid = np.repeat(np.arange(start.shape[0]), count)
    pos = np.arange(cid.shape[0]) - np.repeat(start, count)
    return cid, pos


def hold_free(gamma: np.ndarray, free: np.ndarray, start: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Replace free values by the previous held value on the same curve (the next one at its head).

    Curves with no determined value at all get NaN (filled later along the path).
    """
    g = np.asarray(gamma, dtype=np.float64).copy()
    m = g.shape[0]
    if m == 0:
        return g
    cid, _ = _curve_index(start, count)
    cstart = np.repeat(start, count)
    cend = cstart + np.repeat(count, count) - 1
    idx = np.arange(m)
    fwd = np.where(~free, idx, -1)
    fwd = np.maximum.accumulate(fwd)
    bwd = np.where(~free, idx, m)
    bwd = np.minimum.accumulate(bwd[::-1])[::-1]
    use_fwd = fwd >= cstart
    use_bwd = ~use_fwd & (bwd <= cend)
    out = np.full(m, np.nan)
    out[use_fwd] = g[fwd[use_fwd]]
    out[use_bwd] = g[bwd[use_bwd]]
    return out


def unwrap_curves(gamma: np.ndarray, start: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Unwrap angles along each curve so that no step exceeds pi; curve heads keep their value."""
    g = np.asarray(gamma, dtype=np.float64)
    if g.shape[0] == 0:
        return g.copy()
    d = np.zeros_like(g)
    d[1:] = np.diff(g)
    d = (d + np.pi) % TWO_PI - np.pi
    d[start] = 0.0
    cs = np.cumsum(d)
    return g[np.repeat(start, count)] + cs - np.repeat(cs[start], count)


def smooth_curves(gamma: np.ndarray, start: np.ndarray, count: np.ndarray, closed: np.ndarray, *, half: int = 2) -> np.ndarray:
    """Moving average over 2*half+1 points along each curve (Eq. 11 with half = 2).

    Closed curves wrap around, adding the curve's full turns (the unwrapped
    angle gained over one loop, rounded to a multiple of 2 pi) across the
    seam; open curves repeat their end points.
    """
    g = np.asarray(gamma, dtype=np.float64)
    m = g.shape[0]
    if m == 0:
        return g.copy()
    cid, pos = _curve_index(start, count)
    n = np.repeat(count, count)
    s = np.repeat(start, count)
    is_closed = np.repeat(np.asarray(closed, dtype=bool), count)
    # full turns of each closed curve: predicted value one step past its end
    last = start + count - 1
    step_end = (g[start] - g[last] + np.pi) % TWO_PI - np.pi
    turns = np.round((g[last] + step_end - g[start]) / TWO_PI)
    turns_p = np.repeat(turns, count)
    acc = np.zeros(m)
    for k in range(-half, half + 1):
        q = pos + k
        wrap = np.floor_divide(q, n)  # -1, 0 or +1 for short windows
        qc = np.where(is_closed, q - wrap * n, np.clip(q, 0, n - 1))
        val = g[s + qc]
        acc += np.where(is_closed, val + wrap * turns_p * TWO_PI, val)
    out = acc / (2 * half + 1)
    # a closed curve of fewer than 2*half+1 points: plain average still fine
    return out


def orient_curves(
    normal: np.ndarray,
    beta: np.ndarray,
    start: np.ndarray,
    count: np.ndarray,
    closed: np.ndarray,
    *,
    pole_tolerance: float = 1e-6,
) -> np.ndarray:
    """gamma (rad) per point: search, hold at the pole, unwrap, smooth. NaN where a whole curve is free."""
    gamma, _dev, free = tilt_search(normal, beta, pole_tolerance=pole_tolerance)
    g = hold_free(gamma, free, start, count)
    nan = np.isnan(g)
    g0 = np.where(nan, 0.0, g)
    g0 = unwrap_curves(g0, start, count)
    g0 = smooth_curves(g0, start, count, closed)
    g0[nan] = np.nan
    return g0
