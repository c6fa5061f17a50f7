"""Local gouge avoidance for a ball end on the Z-map (drop-cutter, ``tpath.kernels.dropcutter``).

A ball tangent to the surface at its CC point can still enter the surface
elsewhere where the surface bends up more tightly than the ball (a concave
radius below R). Such a ball is raised until it only touches; its contact
point and normal then become the touching pixel and the direction from it to
the ball centre, so that ``center = cc + R normal`` keeps holding.
"""

from __future__ import annotations

import numpy as np

from .arrays import aligned_empty, mask_u8
from .zmap import ZMap, kept


BLOCK = 8  # pixels per side of the drop-cutter's pruning blocks


def _drop_grid(zm: ZMap) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The Z-map with -3e38 outside the mask in 4 x 4 quarter tiles ((QH, QW, 16), ``kernels.dropcutter.drop_grid``),
    its 8 x 8 block and 4 x 4 quarter maxima, once per Z-map.

    The region path and both iso-planar benchmarks lift their balls over the
    same Z-map; the grid is kept on the ZMap object, tied to its ``z`` and
    ``mask`` arrays (a new array means a new grid).
    """
    return kept(zm, "drop_grid", lambda: _make_drop_grid(zm))


def _make_drop_grid(zm: ZMap) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    from . import runtime
    from .kernels import dropcutter

    runtime.ensure_init()
    h, w = zm.z.shape
    nbi, nbj = -(-h // BLOCK), -(-w // BLOCK)
    q = BLOCK // 2
    z = aligned_empty((2 * nbi, 2 * nbj, q * q), np.float32)  # quarter tiles, each 64-byte aligned for q = 4
    qmax = np.empty((2 * nbi, 2 * nbj), dtype=np.float32)
    bmax = np.empty((nbi, nbj), dtype=np.float32)
    dropcutter.drop_grid(
        np.ascontiguousarray(zm.z, dtype=np.float32), mask_u8(zm.mask),
        -3.0e38, BLOCK // 2, z, qmax, bmax,
    )
    return z, bmax, qmax, BLOCK


def _drop_planes(zm: ZMap) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The drop-cutter's tile planes, once per Z-map (cached as :func:`_drop_grid`'s grid): super-block maxima
    (SH, SW) float32 and the planes of the quarters, blocks and super blocks ((.., .., 4) float64,
    ``kernels.dropcutter.tile_planes``), each tile padded to its level's grid."""
    return kept(zm, "drop_planes", lambda: _make_drop_planes(zm))


