"""Iso-scallop spacing field: the eikonal equation on the surface (``planner.spacing = "iso-scallop"``).

For every region a field u with u = 0 on the region's boundary pixels and

    |grad_S u| = 1 / w(x),

grad_S the surface gradient of the height field (metric G = I + grad z grad z^T
of the Z-map gradient) and w(x) the local scallop-limited side step
(``tpath.stepover.step_mm`` of the local convex curvature at the ball's
scale, mm). u counts side steps along the surface: the CC curves are its
level sets u = i + 0.45 (``tpath.curves.ISO_SCALLOP_FIRST_LEVEL``: a little
inside Eq. 9's half step, so that neighbouring regions' first curves stand
0.9 w apart across their boundary), each pass a local step w from the next, so the
scallop is h everywhere instead of only where the region is steepest.

How it is solved (Taichi kernels ``tpath.kernels.eikonal``):

1. near the boundary (u below about 1, where the first curve lies) u is
   the 3D chord from the pixel to its nearest boundary pixel over w, exact
   on planes and within (chord/rho)^2 of the geodesic on a curve of radius
   rho;
2. elsewhere, the Gauss-Seidel fast-sweeping solution (8-neighbour stencil,
   anisotropic triangle updates; with locking: a pixel is evaluated again only
   when a neighbour changed since, the same bits in about half the time) on a grid of f x f blocks (about five
   blocks per flat step), its values fixed to step 1 in the boundary band,
   interpolated bilinearly to the pixels, and blended linearly with step 1
   over one step's width beyond the band.

The field is given in px as ``u * s`` with s the flat step in px (the
largest the local step can be), so the curve, coverage and linking code
of the paper's distance field (levels (i + 1/2) s) works on it with only the first level moved.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from . import runtime
from .arrays import mask_u8

log = logging.getLogger(__name__)

#: blocks of the coarse solve per flat step
BLOCKS_PER_STEP = 5.0
#: the levels are spaced STEP_MARGIN w apart: the field's discretisation moves a level by up to about 2 % of
#: a step (the 99th percentile on a tilted plane), and the gaps it leaves above h would each cost a
#: supplementary pass of the closed loop; with 0.97 the region path of every bundled part came out shorter
#: (by 3-8 %) than with 1.0 and than with 0.94, all within h where they were before
STEP_MARGIN = 0.97
#: sweep cycles at most, and the change (in steps) below which a region counts as converged
MAX_CYCLES = 40
TOLERANCE = 1e-5


@dataclass
class ScallopField:
    """field : (H, W) float32 px, u * step_px on region pixels, -1 outside; step_px : flat step s (px);
    block : the coarse solve's block f (px); cycles : (n_regions,) int32 sweep cycles taken."""

    field: np.ndarray
    step_px: float
    block: int
    cycles: np.ndarray


def local_steps(kappa: np.ndarray, *, radius_mm: float, scallop_mm: float) -> np.ndarray:
    """Vectorised :func:`tpath.stepover.step_mm`: the side step (mm) for each convex curvature (1/mm), float32."""
    r, h = float(radius_mm), float(scallop_mm)
    flat = 2.0 * math.sqrt(h * (2.0 * r - h))
    k = np.asarray(kappa, dtype=np.float64)
    out = np.full(k.shape, flat)
    on = k > 0.0
    kk = k[on]
    x = kk * math.sqrt(h * (2.0 * r - h)) / (2.0 * np.sqrt((1.0 + r * kk) * (1.0 + h * kk)))
    out[on] = np.maximum(0.25 * flat, np.minimum(flat, 4.0 * np.arcsin(np.minimum(1.0, x)) / kk))
    return out.astype(np.float32)


def region_boxes(labels: np.ndarray, n: int) -> np.ndarray:
    """(n, 4) int32 bounding boxes (r0, r1, c0, c1), end-exclusive, of labels 0..n-1 (empty: 0, 0, 0, 0)."""
    from .label_stats import label_stats

    h, w = labels.shape
    rows = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w))
    cols = np.broadcast_to(np.arange(w, dtype=np.float32)[None, :], (h, w))
    sr = label_stats(labels, rows, n)
    sc = label_stats(labels, cols, n)
    box = np.zeros((n, 4), dtype=np.int32)
    has = sr.count > 0
    box[has, 0] = sr.min[has]
    box[has, 1] = sr.max[has] + 1
    box[has, 2] = sc.min[has]
    box[has, 3] = sc.max[has] + 1
    return box


