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

from .arrays import mask_u8


def step_mm(radius_mm: float, scallop_mm: float, kappa_per_mm: float = 0.0) -> float:
    """Side step ds (mm, along the surface) that leaves a scallop of h across a convex curvature kappa.

    At least a quarter of the flat step (a bend much tighter than R is an edge).

    The two ball centres lie on the circle of radius rho + R about the centre
    of curvature (rho = 1 / kappa), the scallop's cusp on the circle of
    radius rho + h, a ball's radius from both: with phi the angle between the
    centres, 1 - cos(phi / 2) = h (2R - h) / (2 (rho + R)(rho + h)), and the
    step is rho phi = (4 / kappa) asin(x), x = kappa sqrt(h (2R - h)) /
    (2 sqrt((1 + R kappa)(1 + h kappa))). This form has no cancellation: the
    law of cosines written for cos(phi / 2) rounds it to 1 below kappa of
    about 1e-5 / mm and gave a quarter of the flat step there.
    """
    r, h = float(radius_mm), float(scallop_mm)
    flat = 2.0 * math.sqrt(h * (2.0 * r - h))
    k = float(kappa_per_mm)
    if not k > 0.0:
        return flat
    x = k * math.sqrt(h * (2.0 * r - h)) / (2.0 * math.sqrt((1.0 + r * k) * (1.0 + h * k)))
    step = 4.0 * math.asin(min(1.0, x)) / k
    # a bend far tighter than the ball is an edge the ball rolls over, not a
    # curvature to follow: never go below a quarter of the flat step
    return max(0.25 * flat, min(flat, step))


