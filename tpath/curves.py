"""CC curves of the machining regions (SPEC 2.6, paper Section 4, Eq. 7-9).

For all regions at once:

1. boundary pixels of every region by a Roberts cross on the label image;
2. distance field Id to them (``tpath.distance_field``), masked to the regions;
3. planar CC curves = level sets Id = (i + 1/2) ds' of each region, with the
   projected step ds' = sigma ds cos(theta_max of the region) (Eq. 8), all
   levels of all regions in one marching-squares pass;
4. coverage: every region pixel (with the iso-scallop spacing and its closed loop,
   every pixel of the band along the surface's edge that the loop's scallop
   check leaves out) must lie within ds'/2 of a curve (one pixel of
   tolerance for rasterising the curves). Pixels of the outer half-step band
   (Id < ds'/2) at convex corners of a region lie up to ds'/sqrt(2) from the
   first curve and count as covered (the ball, R > ds/2, sweeps them).
   Tops of local maxima of Id that the regular levels miss (the two lobes
   of a dumbbell), thin necks and the gaps at convex corners of the level
   sets (where two nested corners lie sqrt(2) ds' apart) get extra contours
   at e = max(M - ds'/(2 sqrt 2), M/2), M the blob's highest Id, confined to
   the blob's neighbourhood; this repeats up to three times;
5. for the iso-scallop spacing, the pixel staircase's ripple taken out of the
   level sets (``tpath.contours.smooth``: 20 Laplacian passes, corners kept,
   no vertex moved more than half a pixel; the coverage of step 4 is judged on
   the raw level sets, and the closed loop on the scallop measures the
   smoothed curves' swept result);
6. lifting to 3D: z and the normal by bilinear interpolation of the Z-map and
   its gradient;
7. thinning to the chordal tolerance, measured in 3D.

No curve crosses a region boundary: a marching-squares cell contributes only
when its four pixels belong to one region.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .arrays import aligned_empty, concat_ranges, mask_u8, run_offsets
from .contours import extract_levels, thin
from .contours import smooth as smooth_polylines
from .distance import boundary_pixels, column_block, column_pass, distance_field, nearest_seed
from .inclination import Differentials, normals
from .islands import islands
from .label_stats import label_stats
from .zmap import ZMap

log = logging.getLogger(__name__)


@dataclass
class CCCurves:
    """CC curves of all regions; K curves over M points.

    rows, cols : (M,) float64 pixel coordinates; xyz : (M, 3) float64 mm;
    normal : (M, 3) unit normals. start, count : (K,) int64 into the point
    arrays; closed : (K,) bool (a closed curve does not repeat its first point);
    level_px : (K,) level of Id in px; region : (K,) int32; extra : (K,) bool
    (a coverage contour, not one of the regular levels).
    """

    rows: np.ndarray
    cols: np.ndarray
    xyz: np.ndarray
    normal: np.ndarray
    start: np.ndarray
    count: np.ndarray
    closed: np.ndarray
    level_px: np.ndarray
    region: np.ndarray
    extra: np.ndarray
    uncovered_px: int = 0

    @property
    def n_curves(self) -> int:
        return int(self.start.shape[0])


def bilinear_many(imgs, rows: np.ndarray, cols: np.ndarray) -> list[np.ndarray]:
    """:func:`bilinear` of up to three (H, W) images at the same points (Taichi ``kernels.coverage.bilinear3``)."""
    from . import runtime
    from .kernels import coverage

    imgs = list(imgs)
    if not 1 <= len(imgs) <= 3:
        raise ValueError(f"bilinear_many: expected 1 to 3 images, got {len(imgs)}")
    runtime.ensure_init()
    r = np.ascontiguousarray(rows, dtype=np.float64).reshape(-1)
    c = np.ascontiguousarray(cols, dtype=np.float64).reshape(-1)
    out = np.empty((3, r.shape[0]))
    if r.shape[0]:
        im = [np.ascontiguousarray(a, dtype=np.float32) for a in imgs]
        im += [im[0]] * (3 - len(im))
        coverage.bilinear3(im[0], im[1], im[2], r, c, out)
    return list(out[: len(imgs)])  # contiguous rows of one buffer, no copies


#: the iso-scallop field's first level, in steps from a region's boundary. Half a step (Eq. 9) puts the first
#: curves of two neighbouring regions exactly one step apart, at the scallop limit h with no room for the
#: pixel staircase of the boundary: the ball sweep then finds a scallop a few per cent above h along
#: every region boundary, and the closed loop adds a pass along each (on the convex example, 430 of
#: its 500 supplementary curves). 0.45 leaves 0.9 steps across a boundary.
ISO_SCALLOP_FIRST_LEVEL = 0.45


def first_level(spacing: str) -> float:
    """Where a region's first CC curve lies, in steps from its boundary, for ``planner.spacing``: Eq. 9's
    1/2 for ``"paper"``, :data:`ISO_SCALLOP_FIRST_LEVEL` for ``"iso-scallop"``: the curves are the levels
    (i + first) s. (``tpath.linking`` still bands the curves by 1/2: with 0.45 each coverage contour joins the
    level inside it rather than the one outside, which measured about 1 % faster than banding by 0.45.)"""
    return 0.5 if spacing == "paper" else ISO_SCALLOP_FIRST_LEVEL


def region_field(labels: np.ndarray) -> np.ndarray:
    """Id: distance (px) of every region pixel to its region's boundary pixels; -1 outside."""
    seeds = boundary_pixels(labels)
    d = np.asarray(distance_field(seeds), dtype=np.float32)  # a fresh image: set -1 in place
    np.copyto(d, np.float32(-1.0), where=labels < 0)
    return d