def solve(labels: np.ndarray, seed: np.ndarray, u0: np.ndarray, gx: np.ndarray, gy: np.ndarray, slowness: np.ndarray,
          n_regions: int, *, max_cycles: int = MAX_CYCLES, tol: float = TOLERANCE,
          locked: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Fast sweeping of |grad_S u| = slowness on every region (``kernels.eikonal.sweep_regions_locked``,
    which skips the pixels none of whose neighbours changed since they were last evaluated, or
    ``sweep_regions`` without that when not ``locked``: the same bits).

    labels : (H, W) int32 (-1 outside); seed : (H, W) bool, pixels whose value u0 is kept; u0 : (H, W)
    float32; gx, gy : (H, W) float32 Z-map gradient (mm/mm; finite on region pixels); slowness :
    (H, W) float32, u per px of surface length. Returns (u (H, W) float32: the solution on region pixels,
    inf where no seed reaches, u0 elsewhere; cycles (n_regions,) int32).
    """
    from .kernels import eikonal as ke

    runtime.ensure_init()
    lab = np.ascontiguousarray(labels, dtype=np.int32)
    u = np.array(u0, dtype=np.float32, order="C")
    cycles = np.zeros(max(1, int(n_regions)), dtype=np.int32)
    if n_regions:
        f32 = lambda a: np.ascontiguousarray(np.nan_to_num(a, nan=0.0), dtype=np.float32)  # noqa: E731
        args = (lab, mask_u8(seed), f32(gx), f32(gy), f32(slowness), region_boxes(lab, n_regions),
                int(max_cycles), float(tol), u, cycles)
        if locked:
            ke.sweep_regions_locked(*args, np.empty(lab.shape + (2,), dtype=np.int32))
        else:
            ke.sweep_regions(*args)
    return u, cycles[: int(n_regions)]


def scallop_field(
    z: np.ndarray,
    gx: np.ndarray,
    gy: np.ndarray,
    labels: np.ndarray,
    n_regions: int,
    kappa: np.ndarray,
    *,
    resolution: float,
    radius_mm: float,
    scallop_mm: float,
) -> ScallopField:
    """The iso-scallop field of every region (see the module docstring).

    z, gx, gy : (H, W) float32 Z-map (mm) and its gradient (mm/mm); labels : (H, W) int32 region ids
    (-1 outside); kappa : (H, W) float32 local convex curvature (1/mm, 0 where it is not to count);
    resolution : px/mm.
    """
    from .distance import boundary_pixels, nearest_seed
    from .kernels import eikonal as ke

    runtime.ensure_init()
    res = float(resolution)
    lab = np.ascontiguousarray(labels, dtype=np.int32)
    h, w = lab.shape
    inside = lab >= 0
    step = local_steps(np.where(inside, np.nan_to_num(kappa, nan=0.0), 0.0), radius_mm=radius_mm, scallop_mm=scallop_mm)
    step *= np.float32(STEP_MARGIN)
    flat_mm = float(local_steps(np.zeros(1), radius_mm=radius_mm, scallop_mm=scallop_mm)[0])
    s_px = flat_mm * res
    z32 = np.ascontiguousarray(np.nan_to_num(z, nan=0.0), dtype=np.float32)
    seeds = boundary_pixels(lab)
    dist, near = nearest_seed(seeds)
    chord = np.empty((h, w), dtype=np.float32)
    ke.chord_field(lab, z32, step, np.ascontiguousarray(near, dtype=np.int32), res, chord)

    f = max(1, int(s_px // BLOCKS_PER_STEP))
    half = f // 2
    ri = np.minimum(np.arange(0, h, f) + half, h - 1)
    ci = np.minimum(np.arange(0, w, f) + half, w - 1)
    cl = np.ascontiguousarray(lab[np.ix_(ri, ci)])
    band = s_px  # the chord field out to about one step
    fixed = (cl >= 0) & (dist[np.ix_(ri, ci)] <= band + f)
    u0 = np.where(fixed, chord[np.ix_(ri, ci)], np.float32(np.inf)).astype(np.float32)
    slow = (f / (res * step[np.ix_(ri, ci)])).astype(np.float32)
    uc, cycles = solve(cl, fixed, u0, gx[np.ix_(ri, ci)], gy[np.ix_(ri, ci)], slow, n_regions)

    out = np.empty((h, w), dtype=np.float32)
    ke.compose(lab, chord, np.ascontiguousarray(dist, dtype=np.float32), uc, cl, f, band, s_px, out)
    bad = inside & ~np.isfinite(out)
    if bad.any():  # pixels no seed reaches at all: never happens for a region with a boundary
        out[bad] = 0.0
    np.multiply(out, np.float32(s_px), out=out, where=inside)
    log.debug("scallop field: block %d px, %s sweep cycles", f, np.bincount(cycles) if cycles.size else "no")
    return ScallopField(field=out, step_px=s_px, block=f, cycles=cycles)
