"""What a ball can reach: the opening of the Z-map by the ball from above.

A ball of radius R centred above a pixel centre q can come down to

    c(q) = max over mask pixels p with d(p, q) <= R of z(p) + sqrt(R^2 - d^2)

(the drop-cutter height, a grey-scale dilation of the Z-map by the ball), and
the lowest surface that balls at all those positions leave is their lower
envelope, the erosion of c by the same ball:

    reach(p) = min over q with d(p, q) <= R of c(q) - sqrt(R^2 - d^2).

``reach >= z`` on the mask; it equals z wherever the ball touches the surface
(a plane, a convex surface, a concave bend wider than the ball) and stands
above it in valleys, slots and corners narrower than the ball: that material,
``residual = reach - z``, is out of the tool's reach, whatever the path.
Both passes are ``tpath.kernels.reach.dilate_ball`` (the erosion as
``-dilate(-c)``), on the Z-map padded by the ball's radius so that balls
centred off the image count too. Off the mask nothing stands: the ball may go
down past the mask's edge.

On the pixel grid a pixel that no grid ball touches keeps a gap to the ball
touching its neighbour, at most about d^2 / (2R) for a neighbour d = sqrt(2) / res
away (the grid's own scallop): residual counts only above
``residual_tolerance_mm`` = 1 / (res^2 R).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from . import runtime
from .arrays import mask_u8
from .errors import ConfigError

log = logging.getLogger(__name__)

BLOCK = 8  # pixels per side of the dilation's pruning blocks
FILL = -3.0e38  # height of pixels that hold nothing
_ALL = np.ones((1, 1), dtype=np.uint8)  # the dilation's need flags when it computes every pixel


@dataclass
class Reach:
    """The reachable surface of a Z-map and what it leaves.

    surface : (H, W) float32 mm, the opening of the Z-map by the ball, NaN off the mask.
    residual : (H, W) float32 mm, surface - z (>= 0) on the mask, NaN off it.
    residual_area_mm2 : area of mask pixels whose residual exceeds ``tolerance_mm``.
    max_residual_mm : the largest residual (0 when none exceeds the tolerance).
    tolerance_mm : the grid's own gap, 1 / (res^2 R), below which a residual does not count.
    """

    surface: np.ndarray
    residual: np.ndarray
    residual_area_mm2: float
    max_residual_mm: float
    tolerance_mm: float


def dilate_ball(z: np.ndarray, *, radius_mm: float, resolution: float, need: np.ndarray | None = None) -> np.ndarray:
    """Grey-scale dilation of a height image by the ball (Taichi kernel ``kernels.reach.dilate_ball``).

    z : (H, W) float mm, heights below -1e30 (or NaN) hold nothing; returns (H, W)
    float64 mm, max over pixels within R of z + sqrt(R^2 - d^2), -3e38 where none is.
    need : (H, W) bool, the pixels to compute (the others get -3e38); None: all.
    """
    from .kernels import reach as kreach

    if not radius_mm > 0:
        raise ConfigError(f"tool.radius_mm: expected > 0, got {radius_mm!r}")
    runtime.ensure_init()
    z64 = np.asarray(z, dtype=np.float64)
    z64 = np.ascontiguousarray(np.where(np.isfinite(z64) & (z64 > -1.0e30), z64, FILL))
    h, w = z64.shape
    out = np.empty((h, w), dtype=np.float64)
    if h and w:
        bmax = np.empty((-(-h // BLOCK), -(-w // BLOCK)), dtype=np.float64)
        kreach.block_max(z64, BLOCK, bmax)
        masked = need is not None
        flags = mask_u8(need) if masked else _ALL
        kreach.dilate_ball(z64, bmax, BLOCK, float(radius_mm) * float(resolution), float(resolution), out, flags,
                           masked)
        out[out < -1.0e30] = FILL  # the kernel's own fill literal rounds through float32
    return out


def touched(zm, gradient_xy: tuple[np.ndarray, np.ndarray], *, radius_mm: float, tol_mm: float,
            where: np.ndarray | None = None) -> np.ndarray:
    """Mask pixels that the ball tangent there touches: (H, W) bool (only among ``where``, (H, W) bool, when
    given; False elsewhere).

    The ball tangent at a pixel's surface point (centre p + R n, n from the
    gradient) is dropped onto the Z-map by the drop-cutter, 4 x 4 pixels a thread
    (``kernels.dropcutter.tangent_touch``, which places each ball as
    ``tpath.gouge.lift_gouges`` would); where it is raised by at most ``tol_mm``,
    the reachable surface lies within ``tol_mm`` of z there (a ball that
    stands clear of the surface passes through the point), so the residual
    there is below the tolerance, whatever the normal's error. Only the
    other pixels need the opening.
    """
    from .arrays import mask_u8
    from .gouge import launch_drop

    out = np.empty(zm.mask.shape, dtype=np.uint8)
    lead = (np.ascontiguousarray(zm.z, dtype=np.float32), np.ascontiguousarray(gradient_xy[0], dtype=np.float32),
            np.ascontiguousarray(gradient_xy[1], dtype=np.float32),
            mask_u8(zm.mask if where is None else np.asarray(zm.mask, dtype=bool) & np.asarray(where, dtype=bool)),
            float(tol_mm))
    launch_drop("tangent_touch", zm, lead, radius_mm, (out,))
    return out.view(bool)


def reach_surface_at(zm, gradient_xy: tuple[np.ndarray, np.ndarray], where: np.ndarray, *,
                     radius_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The reachable surface at the pixels of ``where`` ((H, W) bool): (surface, opened).

    surface : (H, W) float32 mm, z on the mask (NaN off it) except at the
    pixels of ``where`` whose tangent ball does not touch (:func:`touched`
    at the residual tolerance 1 / (res^2 R)), which get the opening
    (:func:`reachable` on their window grown by 2R, all their reach depends
    on); opened : (H, W) bool, those pixels. With ``where`` the mask this is
    :func:`reachable_zmap`'s surface; the scallop loop asks only at the
    pixels it finds above h, where alone the reachable surface can lower
    the scallop below it.
    """
    mask = np.asarray(zm.mask, dtype=bool)
    res = float(zm.resolution)
    tol = 1.0 / (res ** 2 * float(radius_mm))
    z = np.asarray(zm.z)
    where = mask & np.asarray(where, dtype=bool)
    free = touched(zm, gradient_xy, radius_mm=radius_mm, tol_mm=tol, where=where)
    todo = where & ~free
    surface = np.where(mask, z, np.nan).astype(np.float32)
    if todo.any():
        rows, cols = np.nonzero(todo.any(axis=1))[0], np.nonzero(todo.any(axis=0))[0]
        grow = 2 * (int(np.floor(float(radius_mm) * res)) + 1)
        r0, r1 = max(rows[0] - grow, 0), min(rows[-1] + grow + 1, mask.shape[0])
        c0, c1 = max(cols[0] - grow, 0), min(cols[-1] + grow + 1, mask.shape[1])
        t = todo[r0:r1, c0:c1]
        sub = surface[r0:r1, c0:c1]
        sub[t] = opening_at(z[r0:r1, c0:c1], mask[r0:r1, c0:c1], t, radius_mm=radius_mm, resolution=res)[t]
    return surface, todo