def spacing_field(zm: ZMap, diffs: Differentials, labels: np.ndarray, step_px: np.ndarray, *, spacing: str,
                  radius_mm: float, scallop_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The field whose levels (i + 1/2) s_r (paper) or (i + ISO_SCALLOP_FIRST_LEVEL) s_r are the CC curves, and
    s_r (px) per region.

    ``spacing = "paper"``: the distance field Id (:func:`region_field`) and each region's projected
    step ds' (``step_px``, Eq. 8). ``"iso-scallop"``: the surface eikonal field of the local step
    (``tpath.eikonal.scallop_field``, the local convex curvature counted away from the creases), in
    units of the flat step s, which every region then shares.
    """
    step_px = np.asarray(step_px, dtype=np.float64)
    if spacing == "paper":
        return region_field(labels), step_px
    from .eikonal import scallop_field
    from .stepover import convex_curvature

    res = zm.resolution
    kappa = convex_curvature(diffs.gx, diffs.gy, zm.mask, resolution=res, scale_mm=radius_mm)
    if diffs.crease is not None and diffs.crease.any():
        reach = radius_mm * res
        kappa[distance_field(diffs.crease, within=reach + 1.0) <= reach] = 0.0
    sf = scallop_field(zm.z, diffs.gx, diffs.gy, labels, step_px.shape[0], kappa, resolution=res,
                       radius_mm=radius_mm, scallop_mm=scallop_mm)
    return sf.field, np.full(step_px.shape[0], sf.step_px)


def _d2_limits(t: np.ndarray, *, f32_dist: bool) -> np.ndarray:
    """Largest integer squared distance d2 with dist(d2) <= t, per entry of t (px; -1 when none).

    dist(d2) = sqrt(d2) in float64, rounded to float32 when ``f32_dist`` (as
    the exact EDT's float32 image holds it): comparing the integer d2 with
    the limit takes the same decisions as comparing dist with t, with no
    square root per pixel.
    """
    t = np.asarray(t, dtype=np.float64)

    def dist(d2):
        d = np.sqrt(np.maximum(d2, 0).astype(np.float64))
        return d.astype(np.float32).astype(np.float64) if f32_dist else d

    c = np.floor(np.maximum(t, 0.0) ** 2).astype(np.int64)
    for _ in range(64):  # the float guess is off by a few at most
        up = dist(c + 1) <= t
        down = (c >= 0) & (dist(c) > t)
        if not (up.any() or down.any()):
            break
        c = np.where(up, c + 1, np.where(down, c - 1, c))
    return np.where(t >= 0.0, c, -1).astype(np.int64)


def _uncovered_near(seeds, labels, field, step_px, *, f32_dist: bool) -> np.ndarray:
    """Region pixels (bool (H, W)) that no seed pixel covers (Taichi ``kernels.coverage.uncovered_near``).

    The rule of :func:`_coverage`: within s/2 + 1 px of a seed, or within
    s/sqrt(2) + 1 px in the outer half-step band (field < s/2).
    """
    from . import runtime
    from .kernels import coverage

    runtime.ensure_init()
    step = np.ascontiguousarray(step_px, dtype=np.float64)
    narrow = _d2_limits(0.5 * step + 1.0, f32_dist=f32_dist)
    wide = _d2_limits(step / np.sqrt(2.0) + 1.0, f32_dist=f32_dist)
    h, w = labels.shape
    out = np.empty((h, w), dtype=np.uint8)
    near = aligned_empty((h, w), np.int32)
    seeds_u8 = mask_u8(np.asarray(seeds, dtype=bool))
    done = column_pass(seeds_u8, near)
    coverage.uncovered_near(seeds_u8, near, column_block(w),
                            np.ascontiguousarray(labels, dtype=np.int32), np.ascontiguousarray(field, dtype=np.float32),
                            step, narrow, wide, runtime.loop_rep(), out, not done)
    return out.view(bool)


def _coverage(labels, field, rows, cols, step_px) -> np.ndarray:
    """Uncovered region pixels (bool image) for curve vertices at (rows, cols), rounded to pixel centres.

    The rule is checked against the exact distance to the nearest rounded
    vertex, as the exact EDT would give it (float32), without building the
    distance image (``kernels.coverage.uncovered_near``).
    """
    h, w = labels.shape
    seeds = np.zeros((h, w), dtype=bool)
    if rows.size:
        seeds[np.clip(np.rint(rows).astype(np.int64), 0, h - 1), np.clip(np.rint(cols).astype(np.int64), 0, w - 1)] = True
    if not seeds.any():
        return labels >= 0
    return _uncovered_near(seeds, labels, field, step_px, f32_dist=True)


def uncovered_px(curves: CCCurves, labels: np.ndarray, field: np.ndarray, step_px: np.ndarray) -> int:
    """Region pixels that the rule of :func:`_coverage` leaves uncovered by ``curves`` (their thinned
    polylines sampled every half pixel, so that a long chord between two kept vertices counts along its
    length), for curves that did not come from :func:`cc_curves`' own coverage rounds."""
    n = curves.rows.shape[0]
    if n == 0:
        return int(np.count_nonzero(labels >= 0))
    # each kept vertex to the next along its curve (closed curves back to their first)
    nxt = np.arange(1, n + 1)
    last = curves.start + curves.count - 1
    nxt[last] = np.where(curves.closed, curves.start, last)
    r0, c0 = curves.rows, curves.cols
    dr, dc = r0[nxt] - r0, c0[nxt] - c0
    k = np.ceil(2.0 * np.hypot(dr, dc)).astype(np.int64) + 1  # samples per segment, its start included
    seg = np.repeat(np.arange(n), k)
    t = run_offsets(k) / np.repeat(k, k)
    rows, cols = r0[seg] + t * dr[seg], c0[seg] + t * dc[seg]
    return int(np.count_nonzero(_coverage(labels, field, rows, cols, step_px)))


def _recheck(uncovered, labels, field, rows, cols, step_px, *, flat: np.ndarray | None = None) -> np.ndarray:
    """Pixels still uncovered after new curve vertices (rows, cols) were added.

    New curves only bring the path nearer, so only the pixels that were
    uncovered need a look, each against the new vertex pixels within the
    wider rule's reach (s/sqrt(2) + 1 px), found through a grid of cells of
    that size (Taichi ``kernels.coverage.still_uncovered``), with the
    distances in float64. A few thousand pixels and vertices: no pass over
    the image.
    """
    from . import runtime
    from .kernels import coverage

    if rows.size == 0:
        return uncovered
    h, w = labels.shape
    # the uncovered pixels' flat indices (given, or found: 1-D is several times faster than a 2-D np.nonzero)
    q = np.flatnonzero(uncovered) if flat is None else flat
    if q.size == 0:
        return uncovered
    qr, qc = np.divmod(q, w)
    step = np.ascontiguousarray(step_px, dtype=np.float64)
    # the widest rule of any region bounds the reach (a wider cell changes no answer)
    cell = int(np.ceil(float(np.max(step)) / np.sqrt(2.0) + 1.0)) + 1
    vr = np.clip(np.rint(rows), 0, h - 1).astype(np.int64)
    vc = np.clip(np.rint(cols), 0, w - 1).astype(np.int64)
    flat = np.unique(vr * w + vc)
    sr, sc = flat // w, flat % w
    n_cols = -(-w // cell)
    cid = (sr // cell) * n_cols + sc // cell
    o = np.argsort(cid, kind="stable")
    sr, sc, cid = sr[o], sc[o], cid[o]
    cell_start = np.searchsorted(cid, np.arange(-(-h // cell) * n_cols + 1)).astype(np.int32)
    still = np.empty(qr.shape[0], dtype=np.uint8)
    runtime.ensure_init()
    coverage.still_uncovered(qr.astype(np.int32), qc.astype(np.int32), np.ascontiguousarray(labels, dtype=np.int32),
                             np.ascontiguousarray(field, dtype=np.float32), step,
                             _d2_limits(0.5 * step + 1.0, f32_dist=False), _d2_limits(step / np.sqrt(2.0) + 1.0, f32_dist=False),
                             sr.astype(np.int32), sc.astype(np.int32), cell_start, cell, n_cols, still)
    out = np.zeros_like(uncovered)
    keep = still != 0
    out[qr[keep], qc[keep]] = True
    return out


def _extra_levels(labels, field, uncovered, step_px):
    """Extra contours for the uncovered blobs: the neighbourhood label image (H, W) int32, each
    blob's level (px), a step that gives one level per blob, each blob's region, and the uncovered
    pixels' flat indices (ascending)."""
    from .kernels import coverage

    blobs, blob_value = islands(np.subtract(uncovered, 1, dtype=np.int32))  # 0-based ids, -1 where covered
    n = blob_value.size
    if n == 0:
        return None
    on = blobs >= 0
    # per-blob maxima over the blob pixels alone (a few thousand), as one (1, N) row
    at = np.flatnonzero(on)
    b_at = blobs.ravel()[at][None, :]
    m = label_stats(b_at, field.ravel()[at][None, :], n).max
    blob_region = np.maximum(label_stats(b_at, labels.ravel()[at].astype(np.float32)[None, :], n).max, 0).astype(np.int64)
    s = step_px[blob_region]
    e = np.maximum(m - s / (2.0 * np.sqrt(2.0)), 0.5 * m)
    # neighbourhood of each blob (nearest blob within one step), inside its region; the nearest-blob
    # transform only out to the largest reach (and a pixel more, for the float32 distances' rounding)
    reach = np.ascontiguousarray(s + 2.0)
    dist, flat = nearest_seed(on, within=float(reach.max()) + 1.0)
    ext = np.empty(labels.shape, dtype=np.int32)
    coverage.blob_reach(dist, flat, blobs, np.ascontiguousarray(labels, dtype=np.int32),
                        blob_region.astype(np.int32), reach, float(reach.max()), ext)
    return ext, e.astype(np.float64), np.full(n, 1e12), blob_region.astype(np.int32), at


def cc_curves(
    zm: ZMap,
    diffs: Differentials,
    labels: np.ndarray,
    step_px: np.ndarray,
    *,
    chordal_tolerance_mm: float,
    field: np.ndarray | None = None,
    max_rounds: int = 3,
    first_level: float = 0.5,
    smooth: bool = False,
    coverage_where: np.ndarray | None = None,
) -> CCCurves:
    """CC curves of every region (see the module docstring).

    labels : (H, W) int32 region ids (-1 outside); step_px : (n_regions,)
    projected step ds' of each region in px; first_level : the levels are
    (i + first_level) step_px (Eq. 9: 1/2; :data:`ISO_SCALLOP_FIRST_LEVEL`
    for the iso-scallop field); smooth : take the pixel staircase's ripple out of the level sets before
    they are lifted (:func:`tpath.contours.smooth`; the iso-scallop spacing's regular and coverage
    curves; the closed loop's supplementary curves, laid through a blob's worst pixel, are not smoothed);
    max_rounds : rounds of coverage contours (step 4); coverage_where : (H, W) bool, the pixels the
    coverage contours answer for (None: every region pixel; the pipeline passes the band along the
    surface's edge when the closed loop on the scallop runs, which measures what the coverage rule
    stands for everywhere else, and :func:`uncovered_px` then counts the final curves' uncovered pixels).
    """
    step_px = np.asarray(step_px, dtype=np.float64)
    if field is None:
        field = region_field(labels)
    pl = extract_levels(field, labels, step_px=step_px, offset_px=float(first_level) * step_px)
    parts = [(pl, pl.label, np.zeros(pl.start.shape[0], dtype=bool))]
    rows, cols = pl.points[:, 0], pl.points[:, 1]
    uncovered = _coverage(labels, field, rows, cols, step_px)
    if coverage_where is not None:
        uncovered &= coverage_where
    for _round in range(max_rounds):
        if not uncovered.any():
            break
        ex = _extra_levels(labels, field, uncovered, step_px)
        if ex is None:
            break
        ext_labels, e, big, blob_region, at = ex
        pe = extract_levels(field, ext_labels, step_px=big, offset_px=e)
        if pe.start.shape[0] == 0:
            break
        parts.append((pe, blob_region[pe.label], np.ones(pe.start.shape[0], dtype=bool)))
        uncovered = _recheck(uncovered, labels, field, pe.points[:, 0], pe.points[:, 1], step_px, flat=at)
    n_uncovered = int(uncovered.sum())
    if n_uncovered:
        log.debug("%d region pixels remain uncovered after %d rounds", n_uncovered, max_rounds)

    return lift_curves(zm, diffs, parts, chordal_tolerance_mm=chordal_tolerance_mm, uncovered_px=n_uncovered,
                       smooth=smooth)


def lift_curves(zm: ZMap, diffs: Differentials, parts, *, chordal_tolerance_mm: float, uncovered_px: int = 0,
                smooth: bool = False) -> CCCurves:
    """CC curves from planar level sets: ``parts`` a list of (Polylines, region (K,) int, extra (K,) bool).

    The curves of all parts are sorted by (region, level) = nesting order, smoothed when ``smooth``
    (:func:`tpath.contours.smooth`), lifted to 3D (z and the normal by bilinear interpolation of the
    Z-map and its gradient) and thinned to the chordal tolerance.
    """
    # concatenate all curves, then sort by (region, level) = nesting order
    pts, start, count, closed, level, region, extra = [], [], [], [], [], [], []
    off = 0
    for p, reg, ex_flag in parts:
        pts.append(p.points)
        start.append(p.start + off)
        off += p.points.shape[0]
        count.append(p.count)
        closed.append(p.closed)
        level.append(p.level)
        region.append(reg.astype(np.int32))
        extra.append(ex_flag)
    points = np.concatenate(pts) if pts else np.zeros((0, 2))
    start = np.concatenate(start).astype(np.int64)
    count = np.concatenate(count).astype(np.int64)
    closed = np.concatenate(closed).astype(bool)
    level = np.concatenate(level).astype(np.float64)
    region = np.concatenate(region).astype(np.int32)
    extra = np.concatenate(extra).astype(bool)
    keep_curve = count >= 2
    order = np.lexsort((np.arange(start.shape[0]), level, region))
    order = order[keep_curve[order]]

    # gather points curve by curve in the new order (vectorised)
    new_count = count[order]
    src = concat_ranges(start[order], new_count)
    new_start = np.cumsum(new_count) - new_count
    rr, cc_ = points[src, 0], points[src, 1]

    # lift to 3D: z, gx and gy in one pass (the kernel reads three images per point in any case)
    if smooth:
        sm = smooth_polylines(np.stack([rr, cc_], axis=1), new_start, new_count, closed[order])
        z, gx, gy = bilinear_many((zm.z, diffs.gx, diffs.gy), sm[:, 0], sm[:, 1])
        # a vertex moved into a cell beside a hole (a NaN pixel) keeps its place on the level set
        lifts = np.isfinite(z) & np.isfinite(gx) & np.isfinite(gy)
        rr, cc_ = np.where(lifts, sm[:, 0], rr), np.where(lifts, sm[:, 1], cc_)
        if not lifts.all():
            back = ~lifts
            z[back], gx[back], gy[back] = bilinear_many((zm.z, diffs.gx, diffs.gy), rr[back], cc_[back])
    else:
        z, gx, gy = bilinear_many((zm.z, diffs.gx, diffs.gy), rr, cc_)
    x, y = zm.xy_of(rr, cc_)
    xyz = np.stack([x, y, z], axis=1)

    # thin to the chordal tolerance; normals only at the points kept
    keep = thin(xyz, new_start, new_count, closed[order], tolerance=chordal_tolerance_mm)
    kc = np.add.reduceat(keep.astype(np.int64), new_start) if new_start.size else np.zeros(0, np.int64)
    ks = np.cumsum(kc) - kc
    return CCCurves(
        rows=rr[keep],
        cols=cc_[keep],
        xyz=xyz[keep],
        normal=normals(gx[keep], gy[keep]),
        start=ks.astype(np.int64),
        count=kc.astype(np.int64),
        closed=closed[order],
        level_px=level[order],
        region=region[order],
        extra=extra[order],
        uncovered_px=uncovered_px,
    )
