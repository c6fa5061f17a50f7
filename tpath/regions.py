"""Iso-machine-inclination partitioning of the inclination image (SPEC 2.5, paper Section 3).

Over the mask, the inclination range [theta_min, theta_max] is cut into
k = max(1, ceil((theta_max - theta_min)/epsilon)) windows of equal width (the
sorted-chain windows of the paper's Fig. 10, the exact solution of its 1-D
K-means with equal-range windows), so that max - min <= epsilon inside each
group. Each group's 8-connected islands become separate machining regions,
all machined with the group's B angle beta = mean theta of the group.
An island never reaches across a C0 crease (a ridge or valley where the
slope angle jumps between neighbouring pixels), so the two flanks of a
ridge are machined as separate regions. Islands smaller than the minimum
area merge into the neighbour they share
most border with (and take its group and beta); every region's actual theta
range is reported.
"""

from __future__ import annotations

import math

import numpy as np

from .arrays import mask_u8
from .distance import distance_field, nearest_seed
from .inclination import differentials
from .islands import islands
from .label_stats import bin_values, label_stats

REGION_DTYPE = np.dtype(
    [
        ("region_id", "<i4"),
        ("group_id", "<i4"),
        ("beta_rad", "<f8"),
        ("theta_min_rad", "<f8"),
        ("theta_max_rad", "<f8"),
        ("theta_mean_rad", "<f8"),
        ("area_mm2", "<f8"),
        ("pixel_count", "<i8"),
        ("step_mm", "<f8"),
        ("step_px", "<f8"),
        ("n_curves", "<i4"),
    ]
)


ISLAND_STATS_MAX = 16384  # islands up to which partition takes its statistics per island (one pass)


def group_count(theta_min: float, theta_max: float, epsilon: float) -> int:
    """k of Eq. 5: max(1, ceil((theta_max - theta_min)/epsilon))."""
    span = max(0.0, float(theta_max) - float(theta_min))
    # a hair of slack so that a span of exactly n*epsilon gives n groups
    return max(1, int(math.ceil(span / epsilon - 1e-9)))


def group_bins(theta: np.ndarray, mask: np.ndarray, *, epsilon: float, nan_outside: bool = False) -> tuple[np.ndarray, int]:
    """Group index per pixel ((H, W) int32, -1 outside) and the number of groups k (Eq. 5).

    theta : (H, W) float32 rad; mask : (H, W) bool; nan_outside : theta is
    known to be NaN off the mask (its range is then taken over the whole image).
    """
    m = np.asarray(mask, dtype=bool)
    if not m.any():
        return np.full(theta.shape, -1, dtype=np.int32), 0
    # the range over the mask, NaN skipped (numpy: a kernel here costs a fresh process more than it saves)
    if nan_outside:
        lo = float(np.fmin.reduce(theta, axis=None))
        hi = float(np.fmax.reduce(theta, axis=None))
    else:
        lo = float(np.fmin.reduce(theta, axis=None, where=m, initial=np.inf))
        hi = float(np.fmax.reduce(theta, axis=None, where=m, initial=-np.inf))
    k = group_count(lo, hi, epsilon)
    width = (hi - lo) / k if hi > lo else 1.0
    return bin_values(theta, m, lo=lo, width=width, k=k), k


def groups(theta: np.ndarray, mask: np.ndarray, *, epsilon: float) -> tuple[np.ndarray, np.ndarray]:
    """Group index per pixel (-1 outside) and the group means (k,) in rad.

    theta : (H, W) float32 rad; mask : (H, W) bool.
    """
    g, k = group_bins(theta, mask, epsilon=epsilon)
    return g, (label_stats(g, theta, k).mean if k else np.zeros(0))


def box_width(sigma_px: float) -> int:
    """Odd width w of a box whose two passes have the variance of a Gaussian of sigma_px: (w^2 - 1)/6 = sigma^2."""
    return max(3, 2 * int(round(np.sqrt(6.0 * sigma_px**2 + 1.0) / 2.0)) + 1)