def _make_drop_planes(zm: ZMap) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    from . import runtime
    from .kernels import dropcutter

    _, bmax, qmax, block = _drop_grid(zm)
    runtime.ensure_init()
    sup = dropcutter.SUPER
    bh, bw = bmax.shape
    sh, sw = -(-bh // sup), -(-bw // sup)
    pad = np.full((sh * sup, sw * sup), -3.0e38, dtype=np.float32)
    pad[:bh, :bw] = bmax
    smax = np.ascontiguousarray(pad.reshape(sh, sup, sw, sup).max(axis=(1, 3)))
    z = np.ascontiguousarray(zm.z, dtype=np.float32)
    m = mask_u8(zm.mask)
    planes = []
    for t, shape in ((block // 2, qmax.shape), (block, bmax.shape), (block * sup, smax.shape)):
        out = np.empty((*shape, 4), dtype=np.float64)
        dropcutter.tile_planes(z, m, t, float(zm.resolution), out)
        planes.append(out)
    return smax, planes[0], planes[1], planes[2]


def surface_top(zm: ZMap) -> float:
    """The highest Z-map height on the mask (mm; 0 with no mask pixel), from the drop-cutter's block maxima.

    The same value as ``z[mask].max()``; the grid is made once per Z-map and
    the drop-cutter reuses it.
    """
    if not zm.mask.any():
        return 0.0
    return float(_drop_grid(zm)[1].max())


def tiles_take_lanes(tiles: np.ndarray, block: int) -> bool:
    """Whether the drop-cutter's lanes kernels can take a grid's quarter tiles: the CPU, block 8 (a quarter's
    tile is one 16-vector) and the tiles on 64-byte boundaries."""
    from . import runtime

    return block == 8 and not runtime.is_gpu() and tiles.ctypes.data % 64 == 0


def launch_drop(kernel: str, zm: ZMap, lead: tuple, radius_mm: float, out: tuple) -> None:
    """Run one of the drop-cutter's kernels (``kernels.dropcutter``: ``drop``, ``chord_drop``,
    ``tangent_touch``) on a Z-map's grid: ``kernel(*lead, tiles, tiles as 16-vectors, h, w, maxima, planes,
    block, x0, y0, res, radius, *out, xs, ys, lanes)``, in SIMD lanes where the tiles take them
    (:func:`tiles_take_lanes`; the same bits), each way under its kernel settings."""
    from . import runtime
    from .kernels import dropcutter

    runtime.ensure_init()
    z, bmax, qmax, block = _drop_grid(zm)
    smax, qplane, bplane, splane = _drop_planes(zm)
    sup = block * dropcutter.SUPER
    xs, ys = np.empty(smax.shape[1] * sup), np.empty(smax.shape[0] * sup)  # pixel centres, filled by the kernel
    h, w = zm.z.shape
    lanes = tiles_take_lanes(z, block)
    with runtime.kernel_settings(lanes=lanes):  # without lanes, as with them: no fast math
        getattr(dropcutter, kernel)(*lead, z, z, h, w, bmax, qmax, smax, qplane, bplane, splane, block,
                                    zm.origin_mm[0], zm.origin_mm[1], zm.resolution, float(radius_mm), *out, xs, ys,
                                    lanes)


def lift_gouges(zm: ZMap, cc: np.ndarray, normal: np.ndarray, sel: np.ndarray, *, radius_mm: float, tol_mm: float = 1e-6,
                hint: np.ndarray | None = None):
    """Local gouge avoidance: lift each ball (centre cc + R n) to the drop-cutter height of the Z-map.

    Where the ball tangent at cc would enter the surface elsewhere (a concave
    bend tighter than R), its centre is raised until it only touches, and cc
    and n become the touching point and the direction from it to the centre,
    so that center = cc + R n still holds. Returns cc, n and the number of
    lifted points.

    hint : (len(sel selected), 3) normals the drop-cutter's tangent-plane test
    uses instead of ``normal[sel]`` (the same result with any hint, only
    faster the closer it is to the ball's contact normal).
    """
    idx = np.nonzero(sel)[0]
    if idx.size == 0:
        return cc, normal, 0
    centre = cc[idx] + radius_mm * normal[idx]
    # each ball's normal at its contact point: the kernel's tangent-plane test skips the tiles that lie
    # below the ball's tangent plane there by more than the ball's own rise (an exact test, any unit n)
    hint = np.asarray(normal[idx] if hint is None else hint, dtype=np.float64)
    hint = np.ascontiguousarray(hint / np.maximum(np.linalg.norm(hint, axis=1, keepdims=True), 1e-300))
    zc = np.empty(idx.size)
    pix = np.empty((idx.size, 2), dtype=np.int32)
    start = np.ascontiguousarray(centre.copy())
    start[:, 2] += tol_mm  # only heights above the ball's own centre (plus tol) matter
    launch_drop("drop", zm, (start, hint), radius_mm, (zc, pix))
    lift = pix[:, 0] >= 0
    if not lift.any():
        return cc, normal, 0
    cc = cc.copy()
    normal = normal.copy()
    li = idx[lift]
    new_c = centre[lift].copy()
    new_c[:, 2] = zc[lift]
    px, py = zm.xy_of(pix[lift, 0], pix[lift, 1])
    touch = np.stack([px, py, zm.z[pix[lift, 0], pix[lift, 1]].astype(np.float64)], 1)
    n = (new_c - touch) / radius_mm
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cc[li] = new_c - radius_mm * n
    normal[li] = n
    return cc, normal, int(lift.sum())
