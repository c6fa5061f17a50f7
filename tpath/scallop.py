"""The closed loop on the scallop: supplementary CC curves where the ball sweep finds more than h.

After the CC curves are lifted, oriented and linked, the path is swept with
the ball (``tpath.verify.check``) and every blob of interior pixels whose
scallop, along the normal, exceeds h gets a supplementary curve: the level
set of the spacing field through the blob's worst pixel, confined to the
blob's neighbourhood (half a step around it) inside that pixel's region.
On a medial-axis corner of the level sets this is a short arc between the
two passes; on a C0 crease or a region boundary, where the worst pixel lies
on the boundary, it is a pass along the crease on that flank (the level is
at least a tenth of a step). A blob that spans several regions is also
cut into its pieces in each region, and a piece whose worst pixel no curve
of the round passes within a quarter step of gets the level set through
that pixel in its own region: where the regions of one flank meet a crease
in slivers too narrow to hold a level, the pass runs along the crease on
the other flank. A blob whose worst pixel no curve of the round comes within
a quarter step of gets a straight pass along its ridge line (the principal
axis of its pixels, through the worst pixel). The curves join the others, all are oriented
and linked again, and the loop repeats until no blob exceeds h or
``planner.scallop_rounds`` rounds have added curves.

The sweep is kept exact as the path changes (``tpath.verify.PathSweep``): a
round compares the new path's capsule rows with the last path's, empties the
pixels where a removed row may have been lowest and sweeps them again with
the rows that reach them, and sweeps the added rows in. Each round's image
is then the new path's own sweep, bit for bit, without sweeping the whole
path again; the last one gives the scallop the loop reports, and the
verification stage reuses it. Each image is assessed in one pixel pass
(``tpath.verify.assess``, which also gives the normal scallop image the
blobs are found in).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .arrays import concat_ranges, run_offsets
from .config import Config
from .contours import extract_levels
from .curves import CCCurves, lift_curves
from .distance import distance_field, nearest_seed
from .inclination import Differentials
from .islands import islands
from .linking import link_toolpath
from .orientation import orient_curves
from .toolpath import Toolpath
from .verify import VerifyResult
from .zmap import ZMap

log = logging.getLogger(__name__)


@dataclass
class ScallopLoop:
    """Outcome of :func:`close_scallop`: the final curves and path, the rounds that added curves,
    the supplementary curves added, and the largest interior scallop (mm, along the normal) of the
    last sweep (NaN when the loop did not run). ``check``: that last sweep's check
    (:func:`tpath.verify.check`, the exact capsule sweep of ``toolpath`` itself on the planning
    Z-map's grid), which the verification stage reuses; None when the loop did not run."""

    curves: CCCurves
    toolpath: Toolpath
    rounds: int
    supplementary_curves: int
    max_scallop_mm: float
    check: VerifyResult | None = None


def orient_and_link(curves: CCCurves, regions: np.ndarray, zm: ZMap, diffs: Differentials, labels: np.ndarray,
                    config: Config) -> Toolpath:
    """Tool axes (C per point, B per region) and the linked path of a set of CC curves."""
    beta_pt = np.repeat(regions["beta_rad"][curves.region], curves.count)
    gamma = orient_curves(curves.normal, beta_pt, curves.start, curves.count, curves.closed,
                          pole_tolerance=config.planner.pole_tolerance)
    return link_toolpath(curves, gamma, regions["beta_rad"], regions["step_px"], zm, diffs, labels, config)


def merge_curves(a: CCCurves, b: CCCurves) -> CCCurves:
    """The curves of a and b in nesting order (region, level; a's before b's at a tie)."""
    k = a.n_curves + b.n_curves
    region = np.concatenate([a.region, b.region])
    level = np.concatenate([a.level_px, b.level_px])
    order = np.lexsort((np.arange(k), level, region))
    start = np.concatenate([a.start, b.start + a.rows.shape[0]])[order]
    count = np.concatenate([a.count, b.count])[order]
    src = concat_ranges(start, count)
    cat = lambda x, y: np.concatenate([x, y])[src]  # noqa: E731
    new_start = np.cumsum(count) - count
    return CCCurves(
        rows=cat(a.rows, b.rows), cols=cat(a.cols, b.cols), xyz=cat(a.xyz, b.xyz), normal=cat(a.normal, b.normal),
        start=new_start.astype(np.int64), count=count.astype(np.int64),
        closed=np.concatenate([a.closed, b.closed])[order], level_px=level[order], region=region[order],
        extra=np.concatenate([a.extra, b.extra])[order], uncovered_px=a.uncovered_px,
    )


def _worst_pixels(at: np.ndarray, b_at: np.ndarray, value: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per blob (n,): the flat index of its pixel of largest ``value`` (the first in row-major order at a
    tie) among ``at`` (flat indices) with blob ids ``b_at``, and whether the blob has one (-inf counts as none)."""
    order = np.lexsort((at, -value, b_at))
    pos = np.searchsorted(b_at[order], np.arange(n))
    has = pos < order.shape[0]
    pick = order[np.minimum(pos, order.shape[0] - 1)]
    has &= (b_at[pick] == np.arange(n)) & np.isfinite(value[pick])
    return at[pick], has


def _blob_levels(blobs: np.ndarray, worst: np.ndarray, region: np.ndarray, keep: np.ndarray, field: np.ndarray,
                 labels: np.ndarray, step_px: np.ndarray):
    """The level set of ``field`` through each kept blob's ``worst`` pixel (at least a tenth of a step from the
    boundary), in ``region`` ((n,) int64) within half a step of the blob: Polylines labelled by blob."""
    from . import runtime
    from .kernels import coverage

    n = int(worst.shape[0])
    s = np.asarray(step_px, dtype=np.float64)[np.maximum(region, 0)]
    e = np.maximum(field.ravel()[worst].astype(np.float64), 0.1 * s)
    reach = np.ascontiguousarray(np.where(keep, 0.5 * s + 1.0, 0.0))
    dist, flat = nearest_seed(blobs >= 0, within=float(reach.max()) + 1.0)
    ext = np.empty(labels.shape, dtype=np.int32)
    runtime.ensure_init()
    coverage.blob_reach(dist, flat, blobs, np.ascontiguousarray(labels, dtype=np.int32),
                        np.maximum(region, 0).astype(np.int32), reach, float(reach.max()), ext)
    return extract_levels(field, ext, step_px=np.full(n, 1e12), offset_px=e)


def _near_curves(pl, worst: np.ndarray, group: np.ndarray, shape: tuple[int, int],
                 within_px: np.ndarray) -> np.ndarray:
    """(k,) bool: whether a vertex of a curve of ``pl`` labelled ``group[i]`` lies within ``within_px[i]`` px of
    pixel ``worst[i]`` (flat index), for each of k pixels; vectorised over the (vertex, pixel) pairs of a group."""
    k = int(worst.shape[0])
    near = np.zeros(k, dtype=bool)
    if not pl.points.shape[0] or k == 0:
        return near
    vg = np.repeat(pl.label, pl.count).astype(np.int64)  # each vertex's group
    n_g = int(max(vg.max(), group.max())) + 1
    by = np.argsort(group, kind="stable")
    first = np.searchsorted(group[by], np.arange(n_g))
    per = np.bincount(group, minlength=n_g)[vg]  # candidate pixels of each vertex's group
    v_of = np.repeat(np.arange(vg.shape[0]), per)
    if not v_of.shape[0]:
        return near
    off = np.arange(v_of.shape[0]) - np.repeat(np.cumsum(per) - per, per)
    c_of = by[first[vg[v_of]] + off]
    wr, wc = np.unravel_index(worst[c_of], shape)
    d2 = (pl.points[v_of, 0] - wr) ** 2 + (pl.points[v_of, 1] - wc) ** 2
    best = np.full(k, np.inf)
    np.minimum.at(best, c_of, d2)
    return best <= within_px**2


def supplementary_curves(over: np.ndarray, scallop: np.ndarray, field: np.ndarray, labels: np.ndarray,
                         step_px: np.ndarray, zm: ZMap, diffs: Differentials, config: Config) -> CCCurves | None:
    """One supplementary curve set for the blobs of ``over`` ((H, W) bool), see the module docstring.

    Each blob gets the level set through its worst pixel in that pixel's region. A blob that spans
    several regions (along a crease or a region boundary) is also cut into its pieces in each region:
    a piece whose worst pixel no such curve passes within a quarter step of (the blob's region a sliver
    too narrow to hold the level, the far side of a crease, the next region along it) gets the level
    set through its own worst pixel in its own region, in the same round.
    """
    blobs, blob_value = islands(np.subtract(over, 1, dtype=np.int32))  # 0-based ids, -1 elsewhere
    n = int(blob_value.size)
    if n == 0:
        return None
    step = np.asarray(step_px, dtype=np.float64)
    at = np.flatnonzero(blobs >= 0)
    b_at = blobs.ravel()[at]
    sv = scallop.ravel()[at].astype(np.float64)
    lab_at = labels.ravel()[at].astype(np.int64)
    worst, _ = _worst_pixels(at, b_at, sv, n)  # each blob's worst pixel: the one of largest scallop
    blob_region = labels.ravel()[worst].astype(np.int64)
    keep = blob_region >= 0
    pl = _blob_levels(blobs, worst, blob_region, keep, field, labels, step_px)
    parts = []
    if pl.start.shape[0]:
        parts.append((pl, blob_region[pl.label].astype(np.int32), np.ones(pl.start.shape[0], dtype=bool)))
    # the pieces of the blobs that span several regions, and the worst pixel of each
    lo = np.full(n, np.iinfo(np.int64).max)
    hi = np.full(n, -1)
    np.minimum.at(lo, b_at, lab_at)
    np.maximum.at(hi, b_at, lab_at)
    multi = hi > lo
    if multi.any():
        pieces, piece_region = islands(np.where(over & (labels >= 0) & multi[np.maximum(blobs, 0)], labels, -1)
                                       .astype(np.int32))
        m = int(piece_region.size)
        pat = np.flatnonzero(pieces >= 0)
        p_at = pieces.ravel()[pat]
        pworst, _ = _worst_pixels(pat, p_at, scallop.ravel()[pat].astype(np.float64), m)
        region2 = piece_region.astype(np.int64)
        cand = np.flatnonzero(~np.isin(pworst, worst[keep]))  # the pieces that hold no blob's worst pixel
        near = _near_curves(pl, pworst[cand], blobs.ravel()[pworst[cand]].astype(np.int64), labels.shape,
                            0.25 * step[region2[cand]])
        keep2 = np.zeros(m, dtype=bool)
        keep2[cand[~near]] = True
        if keep2.any():
            pl2 = _blob_levels(pieces, pworst, region2, keep2, field, labels, step_px)
            if pl2.start.shape[0]:
                parts.append((pl2, region2[pl2.label].astype(np.int32), np.ones(pl2.start.shape[0], dtype=bool)))
            log.debug("supplementary curves: %d blobs, %d more pieces in other regions", n, int(keep2.sum()))
    # a blob whose worst pixel no curve of the round comes near (a sliver region along a crease that holds no
    # level, a level set that breaks off short of it): a pass along the blob's ridge line instead
    verts = np.concatenate([p_.points for p_, _, _ in parts]) if parts else np.zeros((0, 2))
    wr, wc = np.divmod(worst, labels.shape[1])
    alone = keep & ~_near_points(verts, wr, wc, 0.25 * step[np.maximum(blob_region, 0)], labels.shape)
    if alone.any():
        rl = _ridge_lines(blobs, at, b_at, worst, alone, labels, field, step)
        if rl.start.shape[0]:
            parts.append((rl, blob_region[rl.label].astype(np.int32), np.ones(rl.start.shape[0], dtype=bool)))
        log.debug("supplementary curves: %d ridge-line passes", int(rl.start.shape[0]))
    if not parts:
        return None
    return lift_curves(zm, diffs, parts, chordal_tolerance_mm=config.planner.chordal_tolerance_mm)


def _near_points(points: np.ndarray, rows: np.ndarray, cols: np.ndarray, within_px: np.ndarray,
                 shape: tuple[int, int]) -> np.ndarray:
    """(k,) bool: whether some row of ``points`` ((M, 2) px, row and column, rounded to their pixels) lies within
    ``within_px[i]`` px of pixel (rows[i], cols[i]), for each of k pixels (the exact EDT of the rounded points,
    out to the largest ``within_px``)."""
    k = int(rows.shape[0])
    if k == 0 or points.shape[0] == 0:
        return np.zeros(k, dtype=bool)
    h, w = shape
    seeds = np.zeros((h, w), dtype=bool)
    seeds[np.clip(np.rint(points[:, 0]).astype(np.int64), 0, h - 1),
          np.clip(np.rint(points[:, 1]).astype(np.int64), 0, w - 1)] = True
    d = distance_field(seeds, within=float(np.max(within_px)) + 1.0)
    return d[rows, cols] <= within_px


def _ridge_lines(blobs: np.ndarray, at: np.ndarray, b_at: np.ndarray, worst: np.ndarray, pick: np.ndarray,
                 labels: np.ndarray, field: np.ndarray, step: np.ndarray):
    """A straight pass along each picked blob's ridge line: through its worst pixel along the principal axis of
    its pixels, over the extent of their projections on it and a pixel beyond, one vertex a pixel, cut where it
    leaves the mask (labels < 0). Polylines labelled by blob, each at the field's level at the worst pixel (at
    least a tenth of a step). at, b_at : the blobs' pixels (flat indices) and their blob ids; worst : (n,) each
    blob's worst pixel; pick : (n,) bool."""
    from .contours import Polylines

    h, w = labels.shape
    n = int(worst.shape[0])
    pr, pc = np.divmod(at, w)
    cnt = np.bincount(b_at, minlength=n).astype(np.float64)
    mr = np.bincount(b_at, pr, minlength=n) / np.maximum(cnt, 1.0)
    mc = np.bincount(b_at, pc, minlength=n) / np.maximum(cnt, 1.0)
    dr, dc = pr - mr[b_at], pc - mc[b_at]
    srr = np.bincount(b_at, dr * dr, minlength=n)
    scc = np.bincount(b_at, dc * dc, minlength=n)
    src = np.bincount(b_at, dr * dc, minlength=n)
    ang = 0.5 * np.arctan2(2.0 * src, srr - scc)  # the principal axis, from the row axis
    ur, uc = np.cos(ang), np.sin(ang)
    wr, wc = np.divmod(worst, w)
    t = (pr - wr[b_at]) * ur[b_at] + (pc - wc[b_at]) * uc[b_at]  # each pixel's position along its blob's axis
    t0 = np.full(n, np.inf)
    t1 = np.full(n, -np.inf)
    np.minimum.at(t0, b_at, t)
    np.maximum.at(t1, b_at, t)
    ids = np.flatnonzero(pick)
    lo = np.floor(t0[ids]).astype(np.int64) - 1  # vertices at whole pixels from the worst pixel, a pixel beyond
    hi = np.ceil(t1[ids]).astype(np.int64) + 1
    m = hi - lo + 1
    owner = np.repeat(np.arange(ids.shape[0]), m)
    s = lo[owner] + run_offsets(m)
    b = ids[owner]
    r = wr[b] + s * ur[b]
    c = wc[b] + s * uc[b]
    ri = np.clip(np.rint(r).astype(np.int64), 0, h - 1)
    ci = np.clip(np.rint(c).astype(np.int64), 0, w - 1)
    ok = (r >= 0) & (r <= h - 1) & (c >= 0) & (c <= w - 1) & (labels[ri, ci] >= 0)
    # the stretch around the worst pixel (s = 0) up to the first vertex off the mask on either side
    left = np.full(ids.shape[0], np.iinfo(np.int64).min)
    right = np.full(ids.shape[0], np.iinfo(np.int64).max)
    np.maximum.at(left, owner[~ok & (s < 0)], s[~ok & (s < 0)])
    np.minimum.at(right, owner[~ok & (s > 0)], s[~ok & (s > 0)])
    take = (s > left[owner]) & (s < right[owner])
    count = np.bincount(owner[take], minlength=ids.shape[0]).astype(np.int64)
    good = count >= 2
    take &= good[owner]
    count = count[good]
    lvl = np.maximum(field.ravel()[worst[ids[good]]].astype(np.float64), 0.1 * step[np.maximum(labels.ravel()[worst[ids[good]]], 0)])
    return Polylines(points=np.stack([r[take], c[take]], 1), start=(np.cumsum(count) - count).astype(np.int64),
                     count=count, closed=np.zeros(count.shape[0], dtype=bool), level=lvl,
                     level_index=np.zeros(count.shape[0], dtype=np.int32), label=ids[good].astype(np.int32))


