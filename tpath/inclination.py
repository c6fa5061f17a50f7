"""Surface gradient, inclination and mean curvature from a Z-map (SPEC 2.4, paper Eq. 3-4).

All functions take the Z-map and its mask and never mix background pixels
into a derivative (see ``tpath.kernels.stencil``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import runtime
from .arrays import aligned_empty, lanes_fit, mask_u8


@dataclass
class Differentials:
    """Per-pixel differential geometry of a Z-map, NaN outside the mask.

    gx, gy : (H, W) float32, mm/mm, dz/dx along WCS +X and dz/dy along +Y.
    theta : (H, W) float32, rad, inclination atan |grad z|.
    mean_curvature : (H, W) float32, 1/mm, positive where the surface bends up.
    crease : (H, W) bool C0 crease pixels (``tpath.regions.creases``) when asked for, else None.
    """

    gx: np.ndarray
    gy: np.ndarray
    theta: np.ndarray
    mean_curvature: np.ndarray
    crease: np.ndarray | None = None


def _check(z: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    z = np.ascontiguousarray(z, dtype=np.float32)
    m = mask_u8(mask)
    if z.ndim != 2 or m.shape != z.shape:
        raise ValueError(f"z and mask: expected the same (H, W) shape, got {z.shape} and {m.shape}")
    return z, m


def lane_count(z: np.ndarray, mask: np.ndarray) -> int:
    """Pixels per SIMD vector that :func:`differentials` uses for this image on the CPU; 0: one at a time.

    The widest of ``tpath.kernels.stencil.LANES`` (16, 8, 4) that divides
    the width W, where the lane kernels can take the images at all
    (:func:`tpath.arrays.lanes_fit`: the CPU, aligned buffers).
    """
    from .kernels import stencil

    if not lanes_fit(z, mask):
        return 0
    return next((n for n in stencil.LANES if z.shape[1] % n == 0), 0)


def differentials(z: np.ndarray, mask: np.ndarray, *, resolution: float,
                  crease_angle_rad: float | None = None, lanes: int | None = None) -> Differentials:
    """Sobel gradient (mm/mm), inclination (rad) and mean curvature (1/mm) of a Z-map.

    z : (H, W) float32 mm (values outside the mask are ignored);
    mask : (H, W) bool; resolution : px/mm; crease_angle_rad : when given,
    the C0 creases for that angle come too (``Differentials.crease``), from
    the same pass (``tpath.regions.creases`` gives the same image).
    lanes : pixels per SIMD vector for the interior (4, 8 or 16, dividing W;
    0: one pixel at a time; the CPU only); default :func:`lane_count`. Every
    choice gives the same bits for finite heights inside the mask.
    """
    from .kernels import stencil

    runtime.ensure_init()
    z, m = _check(z, mask)
    if crease_angle_rad is not None and not 0.0 < crease_angle_rad < math.pi / 2:
        raise ValueError(f"crease_angle_rad: expected in (0, pi/2), got {crease_angle_rad}")
    if z.size >= 2**31:
        raise ValueError(f"z: {z.shape[0]} x {z.shape[1]} pixels, more than the 2^31 - 1 a pass can index")
    n_lanes = lane_count(z, m) if lanes is None else int(lanes)
    h, w = z.shape
    if n_lanes and (n_lanes not in stencil.LANES or w % n_lanes or not lanes_fit(z, m)):
        raise ValueError(f"lanes: {n_lanes} does not fit a {h} x {w} image at these buffers "
                         f"(expected 0 or one of {stencil.LANES} dividing W, on the CPU; see lane_count)")
    want = crease_angle_rad is not None
    angle = float(crease_angle_rad) if want else 0.5
    res = float(resolution)
    out = [aligned_empty(z.shape, np.float32) for _ in range(4)]
    crease = aligned_empty(z.shape if want else (1, 1), np.uint8)
    border = np.empty(z.size, dtype=np.int32)  # scratch: only the border pixels' entries are written
    n_border = np.zeros(1, dtype=np.int32)
    if n_lanes:
        as4 = lambda a: a.reshape(h, w // 4, 4)  # noqa: E731
        asl = lambda a: a.reshape(h, w // n_lanes, n_lanes)  # noqa: E731
        crease_l = asl(crease) if want else np.zeros((1, 1, n_lanes), dtype=np.uint8)
        with runtime.kernel_settings(lanes=True):
            stencil.derivatives_lanes(n_lanes)(as4(z), as4(m), res, *map(asl, out), angle, crease_l, want,
                                               border, n_border)
    with runtime.kernel_settings():
        stencil.derivatives(z, m, res, *out, angle, crease, want, border, n_border, not n_lanes)
    return Differentials(*out, crease=crease.view(bool) if want else None)


def gradient(z: np.ndarray, mask: np.ndarray, *, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """(gx, gy): dz/dx and dz/dy (mm/mm), (H, W) float32, NaN outside the mask."""
    d = differentials(z, mask, resolution=resolution)
    return d.gx, d.gy


def inclination(z: np.ndarray, mask: np.ndarray, *, resolution: float) -> np.ndarray:
    """theta = atan |grad z| (rad), (H, W) float32, NaN outside the mask."""
    return differentials(z, mask, resolution=resolution).theta


def normals(gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """Unit normals n = (-gx, -gy, 1)/|.| from a gradient: (..., ) arrays -> (..., 3) float64."""
    gx = np.asarray(gx, dtype=np.float64)
    gy = np.asarray(gy, dtype=np.float64)
    n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n