def opening_at(z: np.ndarray, mask: np.ndarray, at: np.ndarray, *, radius_mm: float, resolution: float) -> np.ndarray:
    """:func:`reachable`'s surface at the pixels of ``at`` ((H, W) bool) alone: (H, W) float32 mm there, NaN elsewhere.

    The erosion needs the dilation only within R of those pixels, and each of the two passes computes
    only the pixels it needs (``kernels.reach.dilate_ball`` with ``masked``): the same values, bit for
    bit, as the whole opening, at a cost that follows the pixels asked for instead of their window.
    """
    from .distance import distance_field

    mask = np.asarray(mask, dtype=bool)
    at = np.asarray(at, dtype=bool) & mask
    h, w = mask.shape
    pad = int(np.floor(float(radius_mm) * float(resolution))) + 1
    zp = np.full((h + 2 * pad, w + 2 * pad), FILL)
    zp[pad:pad + h, pad:pad + w] = np.where(mask, np.asarray(z, dtype=np.float64), FILL)
    atp = np.zeros(zp.shape, dtype=bool)
    atp[pad:pad + h, pad:pad + w] = at
    out = np.full((h, w), np.nan, dtype=np.float32)
    if not at.any():
        return out
    reach_px = float(radius_mm) * float(resolution)
    near = distance_field(atp, within=reach_px + 2.0) <= reach_px + 1.0  # every pixel the erosion reads
    c = dilate_ball(zp, radius_mm=radius_mm, resolution=resolution, need=near)
    neg = np.where(c > -1.0e30, -c, FILL)
    opened = -dilate_ball(neg, radius_mm=radius_mm, resolution=resolution, need=atp)[pad:pad + h, pad:pad + w]
    zf = np.asarray(z, dtype=np.float64)
    out[at] = np.maximum(opened[at], zf[at]).astype(np.float32)  # >= z up to rounding, as reachable's
    return out