def _decimation(scale_mm: float, resolution: float) -> int:
    """Block size f of the curvature: the ball's scale needs no more than ~20 px across it.

    (At ~10 px across it the curvature of finely detailed parts comes out low: on the bundled face relief the
    region path's largest scallop went from 0.26 to 0.36 mm.)
    """
    return max(1, int(scale_mm * resolution // 20))


def _block_curvature(gx, gy, m: np.ndarray, f: int, *, resolution: float, scale_mm: float) -> np.ndarray:
    """The curvature of the f x f block means of the gradient: (ceil(H / f), ceil(W / f)) float32."""
    from . import runtime
    from .kernels import blocks

    runtime.ensure_init()
    h0, w0 = m.shape
    hs, ws = -(-h0 // f), -(-w0 // f)
    gxs = np.empty((hs, ws), dtype=np.float32)
    gys = np.empty((hs, ws), dtype=np.float32)
    on = np.empty((hs, ws), dtype=np.uint8)
    blocks.block_means(np.ascontiguousarray(gx, dtype=np.float32), np.ascontiguousarray(gy, dtype=np.float32),
                       mask_u8(m), f, gxs, gys, on)
    return convex_curvature(gxs, gys, on.view(bool), resolution=resolution / f, scale_mm=scale_mm)


def convex_curvature(
    gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, *, resolution: float, scale_mm: float
) -> np.ndarray:
    """Largest convex normal curvature (1/mm, >= 0) at the ball's scale, (H, W) float32, 0 outside.

    gx, gy : (H, W) float32 gradients (NaN outside the mask); the gradient is
    averaged over a window of ``scale_mm`` and differenced over the same
    distance; the Hessian's most negative eigenvalue, divided by
    sqrt(1 + |grad z|^2), is the convex curvature (conservative on slopes).
    Images finer than 20 px across the scale are averaged over f x f blocks
    first (``tpath.kernels.blocks``) and each block's curvature given back to its pixels.
    Taichi kernel ``tpath.kernels.boxfilter.convex_curvature``; numpy twin in
    ``tpath._reference``.
    """
    m = np.asarray(mask, dtype=bool)
    f = _decimation(scale_mm, resolution)
    if f > 1:
        from .kernels import blocks

        small = _block_curvature(gx, gy, m, f, resolution=resolution, scale_mm=scale_mm)
        out = np.empty(m.shape, dtype=np.float32)
        blocks.spread_blocks(small, mask_u8(m), f, out)
        return out
    return _full_size(gx, gy, m, resolution=resolution, scale_mm=scale_mm)


_DUMMY_I32 = np.zeros((1, 1), dtype=np.int32)
_DUMMY_U8 = np.zeros((1, 1), dtype=np.uint8)
_DUMMY_F64 = np.zeros((1, 1), dtype=np.float64)


def _full_size(gx, gy, m: np.ndarray, *, resolution: float, scale_mm: float, labels=None, exclude=None,
               n: int = 0) -> np.ndarray:
    """The full-size curvature image (H, W) float32, or with ``labels``, each label's maximum over its
    pixels not in ``exclude`` ((n,) float64, -inf for none) without the image (Taichi
    ``kernels.boxfilter.convex_curvature``)."""
    from . import runtime
    from .kernels import boxfilter
    from .label_stats import N_BANDS

    runtime.ensure_init()
    w = max(1, int(round(scale_mm * resolution)))
    half = w // 2
    d = max(1, half)
    h0, w0 = m.shape
    wp = -(-3 * w0 // boxfilter.STRIP) * boxfilter.STRIP
    a = np.empty((h0, wp), dtype=np.float32)
    b = np.empty((h0, wp), dtype=np.float32)
    reduce = labels is not None
    if reduce:
        out = np.zeros((1, 1), dtype=np.float32)
        lab = np.ascontiguousarray(labels, dtype=np.int32)
        ex = mask_u8(exclude) if exclude is not None else np.zeros(lab.shape, np.uint8)
        hi = np.full((max(1, min(N_BANDS, h0)), max(1, int(n))), -np.inf)
    else:
        out = np.empty((h0, w0), dtype=np.float32)
        lab, ex, hi = _DUMMY_I32, _DUMMY_U8, _DUMMY_F64
    boxfilter.convex_curvature(
        np.ascontiguousarray(gx, dtype=np.float32),
        np.ascontiguousarray(gy, dtype=np.float32),
        mask_u8(m),
        half,
        d,
        2.0 * d / resolution,
        0.5 * (2 * half + 1) ** 2,
        a,
        boxfilter.strips(a),
        b,
        out,
        runtime.loop_rep(),
        lab,
        ex,
        hi,
        reduce,
    )
    return hi.max(axis=0)[: int(n)] if reduce else out


def region_curvature(
    labels: np.ndarray, gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, n_regions: int, *, resolution: float,
    scale_mm: float, exclude: np.ndarray | None = None,
) -> np.ndarray:
    """Per region (n_regions,): the largest :func:`convex_curvature` over its pixels (1/mm, >= 0; 0 for none).

    ``exclude`` : (H, W) bool, pixels left out. No full-size curvature image
    is made: at full size each region's maximum is taken in the curvature's
    last pass, and on blocks it is read from the block image
    (``kernels.blocks.label_block_max``).
    """
    m = np.asarray(mask, dtype=bool)
    n = int(n_regions)
    if n == 0:
        return np.zeros(0)
    f = _decimation(scale_mm, resolution)
    if f == 1:  # each region's maximum in the curvature's last pass, without the image
        return np.maximum(_full_size(gx, gy, m, resolution=resolution, scale_mm=scale_mm, labels=labels,
                                     exclude=exclude, n=n), 0.0)
    from . import runtime
    from .kernels import blocks
    from .label_stats import N_BANDS

    small = _block_curvature(gx, gy, m, f, resolution=resolution, scale_mm=scale_mm)
    lab = np.ascontiguousarray(labels, dtype=np.int32)
    ex = mask_u8(exclude) if exclude is not None else np.zeros(lab.shape, np.uint8)
    hi = np.full((max(1, min(N_BANDS, lab.shape[0])), n), -np.inf)
    blocks.label_block_max(lab, small, f, mask_u8(m), ex, hi, runtime.loop_rep())
    return np.maximum(hi.max(axis=0), 0.0)


def steps_for(kmax: np.ndarray, *, radius_mm: float, scallop_mm: float) -> np.ndarray:
    """The side step ds (mm) for each curvature of ``kmax`` (1/mm), :func:`step_mm`."""
    return np.array([step_mm(radius_mm, scallop_mm, k) for k in np.asarray(kmax, dtype=np.float64)])
