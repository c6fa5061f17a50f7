"""The closed loop on the scallop: supplementary CC curves where the ball sweep finds more than h.

After the CC curves are lifted, oriented and linked, the path is swept with
the ball (``tpath.verify.check``) and every blob of interior pixels whose
scallop, along the normal, exceeds h gets a supplementary curve: the level
set of the spacing field through the blob's worst pixel, confined to the
blob's neighbourhood (half a step around it) inside that pixel's region.
On a medial-axis corner of the level sets this is a short arc between the
two passes; on a C0 crease or a region boundary, where the worst pixel lies
on the boundary, it is a pass along the crease on that flank (the level is
at least a tenth of a step). The curves join the others, all are oriented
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

from .arrays import concat_ranges
from .config import Config
from .contours import extract_levels
from .curves import CCCurves, lift_curves
from .distance import nearest_seed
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


def supplementary_curves(over: np.ndarray, scallop: np.ndarray, field: np.ndarray, labels: np.ndarray,
                         step_px: np.ndarray, zm: ZMap, diffs: Differentials, config: Config) -> CCCurves | None:
    """One supplementary curve set for the blobs of ``over`` ((H, W) bool), see the module docstring."""
    from . import runtime
    from .kernels import coverage

    blobs, blob_value = islands(np.subtract(over, 1, dtype=np.int32))  # 0-based ids, -1 elsewhere
    n = int(blob_value.size)
    if n == 0:
        return None
    at = np.flatnonzero(blobs >= 0)
    b_at = blobs.ravel()[at]
    # each blob's worst pixel: the one of largest scallop (the first such pixel in row-major order)
    sv = scallop.ravel()[at]
    order = np.lexsort((at, -sv, b_at))
    first = order[np.searchsorted(b_at[order], np.arange(n))]
    worst = at[first]
    blob_region = labels.ravel()[worst].astype(np.int64)
    keep = blob_region >= 0
    s = np.asarray(step_px, dtype=np.float64)[np.maximum(blob_region, 0)]
    e = np.maximum(field.ravel()[worst].astype(np.float64), 0.1 * s)
    reach = np.ascontiguousarray(np.where(keep, 0.5 * s + 1.0, 0.0))
    dist, flat = nearest_seed(blobs >= 0, within=float(reach.max()) + 1.0)
    ext = np.empty(labels.shape, dtype=np.int32)
    runtime.ensure_init()
    coverage.blob_reach(dist, flat, blobs, np.ascontiguousarray(labels, dtype=np.int32),
                        np.maximum(blob_region, 0).astype(np.int32), reach, float(reach.max()), ext)
    pl = extract_levels(field, ext, step_px=np.full(n, 1e12), offset_px=e)
    if pl.start.shape[0] == 0:
        return None
    reg = blob_region[pl.label].astype(np.int32)
    return lift_curves(zm, diffs, [(pl, reg, np.ones(pl.start.shape[0], dtype=bool))],
                       chordal_tolerance_mm=config.planner.chordal_tolerance_mm)


def close_scallop(curves: CCCurves, tp: Toolpath, field: np.ndarray, regions: np.ndarray, zm: ZMap,
                  diffs: Differentials, labels: np.ndarray, config: Config) -> ScallopLoop:
    """Supplementary curves until the swept scallop is within h (see the module docstring).

    Runs only for ``planner.spacing = "iso-scallop"`` and ``planner.scallop_rounds`` > 0; otherwise
    the curves and path come back unchanged.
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
    while True:
        v = assess(zm, swept.image, scallop_mm=h, step_mm=config.tool.step_mm, gradient_xy=(diffs.gx, diffs.gy),
                   n_balls=capsule_balls(tp.move, swept.seg.shape[0]), n_segments=swept.seg.shape[0], normal=True, normal_from_mm=h)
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