def reachable_zmap(zm, gradient_xy: tuple[np.ndarray, np.ndarray], *, radius_mm: float) -> Reach:
    """:func:`reachable` for a ZMap, computing the opening only where it can differ from z.

    Pixels whose tangent ball touches (:func:`touched`, at the residual
    tolerance) have no residual; the opening runs at the others alone
    (:func:`opening_at`), or not at all when every pixel is touched, as on
    smooth parts. The same metrics as :func:`reachable`; the residual image
    is 0 where the tangent ball touches (the full opening would give a value
    below the tolerance there).
    """
    mask = np.asarray(zm.mask, dtype=bool)
    surface, todo = reach_surface_at(zm, gradient_xy, mask, radius_mm=radius_mm)
    out = _reach(surface, zm.z, mask, radius_mm=radius_mm, resolution=float(zm.resolution))
    log.info("reach: %d of %d pixels need the opening; residual %.2f mm^2 above %.4f mm, max %.4f mm",
             int(todo.sum()), int(mask.sum()), out.residual_area_mm2, out.tolerance_mm, out.max_residual_mm)
    return out


def planning_surface(zm, reach: Reach):
    """The Z-map the paths are planned on: the reachable surface where it stands above z by more than the
    grid's gap (``reach.tolerance_mm``), z elsewhere; ``zm`` itself when nothing stands above it (smooth parts).

    Where material is out of the ball's reach (a valley narrower than the ball, a pit), the ball rides on the
    opening, not on z: the side step, the regions and the curves follow the surface it rides on, whose valleys
    are rounded to the ball's radius, and the drop-cutter gives the same centres on either (the opening of a
    dilation is the dilation itself). A ball on the opening never enters z, which stands at or below it.
    """
    import dataclasses

    up = reach.residual > reach.tolerance_mm  # NaN off the mask: False
    if not up.any():
        return zm
    z = np.where(up, reach.surface, zm.z).astype(np.float32)
    return dataclasses.replace(zm, z=z)


def reachable(z: np.ndarray, mask: np.ndarray, *, radius_mm: float, resolution: float) -> Reach:
    """The surface a ball of radius ``radius_mm`` can reach on a Z-map, and its residual: the opening at every
    mask pixel (:func:`opening_at`).

    z : (H, W) float mm; mask : (H, W) bool; resolution : px/mm. See the module docstring.
    """
    mask = np.asarray(mask, dtype=bool)
    surface = opening_at(z, mask, mask, radius_mm=radius_mm, resolution=resolution)
    return _reach(surface, z, mask, radius_mm=radius_mm, resolution=resolution)


def _reach(surface: np.ndarray, z: np.ndarray, mask: np.ndarray, *, radius_mm: float, resolution: float) -> Reach:
    """The :class:`Reach` of a reachable surface ((H, W) float32 mm, NaN off the mask): its residual over z and
    the residual's area and maximum above the grid's own gap."""
    res = float(resolution)
    tol = 1.0 / (res ** 2 * float(radius_mm))
    residual = np.where(mask, surface.astype(np.float64) - np.asarray(z, dtype=np.float64), np.nan)
    over = mask & (residual > tol)
    area = float(np.count_nonzero(over)) / res ** 2
    max_res = float(residual[over].max()) if over.any() else 0.0
    return Reach(surface=surface, residual=residual.astype(np.float32),
                 residual_area_mm2=area, max_residual_mm=max_res, tolerance_mm=tol)