def _image_width(image_width: int | None, w: int) -> int:
    """The image's own width for the kernels' edge rules: W unless a narrower one (>= 1) is given."""
    if image_width is None:
        return w
    if not 1 <= int(image_width) <= w:
        raise ValueError(f"image_width: expected 1 .. {w}, got {image_width}")
    return int(image_width)


def smooth_theta(theta: np.ndarray, mask: np.ndarray, *, sigma_px: float, barrier: np.ndarray | None = None,
                 image_width: int | None = None) -> np.ndarray:
    """Smoothed inclination over the mask (normalised convolution), (H, W) float32 rad, NaN outside.

    The kernel is two passes of a box filter with the variance of a Gaussian
    of ``sigma_px`` (O(1) per pixel, unlike a long Gaussian kernel); Taichi
    kernel ``tpath.kernels.boxfilter.smooth_masked``, numpy twin in
    ``tpath._reference``.

    Pixels of ``barrier`` (creases) neither give to nor take from the
    average, so smoothing never reaches across a C0 ridge. ``image_width``:
    the image's own width when the arrays carry background columns on the
    right (``tpath.zmap.widened``); the boxes stop at its edge as they would
    in an image of that width (default: W).
    """
    from . import runtime
    from .kernels import boxfilter

    if sigma_px <= 0:
        return theta
    runtime.ensure_init()
    m = mask_u8(mask)
    support = m if barrier is None else (m != 0) & ~np.asarray(barrier, dtype=bool)
    t = np.ascontiguousarray(theta, dtype=np.float32)
    h, w = t.shape
    wp = -(-2 * w // boxfilter.STRIP) * boxfilter.STRIP
    a = np.empty((h, wp), dtype=np.float32)
    b = np.empty((h, wp), dtype=np.float32)
    out = np.empty((h, w), dtype=np.float32)
    boxfilter.smooth_masked(t, m, mask_u8(support), box_width(sigma_px) // 2, a, b,
                            boxfilter.strips(a), boxfilter.strips(b), out, runtime.loop_rep(),
                            _image_width(image_width, w))
    return out


def creases(z: np.ndarray, mask: np.ndarray, *, resolution: float, angle_rad: float) -> np.ndarray:
    """C0 ridges and valleys: pixels where the slope angle jumps by more than angle_rad.

    The one-sided slopes towards the two neighbours along X (and along Y) are
    compared; where both neighbours are on the surface and their slope angles
    differ by more than ``angle_rad`` the pixel is a crease pixel. A crease
    between two pixel columns marks both, so the line is two pixels wide and
    separates the 8-connected islands on its two sides. The test runs in the
    derivatives' pass (``tpath.inclination.differentials``, Taichi
    ``tpath.kernels.stencil.derivatives``); numpy twin in ``tpath._reference``.
    """
    if not 0.0 < angle_rad < math.pi / 2:
        raise ValueError(f"angle_rad: expected in (0, pi/2), got {angle_rad}")
    return differentials(z, mask, resolution=resolution, crease_angle_rad=angle_rad).crease


def ball_creases(crease: np.ndarray, mask: np.ndarray, *, min_flank_px: float) -> np.ndarray:
    """The creases a ball sees: crease pixels between two flanks at least ``min_flank_px`` wide, (H, W) bool.

    crease : (H, W) bool, the pixel-scale creases (:func:`creases`); mask : (H, W) bool. The flanks are the
    8-connected islands of the surface between the crease lines; a flank's width is twice the largest distance
    of its pixels to a crease pixel (its inscribed circle). A crease pixel within 2.5 px (the crease line's
    two pixels) of a narrower flank is dropped: the facet edges of rough terrain, whose facets are smaller than
    the ball, are relief the ball rides over, not edges between two surfaces it machines apart. A C0 ridge
    between two wide flanks keeps all its pixels. ``min_flank_px <= 0`` returns ``crease`` itself.
    """
    cr = np.asarray(crease, dtype=bool)
    if min_flank_px <= 0 or not cr.any():
        return cr
    m = np.asarray(mask, dtype=bool)
    flank, _ = islands(np.where(m & ~cr, 0, -1).astype(np.int32))
    n = int(flank.max()) + 1
    if n == 0:
        return cr
    d = np.asarray(distance_field(cr), dtype=np.float32)
    inscribed = label_stats(flank, d, n).max  # (n,) px
    narrow = inscribed < 0.5 * float(min_flank_px)
    if not narrow.any():
        return cr
    rough = (flank >= 0) & narrow[np.maximum(flank, 0)]
    return cr & ~(distance_field(rough, within=4.0) <= 2.5)


def _islands(group_img: np.ndarray, barrier: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """8-connected islands of equal group: labels (H, W) int32 (-1 outside), each island's group and area.

    Pixels of ``barrier`` (creases) join no island here; each is then given
    the island of its nearest non-barrier pixel, so an island never reaches
    across a crease (the areas are then left to the caller: None).
    """
    if barrier is not None and barrier.any():
        lab, ig = islands(np.where(barrier, -1, group_img))
        if (lab >= 0).any():
            _d, nearest = nearest_seed(lab >= 0)
            fill = barrier & (group_img >= 0)
            lab[fill] = lab.reshape(-1)[nearest[fill]]
        return lab, ig, None
    return islands(group_img, with_area=True)


def _border_counts(labels: np.ndarray, n: int, small: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shared border (8-neighbour pixel pairs) between distinct labels, both ways: (a, b, count).

    Only the pairs that involve a ``small`` label (bool (n,)) are counted:
    merging never reads the border between two islands that are both large.
    The pixels of small islands are found once, and only their eight
    neighbours are looked at.
    """
    h, w = labels.shape
    flat = labels.reshape(-1)
    p = np.flatnonzero(small[np.maximum(flat, 0)] & (flat >= 0))  # pixels of small islands
    pi, pj = np.divmod(p, w)
    la = flat[p]
    pairs = []
    for di, dj in ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)):
        qi, qj = pi + di, pj + dj
        ok = (qi >= 0) & (qi < h) & (qj >= 0) & (qj < w)
        lb = np.full(p.shape, -1, dtype=flat.dtype)
        lb[ok] = flat[qi[ok] * w + qj[ok]]
        sel = (lb >= 0) & (lb != la)
        a, b = la[sel], lb[sel]
        pairs.append(np.stack([a, b], 1))
        big = ~small[b]  # the pair seen from the large side, which no small pixel scan gives
        pairs.append(np.stack([b[big], a[big]], 1))
    pr = np.concatenate(pairs).astype(np.int64) if pairs else np.zeros((0, 2), dtype=np.int64)
    if pr.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    code = pr[:, 0] * n + pr[:, 1]
    uniq, cnt = np.unique(code, return_counts=True)
    return uniq // n, uniq % n, cnt


def merge_small(labels: np.ndarray, island_group: np.ndarray, *, min_pixels: float,
                areas: np.ndarray | None = None, with_map: bool = False, owned: bool = False):
    """Merge islands smaller than min_pixels into the neighbour they share most border with.

    The shared borders are counted once over the image (8-neighbour pixel
    pairs); the merging then runs on the island adjacency graph, smallest
    island first: an island takes its best neighbour's id (most shared
    border, ties to the larger area, then the lower id), the neighbour
    inherits its area and borders, and a neighbour that is still small
    comes up again in its turn. An island still small with no neighbour (a piece of the surface apart from the
    rest, a scan's fragment) joins the region nearest to it across the gap, so a region may have several
    pieces; it stays alone only when no region is large enough. Returns the
    labels renumbered 0..n-1 (in order of the old ids) and each new label's
    group. ``areas`` : (n,) pixel count of each island when known (else
    counted here). ``with_map``: also return each old island's new label
    ((n,) int32, -1 for an island without pixels). ``owned``: ``labels`` is
    the caller's to give away, and comes back itself (no copy) when nothing merges.
    """
    import heapq

    labels = np.asarray(labels)
    n = int(island_group.shape[0])
    group = island_group.copy()
    if n == 0:
        return (labels.copy(), group, np.zeros(0, np.int32)) if with_map else (labels.copy(), group)
    if areas is None:
        areas = np.bincount(labels.reshape(-1) + 1, minlength=n + 1)[1:].astype(np.int64)  # (-1 -> bin 0)
    areas = np.asarray(areas, dtype=np.int64)
    small = (areas < min_pixels) & (areas > 0)
    if not small.any():  # nothing to merge: the islands are the regions
        out = labels if owned else labels.copy()
        return (out, group, np.arange(n, dtype=np.int32)) if with_map else (out, group)
    a, b, cnt = _border_counts(labels, n, small)
    adj: dict[int, dict[int, int]] = {}
    for x, y, c in zip(a.tolist(), b.tolist(), cnt.tolist()):  # one entry per adjacent island pair
        adj.setdefault(x, {})[y] = c
    area = areas.tolist()
    target = np.arange(n)
    heap = [(area[i], i) for i in np.nonzero(small)[0].tolist()]
    heapq.heapify(heap)
    while heap:
        ar, s_ = heapq.heappop(heap)
        if target[s_] != s_ or ar != area[s_] or area[s_] >= min_pixels:
            continue  # merged already, stale entry, or grown large enough
        nb = adj.get(s_, {})
        if not nb:
            continue
        t = min(nb, key=lambda u: (-nb[u], -area[u], u))
        target[s_] = t
        area[t] += area[s_]
        nt = adj.setdefault(t, {})
        nt.pop(s_, None)
        for u, c in nb.items():
            if u == t:
                continue
            nt[u] = nt.get(u, 0) + c
            nu = adj[u]
            nu.pop(s_, None)
            nu[t] = nu.get(t, 0) + c
        adj.pop(s_, None)
        if area[t] < min_pixels:
            heapq.heappush(heap, (area[t], t))
    target = _resolved(target)
    root_area = np.asarray(area, dtype=np.int64)[target]
    stray = (areas > 0) & (root_area < min_pixels)  # islands of a region still small: it had no neighbour
    if stray.any() and not stray[areas > 0].all():
        target = _join_nearest(labels, target, stray)
    return _renumber(labels, group, areas, target, with_map)


def _resolved(target: np.ndarray) -> np.ndarray:
    """Merge targets with chains (s -> t -> ...) resolved by pointer jumping."""
    for _ in range(64):
        nxt = target[target]
        if np.array_equal(nxt, target):
            break
        target = nxt
    return target


def _join_nearest(labels: np.ndarray, target: np.ndarray, stray: np.ndarray) -> np.ndarray:
    """Each region made only of ``stray`` islands ((n,) bool) joins the other region with the pixel nearest it."""
    flat = labels.reshape(-1)
    on = flat >= 0
    is_stray = np.zeros(flat.shape, dtype=bool)
    is_stray[on] = stray[flat[on]]
    d, nearest = nearest_seed((on & ~is_stray).reshape(labels.shape))
    d, nearest = d.reshape(-1), nearest.reshape(-1)
    p = np.flatnonzero(is_stray)
    root = target[flat[p]]
    order = np.lexsort((d[p], root))  # by stray region, then distance: the first of each is its nearest pixel
    first = np.ones(order.shape, dtype=bool)
    first[1:] = root[order][1:] != root[order][:-1]
    pick = p[order[first]]
    out = target.copy()
    out[target[flat[pick]]] = target[flat[nearest[pick]]]
    return out[target]


def _renumber(labels, group, areas, target, with_map: bool):
    """Labels renumbered 0..n-1 from each island's merge target (old id -> new id, in order of the old ids)."""
    n = target.shape[0]
    present = np.unique(target[areas > 0])
    remap = np.full(n, -1, dtype=np.int32)
    remap[present] = np.arange(present.shape[0], dtype=np.int32)
    island_region = np.where(areas > 0, remap[target], -1).astype(np.int32)
    lut = np.append(remap[target], np.int32(-1)).astype(np.int32)  # old id -> new id; index -1 -> -1
    if with_map:
        return lut[labels], group[present], island_region
    return lut[labels], group[present]


def _fold_mean(to: np.ndarray, count: np.ndarray, total: np.ndarray, n: int) -> np.ndarray:
    """(n,) mean per target of parts with these pixel counts and sums (NaN for a target with no pixel)."""
    c = np.bincount(to, weights=count, minlength=n)[:n]
    t = np.bincount(to, weights=total, minlength=n)[:n]
    return np.divide(t, c, out=np.full(n, np.nan), where=c > 0)


def projected_step_px(step_mm, theta_max_rad, resolution: float):
    """Eq. 8: the side step ds (mm, along the surface) projected into the image, sigma ds cos(theta_max), px."""
    return resolution * np.asarray(step_mm, dtype=np.float64) * np.cos(theta_max_rad)


def partition(
    theta: np.ndarray,
    mask: np.ndarray,
    *,
    epsilon: float,
    resolution: float,
    min_region_area_mm2: float,
    step_mm: float,
    crease: np.ndarray | None = None,
    nan_outside: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Partition the inclination image into machining regions.

    theta : (H, W) float32 rad; mask : (H, W) bool; nan_outside : theta is
    known to be NaN off the mask (as :func:`smooth_theta` makes it);
    epsilon : rad; resolution : px/mm; min_region_area_mm2 : mm^2;
    step_mm : side step ds (mm) of the CC curves;
    crease : (H, W) bool, optional: C0 ridge pixels (:func:`creases`) that
    no island may cross. The table's ranges, means and beta are those of
    ``theta`` itself (the smoothed inclination in the pipeline).

    Returns ``labels`` (H, W) int32 (region id, -1 outside) and the regions
    table (structured array of ``REGION_DTYPE``, ``n_curves`` left 0), with
    ``step_px = resolution * step_mm * cos(theta_max of the region)`` (Eq. 8).
    """
    mask = np.asarray(mask, dtype=bool)
    g, k = group_bins(theta, mask, epsilon=epsilon, nan_outside=nan_outside)
    islands, island_group, areas = _islands(g, crease)
    # one pass over the islands gives the statistics of the groups and of the regions, which are unions of
    # them (counts, minima and maxima exactly; the float64 sums of a group's or region's several islands
    # are added island by island, so a mean may differ from a direct sum in its last bit); with very many
    # islands (a noisy part) the per-island tables would outgrow two passes
    by_island = island_group.shape[0] <= ISLAND_STATS_MAX
    ist = label_stats(islands, theta, island_group.shape[0]) if by_island else None
    if ist is None or areas is None:  # (crease pixels joined the island of their nearest pixel, maybe of another group)
        means = label_stats(g, theta, k).mean if k else np.zeros(0)
    else:
        means = _fold_mean(island_group, ist.count, ist.total, k)
    min_px = float(min_region_area_mm2) * resolution**2
    labels, region_group, island_region = merge_small(islands, island_group, min_pixels=min_px, areas=areas,
                                                      with_map=True, owned=True)
    n = int(region_group.shape[0])
    table = np.zeros(n, dtype=REGION_DTYPE)
    if n == 0:
        return labels, table
    if ist is None:
        st = label_stats(labels, theta, n)
        cnt, tmin, tmax, tmean = st.count, st.min, st.max, st.mean
    else:
        on = island_region >= 0
        to = island_region[on]
        cnt = np.bincount(to, weights=ist.count[on], minlength=n).astype(np.int64)
        tmin = np.full(n, np.inf)
        tmax = np.full(n, -np.inf)
        np.minimum.at(tmin, to, ist.min[on])
        np.maximum.at(tmax, to, ist.max[on])
        tmean = _fold_mean(to, ist.count[on], ist.total[on], n)
    table["region_id"] = np.arange(n)
    table["group_id"] = region_group
    table["beta_rad"] = means[region_group]
    table["theta_min_rad"] = tmin
    table["theta_max_rad"] = tmax
    table["theta_mean_rad"] = tmean
    table["pixel_count"] = cnt
    table["area_mm2"] = cnt / resolution**2
    table["step_mm"] = step_mm
    table["step_px"] = projected_step_px(step_mm, tmax, resolution)
    return labels, table