class _ReachAtBlobs:
    """The reachable surface (``tpath.reach.reach_surface_at``) at the pixels the loop finds above h, grown
    as rounds find more: z elsewhere (``surface`` None until some pixel stands above z). A pixel above h
    against z may be material no ball reaches (a valley narrower than the ball); against the reachable
    surface, which is z wherever the tangent ball touches, it is scallop only if the path leaves it."""

    def __init__(self, zm: ZMap, gradient_xy, radius_mm: float) -> None:
        self.zm, self.grad, self.radius = zm, gradient_xy, radius_mm
        self.asked = np.zeros(zm.mask.shape, dtype=bool)
        self.surface: np.ndarray | None = None

    def extend(self, pixels: np.ndarray) -> bool:
        """Ask at ``pixels`` ((H, W) bool) too; True when the surface changed (a new pixel stands above z)."""
        from .reach import reach_surface_at

        new = np.asarray(pixels, dtype=bool) & ~self.asked
        if not new.any():
            return False
        self.asked |= new
        surf, opened = reach_surface_at(self.zm, self.grad, new, radius_mm=self.radius)
        if not opened.any():
            return False
        if self.surface is None:
            self.surface = surf
        else:
            self.surface[opened] = surf[opened]
        return True


def close_scallop(curves: CCCurves, tp: Toolpath, field: np.ndarray, regions: np.ndarray, zm: ZMap,
                  diffs: Differentials, labels: np.ndarray, config: Config) -> ScallopLoop:
    """Supplementary curves until the swept scallop is within h (see the module docstring).

    Runs only for ``planner.spacing = "iso-scallop"`` and ``planner.scallop_rounds`` > 0; otherwise
    the curves and path come back unchanged. The scallop is measured against the reachable surface at
    the pixels found above h (``_ReachAtBlobs``), as the verification measures it.
    """
    rounds_max = config.planner.scallop_rounds
    if config.planner.spacing == "paper" or rounds_max == 0 or not tp.n_points:
        return ScallopLoop(curves, tp, 0, 0, float("nan"))
    from .verify import PathSweep, assess, capsule_balls, segments

    h = config.tool.scallop_mm
    r = config.tool.radius_mm
    rounds = added = 0
    # the sweep of the path, kept exact as the path changes: a round sweeps again only where its moves changed
    swept = PathSweep(zm, segments(tp.center, tp.move, radius_mm=r), radius_mm=r)
    reach = _ReachAtBlobs(zm, (diffs.gx, diffs.gy), r)
    while True:
        v = assess(zm, swept.image, scallop_mm=h, step_mm=config.tool.step_mm, gradient_xy=(diffs.gx, diffs.gy),
                   n_balls=capsule_balls(tp.move, swept.seg.shape[0]), n_segments=swept.seg.shape[0],
                   normal=True, normal_from_mm=h, reference=reach.surface)  # the normal scallop where it may exceed h
        if v.max_scallop_mm > h and reach.extend(v.normal_scallop > h):
            # some pixels above h lie where the ball cannot reach: measured against what it can, as the check does
            v = assess(zm, swept.image, scallop_mm=h, step_mm=config.tool.step_mm, gradient_xy=(diffs.gx, diffs.gy),
                       n_balls=capsule_balls(tp.move, swept.seg.shape[0]), n_segments=swept.seg.shape[0],
                       normal=True, normal_from_mm=h, reference=reach.surface)
        if not (v.max_scallop_mm > h and rounds < rounds_max):
            break
        ns = v.normal_scallop
        extra = supplementary_curves(ns > h, ns, field, labels, regions["step_px"], zm, diffs, config)
        if extra is None or extra.n_curves == 0:
            break
        rounds += 1
        added += extra.n_curves
        curves = merge_curves(curves, extra)
        tp = orient_and_link(curves, regions, zm, diffs, labels, config)
        log.debug("scallop round %d: %d supplementary curves (largest scallop was %.4f mm)", rounds,
                  extra.n_curves, v.max_scallop_mm)
        swept.update(segments(tp.center, tp.move, radius_mm=r))
    v.normal_scallop = None  # the loop's own; the check is the verification's
    return ScallopLoop(curves, tp, rounds, added, float(v.max_scallop_mm), v)
