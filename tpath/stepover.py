"""Side step for a scallop height on curved surfaces.

On a plane, two ball-end passes of radius R a step ds apart leave a cusp of
height h = R - sqrt(R^2 - ds^2/4), so ds = 2 sqrt(h (2R - h)). Across a
convex surface of normal curvature kappa (radius rho = 1/kappa) the same
step leaves more (about h (1 + R/rho)), across a concave one less. For the
convex case the exact circle geometry gives the angular step phi between the
contact points, with centres at rho + R from the centre of curvature and the
cusp at rho + h:

    cos(phi/2) = ((rho + R)^2 + (rho + h)^2 - R^2) / (2 (rho + R)(rho + h))

and the step along the surface ds = rho phi. tpath takes, per region, the
largest convex curvature the ball sees (curvature of the Z-map smoothed over
the ball's footprint, so that the facet edges of a mesh do not count as
sharp bends) and uses this step, so the scallop stays within h.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage


def step_mm(radius_mm: float, scallop_mm: float, kappa_per_mm: float = 0.0) -> float:
    """Side step ds (mm, along the surface) that leaves a scallop of h across a convex curvature kappa.

    At least a quarter of the flat step (a bend much tighter than R is an edge).
    """
    r, h = float(radius_mm), float(scallop_mm)
    flat = 2.0 * math.sqrt(h * (2.0 * r - h))
    k = float(kappa_per_mm)
    if not k > 1e-9:
        return flat
    rho = 1.0 / k
    c = ((rho + r) ** 2 + (rho + h) ** 2 - r * r) / (2.0 * (rho + r) * (rho + h))
    phi = 2.0 * math.acos(min(1.0, max(-1.0, c)))
    # a bend far tighter than the ball is an edge the ball rolls over, not a
    # curvature to follow: never go below a quarter of the flat step
    return max(0.25 * flat, min(flat, rho * phi))


def convex_curvature(
    gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, *, resolution: float, scale_mm: float
) -> np.ndarray:
    """Largest convex normal curvature (1/mm, >= 0) at the ball's scale, (H, W) float32, 0 outside.

    gx, gy : (H, W) float32 gradients (NaN outside the mask); the gradient is
    averaged over a window of ``scale_mm`` and differenced over the same
    distance; the Hessian's most negative eigenvalue, divided by
    sqrt(1 + |grad z|^2), is the convex curvature (conservative on slopes).
    Images finer than 20 px across the scale are block-averaged down first.
    """
    m = np.asarray(mask, dtype=bool)
    # the ball's scale needs no more than ~20 px across it: decimate finer images
    f = max(1, int(scale_mm * resolution // 20))
    if f > 1:
        h0, w0 = m.shape
        hp, wp = -(-h0 // f) * f, -(-w0 // f) * f

        def pool(a):
            p_ = np.zeros((hp, wp), dtype=np.float64)
            p_[:h0, :w0] = np.where(m, a, 0.0)
            return p_.reshape(hp // f, f, wp // f, f).sum(axis=(1, 3))

        mp = np.zeros((hp, wp), dtype=np.float64)
        mp[:h0, :w0] = m
        cnt = mp.reshape(hp // f, f, wp // f, f).sum(axis=(1, 3))
        with np.errstate(invalid="ignore", divide="ignore"):
            gxs = (pool(gx) / cnt).astype(np.float32)
            gys = (pool(gy) / cnt).astype(np.float32)
        small = convex_curvature(gxs, gys, cnt >= 0.5 * f * f, resolution=resolution / f, scale_mm=scale_mm)
        return np.where(m, np.repeat(np.repeat(small, f, axis=0), f, axis=1)[:h0, :w0], 0.0).astype(np.float32)
    w = max(1, int(round(scale_mm * resolution)))
    size = 2 * (w // 2) + 1
    wt = ndimage.uniform_filter(m.astype(np.float32), size=size, mode="constant")
    sx = ndimage.uniform_filter(np.where(m, gx, 0).astype(np.float32), size=size, mode="constant")
    sy = ndimage.uniform_filter(np.where(m, gy, 0).astype(np.float32), size=size, mode="constant")
    ok = wt > 0.5
    with np.errstate(invalid="ignore", divide="ignore"):
        sx = np.where(ok, sx / wt, np.nan)
        sy = np.where(ok, sy / wt, np.nan)
    d = max(1, w // 2)
    span = 2.0 * d / resolution

    def diff(a, axis):
        out = np.full(a.shape, np.nan, dtype=np.float32)
        if a.shape[axis] > 2 * d:
            sl_p = [slice(None)] * 2
            sl_m = [slice(None)] * 2
            sl_c = [slice(None)] * 2
            sl_p[axis] = slice(2 * d, None)
            sl_m[axis] = slice(0, -2 * d)
            sl_c[axis] = slice(d, -d)
            out[tuple(sl_c)] = (a[tuple(sl_p)] - a[tuple(sl_m)]) / span
        return out

    zxx = diff(sx, 1)
    zyy = diff(sy, 0)
    zxy = 0.5 * (diff(sx, 0) + diff(sy, 1))
    lam_min = 0.5 * (zxx + zyy) - np.sqrt(0.25 * (zxx - zyy) ** 2 + zxy**2)
    k = -lam_min / np.sqrt(1.0 + sx**2 + sy**2)
    k = np.where(m & np.isfinite(k), np.maximum(k, 0.0), 0.0)
    return k.astype(np.float32)


def region_steps(
    labels: np.ndarray, kappa: np.ndarray, n_regions: int, *, radius_mm: float, scallop_mm: float, exclude: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per region: the largest convex curvature (1/mm) and the step ds (mm) for it."""
    sel = labels >= 0
    if exclude is not None:
        sel &= ~exclude
    kmax = np.zeros(n_regions)
    if sel.any() and n_regions:
        np.maximum.at(kmax, labels[sel], kappa[sel].astype(np.float64))
    steps = np.array([step_mm(radius_mm, scallop_mm, k) for k in kmax])  # one per region
    return kmax, steps
