"""Holes in scanned Z-maps: bridge those smaller than the tool, keep larger ones as boundaries.

A hole is a 4-connected component of pixels off the mask that does not reach
the image's border (the mask encloses it). Its size is its inscribed radius:
the largest distance (px, exact EDT, ``tpath.distance.distance_field``) from
one of its pixels to the nearest mask pixel. A hole whose inscribed radius is
below the ball's radius R (in px) is a gap in the data the ball could not
have entered anyway: it is bridged, its heights the harmonic fill from its rim
(Laplace's equation on the hole's pixels, the rim's heights as boundary values;
one sparse solve for all of them, scipy), and it joins the mask. Larger holes
stay off the mask: the region path keeps away from them as from any boundary,
and the drop-cutter, which only sees mask pixels, keeps the ball on their rim.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .zmap import ZMap

log = logging.getLogger(__name__)


@dataclass
class Bridged:
    """What :func:`bridge_holes` did: bridged (H, W) bool, the pixels added to the mask;
    n_bridged / n_kept: holes bridged and holes left as boundaries; area_mm2: the bridged area."""

    bridged: np.ndarray
    n_bridged: int
    n_kept: int
    area_mm2: float


def holes(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """The holes of a mask: (H, W) int32 labels 1..n of the 4-connected off-mask components that do not
    touch the image border (0 elsewhere), and n."""
    from scipy import ndimage

    off = ~np.asarray(mask, dtype=bool)
    lab, n = ndimage.label(off)
    if n == 0:
        return lab.astype(np.int32), 0
    border = np.unique(np.r_[lab[0], lab[-1], lab[:, 0], lab[:, -1]])
    keep = np.ones(n + 1, dtype=bool)
    keep[border] = False
    keep[0] = False
    new = np.zeros(n + 1, dtype=np.int32)
    new[keep] = np.arange(1, int(keep.sum()) + 1)
    return new[lab], int(keep.sum())


def harmonic_fill(z: np.ndarray, fill: np.ndarray) -> np.ndarray:
    """z with the pixels of ``fill`` replaced by the harmonic interpolation of their 4-neighbours outside
    ``fill`` (discrete Laplace equation, one sparse solve). z : (H, W) float mm; fill : (H, W) bool whose
    components are each enclosed by pixels with finite z. Returns (H, W) float32."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import spsolve

    z = np.asarray(z, dtype=np.float64)
    out = z.astype(np.float32).copy()
    idx = np.flatnonzero(fill)
    if idx.size == 0:
        return out
    h, w = z.shape
    num = np.full(h * w, -1, dtype=np.int64)
    num[idx] = np.arange(idx.size)
    r, c = np.divmod(idx, w)
    rows, cols, vals = [np.arange(idx.size)], [np.arange(idx.size)], [np.zeros(idx.size)]
    rhs = np.zeros(idx.size)
    deg = np.zeros(idx.size)
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):  # the four neighbours, each a whole-array step
        rr, cc = r + dr, c + dc
        inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        nb = np.where(inside, rr * w + cc, 0)
        deg += inside
        unknown = inside & (num[nb] >= 0)
        known = inside & ~unknown
        rows.append(np.flatnonzero(unknown))
        cols.append(num[nb[unknown]])
        vals.append(-np.ones(int(unknown.sum())))
        rhs[known] += z.ravel()[nb[known]]
    vals[0] = deg
    a = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(idx.size, idx.size)).tocsr()
    out.ravel()[idx] = spsolve(a, rhs).astype(np.float32)
    return out


def bridge_holes(zm: ZMap, *, radius_mm: float) -> tuple[ZMap, Bridged]:
    """Bridge the holes of ``zm`` whose inscribed radius is below ``radius_mm`` (see the module docstring).

    Returns a new ZMap (the same one when nothing is bridged) and what was bridged.
    """
    from .distance import distance_field

    lab, n = holes(zm.mask)
    if n == 0:
        return zm, Bridged(np.zeros(zm.mask.shape, dtype=bool), 0, 0, 0.0)
    dist = distance_field(np.asarray(zm.mask, dtype=bool))  # px to the nearest mask pixel
    inscribed = np.zeros(n + 1)
    np.maximum.at(inscribed, lab.ravel(), dist.ravel().astype(np.float64))
    small = inscribed < radius_mm * zm.resolution
    small[0] = False
    fill = small[lab]
    n_small = int(small.sum())
    if n_small == 0:
        return zm, Bridged(np.zeros(zm.mask.shape, dtype=bool), 0, n, 0.0)
    z = harmonic_fill(np.where(zm.mask, zm.z, 0.0), fill)
    mask = zm.mask | fill
    z = np.where(mask, z, np.nan).astype(np.float32)
    area = float(np.count_nonzero(fill)) * zm.pixel_area_mm2
    log.info("holes: %d bridged (%.2f mm^2), %d kept as boundaries", n_small, area, n - n_small)
    out = ZMap(z=z, mask=mask, origin_mm=zm.origin_mm, resolution=zm.resolution, margin_mm=zm.margin_mm)
    return out, Bridged(fill, n_small, n - n_small, area)
