"""``tpath bench``: every stage timed against its established peer in the same run.

Each stage generates its own data, runs tpath's step and the peer's step on
the same input, alternating (tpath, peer, tpath, peer, ...) so that machine
noise hits both alike, and reports the medians, their ratio and how exact
each is:

============  ================================================  ==========================
stage         tpath                                             peer
============  ================================================  ==========================
zmap          ``tpath.zmap.rasterise`` of a wavy height-field   Embree ray casting (embreex
              mesh over 100 x 100 mm                            raw API, float32, scene
                                                                build included)
distance      ``tpath.distance.distance_field``                 ``edt`` (same threads),
                                                                scipy / OpenCV exact EDT
inclination   ``tpath.inclination.differentials`` (gradient,    OpenCV Sobel x, y and
              inclination and curvature in one pass)            magnitude
contours      ``tpath.contours.extract_levels``, all levels in  ``skimage.measure.
              one pass                                          find_contours``, per level
evaluation    the exact ball sweep (``tpath.verify.check``) of  the sampled-ball sweep (the
              the region path and both iso-planar paths; each   previous self), the numpy
              benchmark built and checked; each benchmark       twin on a window; the
              planned; the default plan; the drop-cutter's      pass-by-pass numpy planner;
              ball groups (tangent balls, chord samples)        the region path alone; the
                                                                same balls through lift_gouges
plan          ``tpath.plan`` of a paper-sized part; a fresh     the paper's 15 s (MATLAB)
              ``tpath plan`` process; peak memory at 4096^2
catalogue     ``tpath.batch.run_catalogue`` in parts per hour   the paper's 15 s per part
============  ================================================  ==========================

Ratios are ``peer time / tpath time`` (above 1: tpath is faster). The first
tpath call of a case is timed apart: ``compile_s`` = first call minus the warm
median (JIT compile, or loading it from the offline cache). Peers that are
not installed give a row with the note ``skipped: pip install tpath[bench]``.

Exactness: the Z-map against the float64 height of the mesh at every pixel
centre (computed in numpy from the grid, independent of both tools) and
against Embree; distances against scipy's exact EDT (px); gradients against
OpenCV on pixels whose 3 x 3 neighbourhood lies inside the mask (mm/mm);
contour vertices against ``find_contours`` (count and largest distance, px);
the exact sweep against its float64 numpy twin on a window of the image (mm),
and its scallop and gouge against the sampled sweep's.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

STAGES = ("zmap", "distance", "inclination", "contours", "evaluation", "plan", "catalogue")
SKIP_NOTE = "skipped: pip install tpath[bench]"
PAPER_PLAN_S = 15.0  # Xu & Li 2019: ~10 s image + ~5 s tool path for 5,000 facets (MATLAB, i7-7700)
PART_MM = 100.0

#: sizes per mode: quick (< ~1 min), default, full (minutes)
SIZES: dict[str, dict[str, Any]] = {
    "quick": dict(zmap_tris=(5_000, 50_000), zmap_sides=(512, 2048), edt_sides=(1024,), incl_sides=(2048,),
                  contour_side=1024, catalogue_parts=4, repeats=3, memory_side=None, process_runs=1),
    # catalogue_parts: the region-path run; the run with benchmarks and verification takes a third (min 4)
    "default": dict(zmap_tris=(5_000, 50_000, 500_000, 2_000_000), zmap_sides=(512, 2048, 4096),
                    edt_sides=(1024, 2048, 4096), incl_sides=(2048, 4096), contour_side=2048,
                    catalogue_parts=60, repeats=3, memory_side=4096, process_runs=3),
    "full": dict(zmap_tris=(5_000, 50_000, 500_000, 2_000_000), zmap_sides=(512, 2048, 4096),
                 edt_sides=(1024, 2048, 4096), incl_sides=(2048, 4096), contour_side=2048,
                 catalogue_parts=60, repeats=5, memory_side=4096, process_runs=3),
}
#: the default mode leaves out these (tris, side) Z-map cases (minutes of Embree); --full runs them
DEFAULT_SKIP_ZMAP = {(2_000_000, 4096)}


@dataclass
class Row:
    """One benchmark case.

    tpath_s, peer_s : median wall seconds (None when not run); ratio = peer_s / tpath_s;
    target : the goal in words; met : whether this run meets it (None: no target);
    error : largest error of tpath's result in ``error_unit``; exact : the exactness
    in words (tpath and peer); compile_s : tpath's first call minus its warm median;
    extra : stage-specific numbers (vertex counts, stage seconds, memory, ...).
    """

    stage: str
    case: str
    tpath_s: float | None
    peer: str
    peer_s: float | None = None
    ratio: float | None = None
    target: str = ""
    met: bool | None = None
    error: float | None = None
    error_unit: str = ""
    exact: str = ""
    compile_s: float | None = None
    note: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, (np.floating, np.integer)):
                return clean(v.item())
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            return v

        return clean(dataclasses.asdict(self))


# ----------------------------------------------------------------------------- timing


@dataclass
class Timing:
    first_s: float
    median_s: float
    times: list[float]
    result: Any = None  #: the first call's result
    last: Any = None  #: the last warm call's result

    @property
    def compile_s(self) -> float:
        return max(0.0, self.first_s - self.median_s)


def _once(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def timed(fn: Callable[[], Any], *, repeats: int = 3) -> Timing:
    """A first (warm-up) call, then the median of ``repeats`` calls; keeps the first call's result."""
    first, out = _once(fn)
    times, last = [], None
    for _ in range(max(1, repeats)):
        dt, last = _once(fn)
        times.append(dt)
    return Timing(first, statistics.median(times), times, out, last)


def paired(fn_a: Callable[[], Any], fn_b: Callable[[], Any] | None, *, repeats: int = 3,
           peer_repeats: int | None = None) -> tuple[Timing, Timing | None]:
    """Time two steps alternately (a, b, a, b, ...) after one warm-up call of each."""
    first_a, out_a = _once(fn_a)
    first_b, out_b = _once(fn_b) if fn_b is not None else (math.nan, None)
    ta: list[float] = []
    tb: list[float] = []
    nb = repeats if peer_repeats is None else peer_repeats
    for i in range(max(1, repeats)):
        ta.append(_once(fn_a)[0])
        if fn_b is not None and i < nb:
            tb.append(_once(fn_b)[0])
    a = Timing(first_a, statistics.median(ta), ta, out_a)
    b = Timing(first_b, statistics.median(tb) if tb else first_b, tb or [first_b], out_b) if fn_b is not None else None
    return a, b


def _ratio(peer_s: float | None, tpath_s: float | None) -> float | None:
    if peer_s is None or tpath_s is None or not tpath_s > 0 or not math.isfinite(peer_s):
        return None
    return peer_s / tpath_s


def _peer(name: str):
    """Import an optional peer; None when missing."""
    try:
        if name == "embreex":
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh

            return rtcore_scene, TriangleMesh
        if name == "edt":
            import edt

            return edt
        if name == "cv2":
            import cv2

            return cv2
    except ImportError:
        return None
    raise ValueError(name)


def _threads() -> int:
    from . import runtime

    return int(runtime.threads() or os.cpu_count() or 1)


# ----------------------------------------------------------------------------- data


def wavy_mesh(n_tris: int, *, seed: int = 0, size_mm: float = PART_MM):
    """A random wavy height-field mesh of about ``n_tris`` triangles over [0, size]^2 mm.

    A regular grid of n x n cells (n = round(sqrt(n_tris / 2))), each cut
    along a random diagonal; heights are a random sum of waves (5 to 25 mm).

    Returns (vertices (V, 3) float64 mm, faces (F, 3) int32, grid) where
    ``grid`` is what :func:`mesh_height` needs for the float64 truth.
    """
    n = max(1, int(round(math.sqrt(n_tris / 2.0))))
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, size_mm, n + 1)
    X, Y = np.meshgrid(x, x)
    Z = np.full_like(X, 15.0)
    for _ in range(4):
        kx, ky = rng.uniform(0.02, 0.25, 2) * rng.choice([-1, 1], 2)
        Z += rng.uniform(0.5, 2.5) * np.sin(kx * X + ky * Y + rng.uniform(0, 2 * np.pi))
    verts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    idx = np.arange((n + 1) * (n + 1), dtype=np.int64).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]  # (j, i), (j, i+1), (j+1, i+1), (j+1, i)
    diag = rng.random((n, n)) < 0.5  # True: diagonal a-c, else b-d
    t1 = np.where(diag[..., None], np.stack([a, b, c], -1), np.stack([a, b, d], -1))
    t2 = np.where(diag[..., None], np.stack([a, c, d], -1), np.stack([b, c, d], -1))
    faces = np.stack([t1, t2], axis=2).reshape(-1, 3).astype(np.int32)  # the two triangles of a cell together
    return verts, faces, {"n": n, "h": size_mm / n, "z": Z, "diag": diag}


def mesh_height(grid: dict, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Float64 height of a :func:`wavy_mesh` at points (x, y) mm: the truth a Z-map is checked against."""
    n, h, Z, diag = grid["n"], grid["h"], grid["z"], grid["diag"]
    fx, fy = np.asarray(x, np.float64) / h, np.asarray(y, np.float64) / h
    i = np.clip(np.floor(fx).astype(np.int64), 0, n - 1)
    j = np.clip(np.floor(fy).astype(np.int64), 0, n - 1)
    u, v = fx - i, fy - j
    za, zb, zc, zd = Z[j, i], Z[j, i + 1], Z[j + 1, i + 1], Z[j + 1, i]
    dg = diag[j, i]
    z_ac = np.where(u >= v, za + u * (zb - za) + v * (zc - zb), za + u * (zc - zd) + v * (zd - za))
    z_bd = np.where(u + v <= 1.0, za + u * (zb - za) + v * (zd - za), zc + (1 - u) * (zd - zc) + (1 - v) * (zb - zc))
    return np.where(dg, z_ac, z_bd)


def _field(side: int, seed: int):
    """A smooth random field on [0, 1]^2 sampled at side x side pixel centres."""
    rng = np.random.default_rng(seed)
    t = (np.arange(side) + 0.5) / side
    X, Y = np.meshgrid(t, t)
    f = np.zeros((side, side))
    for _ in range(5):
        kx, ky = rng.uniform(2, 9, 2) * rng.choice([-1, 1], 2)
        f += rng.uniform(0.3, 1.0) * np.sin(kx * X + ky * Y + rng.uniform(0, 2 * np.pi))
    return X, Y, f


def seed_image(side: int, kind: str, *, seed: int = 0) -> np.ndarray:
    """(side, side) bool seeds: ``"smooth"`` a band about 3 px wide along smooth level curves,
    ``"disks"`` 200 random filled disks (radius 1 to side/40 px)."""
    if kind == "smooth":
        _, _, f = _field(side, seed)
        gy, gx = np.gradient(f)
        return np.abs(f) < 1.5 * np.hypot(gx, gy)  # |f| / |grad f| < 1.5 px
    if kind == "disks":
        rng = np.random.default_rng(seed)
        out = np.zeros((side, side), bool)
        for cy, cx, r in zip(rng.uniform(0, side, 200), rng.uniform(0, side, 200), rng.uniform(1, side / 40, 200)):
            y0, y1 = max(0, int(cy - r)), min(side, int(cy + r) + 2)
            x0, x1 = max(0, int(cx - r)), min(side, int(cx + r) + 2)
            yy, xx = np.mgrid[y0:y1, x0:x1]
            out[y0:y1, x0:x1] |= (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r
        return out
    raise ValueError(f"seed kind: expected 'smooth' or 'disks', got {kind!r}")


def height_image(side: int, *, seed: int = 0):
    """A smooth Z-map over 100 x 100 mm: (z (H, W) float32 mm NaN outside, mask, resolution px/mm).

    The mask is an ellipse filling most of the image, so the stencil's
    border handling is exercised as on a real part."""
    X, Y, f = _field(side, seed)
    mask = ((X - 0.5) / 0.47) ** 2 + ((Y - 0.5) / 0.44) ** 2 <= 1.0
    z = (20.0 + 6.0 * f - 30.0 * ((X - 0.5) ** 2 + (Y - 0.5) ** 2)).astype(np.float32)
    z[~mask] = np.nan
    return z, mask, side / PART_MM


def paper_part(seed: int = 0, *, kind: str | None = None):
    """A paper-sized part (Xu & Li 2019, Fig. 18): 5,000 facets over 100 x 100 mm (51 x 51 grid).

    ``kind`` "convex", "concave" or "saddle" (default: by seed); seed > 0 varies the shape.
    """
    from .surface import Surface

    rng = np.random.default_rng(seed)
    kind = kind or ("convex", "concave", "saddle")[seed % 3]
    cx, cy = rng.uniform(-10, 10, 2) if seed else (8.0, -5.0)
    a, b = rng.uniform(80, 120, 2) if seed else (90.0, 110.0)
    t = rng.uniform(-1, 1) / 400 if seed else 1 / 400

    def fn(x, y):
        u, v = x - cx, y - cy
        if kind == "convex":
            return 70.0 - (u * u / a + v * v / b + t * x * y) - 1e-5 * x**3
        if kind == "concave":
            return 2.0 + u * u / (a + 10) + v * v / (b - 25) - t * x * y + 1e-5 * y**3
        return 30.0 + u * u / a - v * v / b + 0.8 * t * x * y

    return Surface.from_function(fn, (-50.0, 50.0), (-50.0, 50.0), 51, name=f"{kind}{seed}")


def region_only_config(**over):
    """Config of the paper's region path: iso-planar benchmarks and verification off."""
    from .config import Config

    kw = {"evaluation.benchmarks": False, "evaluation.verify": False}
    kw.update(over)
    return Config().replace(**kw)


# ----------------------------------------------------------------------------- stages


def bench_zmap(tris: Sequence[int], sides: Sequence[int], *, repeats: int, skip: set | None = None) -> list[Row]:
    """Z-map of wavy meshes vs Embree ray casting (scene build included, rays prepared outside the timing)."""
    from .zmap import rasterise

    emb = _peer("embreex")
    rows: list[Row] = []
    for n in tris:
        verts, faces, grid = wavy_mesh(n, seed=n)
        v32 = verts.astype(np.float32)
        for side in sides:
            if skip and (n, side) in skip:
                continue
            res = side / PART_MM
            case = f"{faces.shape[0]:,} tris, {side}²"
            xs = (np.arange(side) + 0.5) / res
            truth = mesh_height(grid, xs[None, :], xs[:, None])

            def ours():
                return rasterise(verts, faces, origin_mm=(0.0, 0.0), shape=(side, side), resolution=res)

            peer_fn = None
            if emb is not None:
                rtcore_scene, TriangleMesh = emb
                z_top = np.float32(verts[:, 2].max() + 1.0)
                X, Y = np.meshgrid(xs.astype(np.float32), xs.astype(np.float32))
                origins = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z_top, np.float32)], axis=1)
                dirs = np.zeros_like(origins)
                dirs[:, 2] = -1.0
                del X, Y

                def peer_fn():
                    scene = rtcore_scene.EmbreeScene()
                    TriangleMesh(scene, v32, faces)
                    t = scene.run(origins, dirs, query="DISTANCE")  # tfar; output=1 gives the same, slower
                    return (z_top - t).reshape(side, side), t.reshape(side, side) < 1e30

            big = side * side * n >= 2048 * 2048 * 2_000_000
            a, b = paired(ours, peer_fn, repeats=repeats, peer_repeats=1 if big else None)
            z, mask = a.result
            err = float(np.max(np.abs(z[mask] - truth[mask]))) if mask.any() else math.nan
            miss = int(mask.size - mask.sum())
            ulp = float(np.max(np.abs(z[mask] - truth[mask]) / np.spacing(np.abs(truth[mask]).astype(np.float32)))) if mask.any() else math.nan
            row = Row("zmap", case, a.median_s, "Embree ray casting (embreex, float32)", target=">= 10x at 2048² and up" if side >= 2048 else "",
                      error=err, error_unit="mm", compile_s=a.compile_s,
                      extra={"tris": int(faces.shape[0]), "side": side, "miss_px": miss, "err_ulp_f32": ulp})
            exact = f"tpath {err:.1e} mm ({ulp:.2f} f32 ulp), {miss} missed px"
            if b is not None:
                ze, me = b.result
                both = mask & me
                err_e = float(np.max(np.abs(ze[me] - truth[me]))) if me.any() else math.nan
                row.peer_s = b.median_s
                row.ratio = _ratio(b.median_s, a.median_s)
                exact += f"; Embree {err_e:.1e} mm, {int(me.size - me.sum())} missed px"
                row.extra.update(embree_err_mm=err_e, embree_miss_px=int(me.size - me.sum()),
                                 tpath_vs_embree_mm=float(np.max(np.abs(z[both] - ze[both]))) if both.any() else math.nan)
                if side >= 2048:
                    row.met = bool(row.ratio is not None and row.ratio >= 10.0 and miss == 0 and ulp <= 1.0)
                if big:
                    row.note = "Embree timed once"
            else:
                row.note = SKIP_NOTE
            row.exact = exact
            rows.append(row)
            log.info("zmap %s: tpath %.4f s, embree %s", case, a.median_s, row.peer_s)
    return rows


def bench_distance(sides: Sequence[int], *, repeats: int, kinds: Sequence[str] = ("smooth", "disks")) -> list[Row]:
    """Distance field vs edt (same threads), scipy and OpenCV exact EDTs.

    Error: largest |d - float32(scipy's exact EDT)| in px (0: the exact distance rounded once).
    """
    from scipy import ndimage

    from .distance import distance_field, resolve_method

    edt = _peer("edt")
    cv2 = _peer("cv2")
    th = _threads()
    method = resolve_method("auto")
    rows: list[Row] = []
    for side in sides:
        for kind in kinds:
            seeds = seed_image(side, kind, seed=side)
            inv = ~seeds
            inv8 = inv.astype(np.uint8)
            case = f"{side}², {kind}"
            truth = ndimage.distance_transform_edt(inv).astype(np.float32)  # exact, rounded once to float32

            def ours():
                return distance_field(seeds)

            def peer_edt():
                return edt.edt(inv8, black_border=False, parallel=th)

            a, b = paired(ours, peer_edt if edt is not None else None, repeats=repeats)
            err = float(np.max(np.abs(a.result - truth)))
            row = Row("distance", case, a.median_s, f"edt ({th} threads)", target=">= 1x edt, exact (CPU)",
                      error=err, error_unit="px", compile_s=a.compile_s, extra={"method": method, "side": side})
            exact = f"tpath {err:.2g} px"
            if b is not None:
                err_e = float(np.max(np.abs(b.result - truth)))
                row.peer_s, row.ratio = b.median_s, _ratio(b.median_s, a.median_s)
                row.met = bool(row.ratio >= 1.0 and (err == 0.0 or method != "exact"))
                exact += f"; edt {err_e:.2g} px"
            else:
                row.note = SKIP_NOTE
            row.exact = exact
            rows.append(row)
            # scipy (always there) and OpenCV: one row each, tpath's time from above
            ts = timed(lambda: ndimage.distance_transform_edt(inv), repeats=max(1, repeats - 1))
            rows.append(Row("distance", case, a.median_s, "scipy distance_transform_edt", ts.median_s,
                            _ratio(ts.median_s, a.median_s), error=err, error_unit="px", exact="scipy is the truth",
                            extra={"side": side}))
            if cv2 is not None:
                cv2.setNumThreads(th)
                tc = timed(lambda: cv2.distanceTransform(inv8, cv2.DIST_L2, cv2.DIST_MASK_PRECISE), repeats=repeats)
                err_c = float(np.max(np.abs(tc.result - truth)))
                rows.append(Row("distance", case, a.median_s, f"OpenCV distanceTransform PRECISE ({th} thr)", tc.median_s,
                                _ratio(tc.median_s, a.median_s), error=err, error_unit="px",
                                exact=f"OpenCV {err_c:.2g} px", extra={"side": side}))
            else:
                rows.append(Row("distance", case, a.median_s, "OpenCV distanceTransform", note=SKIP_NOTE))
    return rows


def _sobel64(z: np.ndarray, res: float) -> tuple[np.ndarray, np.ndarray]:
    """(gx, gy) by the Sobel stencil in float64 on the interior (edges NaN): the reference for both answers."""
    q = z.astype(np.float64)
    gx = np.full(q.shape, np.nan)
    gy = np.full(q.shape, np.nan)
    c = slice(1, -1)
    gx[c, c] = ((q[:-2, 2:] - q[:-2, :-2]) + 2.0 * (q[1:-1, 2:] - q[1:-1, :-2]) + (q[2:, 2:] - q[2:, :-2])) * res / 8.0
    gy[c, c] = ((q[2:, :-2] - q[:-2, :-2]) + 2.0 * (q[2:, 1:-1] - q[:-2, 1:-1]) + (q[2:, 2:] - q[:-2, 2:])) * res / 8.0
    return gx, gy


def bench_inclination(sides: Sequence[int], *, repeats: int) -> list[Row]:
    """Sobel gradient and inclination (with the curvature, in one masked pass) vs OpenCV Sobel x, y, magnitude + arctan.

    The peer makes the same inclination image: OpenCV's Sobel x and y and
    magnitude, then theta = arctan(|grad z|) (numpy; OpenCV has no elementwise
    arctan, and ``cv2.phase`` is only accurate to about 0.3 degrees). The
    peer's Sobel and magnitude alone are timed too and reported beside it.
    """
    from scipy import ndimage

    from .inclination import differentials

    cv2 = _peer("cv2")
    th = _threads()
    rows: list[Row] = []
    for side in sides:
        z, mask, res = height_image(side, seed=side)
        zf = np.where(mask, z, np.float32(0.0))  # OpenCV needs finite pixels (prepared outside the timing)
        case = f"{side}²"

        def ours():
            return differentials(z, mask, resolution=res)

        def sobel():
            gx = cv2.Sobel(zf, cv2.CV_32F, 1, 0, ksize=3, scale=res / 8.0)
            gy = cv2.Sobel(zf, cv2.CV_32F, 0, 1, ksize=3, scale=res / 8.0)
            return gx, gy, cv2.magnitude(gx, gy)

        def peer():
            gx, gy, mag = sobel()
            return gx, gy, np.arctan(mag)

        if cv2 is not None:
            cv2.setNumThreads(th)
        a, b = paired(ours, peer if cv2 is not None else None, repeats=repeats)
        row = Row("inclination", case, a.median_s, f"OpenCV Sobel x, y, magnitude ({th} thr) + numpy arctan",
                  compile_s=a.compile_s, target=">= 1x (issue title; no number set)", error_unit="mm/mm",
                  extra={"side": side})
        if b is not None:
            _a2, c = paired(ours, sobel, repeats=repeats)
            inner = ndimage.binary_erosion(mask, np.ones((3, 3), bool), border_value=0)
            d = a.result
            err = float(max(np.max(np.abs(d.gx[inner] - b.result[0][inner])), np.max(np.abs(d.gy[inner] - b.result[1][inner]))))
            err_t = float(np.max(np.abs(d.theta[inner] - b.result[2][inner])))
            row.peer_s, row.ratio, row.error = b.median_s, _ratio(b.median_s, a.median_s), err
            row.extra.update(peer_sobel_magnitude_s=c.median_s, ratio_sobel_magnitude=_ratio(c.median_s, a.median_s),
                             theta_error_rad=err_t)
            g64 = _sobel64(z, res)  # float64 Sobel of the same heights: the error of each float32 answer
            e_ours = float(max(np.max(np.abs(d.gx[inner] - g64[0][inner])), np.max(np.abs(d.gy[inner] - g64[1][inner]))))
            e_cv = float(max(np.max(np.abs(b.result[0][inner] - g64[0][inner])),
                             np.max(np.abs(b.result[1][inner] - g64[1][inner]))))
            row.extra.update(gradient_error_tpath=e_ours, gradient_error_opencv=e_cv)
            row.exact = (f"gradient error against float64: tpath {e_ours:.1e}, OpenCV {e_cv:.1e} mm/mm; "
                         f"largest difference from OpenCV inside: gradient {err:.1e} mm/mm, theta {err_t:.1e} rad; "
                         f"OpenCV's Sobel + magnitude alone {_fmt_t(c.median_s)} "
                         f"({_ratio(c.median_s, a.median_s):.2f}x); tpath also gives the curvature, masked borders")
            row.met = bool(row.ratio >= 1.0)
        else:
            row.note = SKIP_NOTE
        rows.append(row)
    return rows


def contour_region(side: int, *, seed: int = 0):
    """A one-region label image (a wavy blob, -1 outside) and its distance field to the region boundary (px)."""
    from .curves import region_field

    X, Y, f = _field(side, seed)
    r = np.hypot(X - 0.5, Y - 0.5)
    inside = r < 0.42 + 0.03 * f / 3.0
    labels = np.where(inside, 0, -1).astype(np.int32)
    return labels, region_field(labels)


def bench_contours(side: int, *, n_levels: int = 50, repeats: int) -> list[Row]:
    """All levels of a region in one pass vs one skimage find_contours call per level."""
    from scipy.spatial import cKDTree
    from skimage import measure

    from .contours import extract_levels

    labels, field = contour_region(side, seed=side)
    top = float(field.max())
    step = top / (n_levels + 1)
    levels = 0.5 * step + step * np.arange(n_levels)

    def ours():
        return extract_levels(field, labels, step_px=[step], offset_px=[0.5 * step], n_levels_max=n_levels, saddle="low")

    def peer():
        return [measure.find_contours(field, float(lv)) for lv in levels]

    a, b = paired(ours, peer, repeats=repeats)
    pl = a.result
    n_ours = int(pl.n_points + np.count_nonzero(pl.closed))  # find_contours repeats the first point of a loop
    sk = b.result
    n_sk = int(sum(c.shape[0] for cs in sk for c in cs))
    big = 1e6
    pts_sk = np.concatenate([np.c_[c, np.full(len(c), i * big)] for i, cs in enumerate(sk) for c in cs])
    lev_idx = np.repeat(pl.level_index, pl.count).astype(np.float64)
    pts_ours = np.c_[pl.points, lev_idx * big]
    d1 = cKDTree(pts_ours).query(pts_sk)[0].max()
    d2 = cKDTree(pts_sk).query(pts_ours)[0].max()
    err = float(max(d1, d2))
    ratio = _ratio(b.median_s, a.median_s)
    return [Row("contours", f"{side}², {n_levels} levels", a.median_s, "skimage find_contours, per level", b.median_s,
                ratio, target=">= 5x, sub-pixel", met=bool(ratio is not None and ratio >= 5.0 and err < 1e-6),
                error=err, error_unit="px", compile_s=a.compile_s,
                exact=f"vertices tpath {n_ours:,} / skimage {n_sk:,}; largest distance {err:.1e} px",
                extra={"vertices_tpath": n_ours, "vertices_skimage": n_sk, "curves": len(pl),
                       "per_level_skimage_s": b.median_s / n_levels})]


EVAL_PLAN_TARGET_S = 0.5  #: the default plan of a paper-sized part, warm
REGION_PLAN_TARGET_S = 0.25  #: the region path alone with the default (iso-scallop) spacing and its scallop loop
PAPER_SPACING_PLAN_TARGET_S = 0.15  #: the region path alone with the paper's spacing
EVAL_PLAN_TARGET_RATIO = 3.0  #: ... and at most this many times the region path alone
TWIN_WINDOW_PX = 160  #: side of the window where the sweep is held to its numpy twin


def _twin_error(zm, tp, radius: float) -> float:
    """Largest |kernel - twin| (mm) of the exact sweep on a TWIN_WINDOW_PX² window at the image centre."""
    from ._reference import capsule_sweep_reference
    from .verify import segments, sweep_segments

    h, w = zm.shape
    n = min(TWIN_WINDOW_PX, h, w)
    r0, c0 = (h - n) // 2, (w - n) // 2
    origin = (zm.origin_mm[0] + c0 / zm.resolution, zm.origin_mm[1] + r0 / zm.resolution)
    got = sweep_segments(segments(tp.center, tp.move, radius_mm=radius), radius_mm=radius, origin_mm=origin,
                         shape=(n, n), resolution=zm.resolution)
    want = capsule_sweep_reference(tp.center, tp.move, radius_mm=radius, origin_mm=origin, shape=(n, n),
                                   resolution=zm.resolution)
    if not np.array_equal(np.isnan(got), np.isnan(want)):
        return math.inf
    return float(np.nanmax(np.abs(got.astype(np.float64) - want), initial=0.0))


def bench_evaluation(*, repeats: int) -> list[Row]:
    """The evaluation of the default plan on a paper-sized part: the ball sweep of each path (exact
    capsules vs the sampled balls, the previous self), each iso-planar benchmark built and checked,
    and the whole default plan against the region path alone and against itself with the sampled sweep."""
    from .config import Config
    from .inclination import differentials
    from .isoplanar import isoplanar
    from .pipeline import plan
    from .verify import check

    rows: list[Row] = []
    s = paper_part(0)
    cfg = Config()
    balls_cfg = cfg.replace(**{"evaluation.sweep_method": "balls"})
    ref = plan(s, cfg)
    from .zmap import zmap

    zm = zmap(s, cfg.image.resolution_px_per_mm, cfg.image.margin_mm)
    diffs = differentials(zm.z, zm.mask, resolution=zm.resolution, crease_angle_rad=cfg.planner.crease_angle_rad)
    radius, h, step = cfg.tool.radius_mm, cfg.tool.scallop_mm, cfg.tool.step_mm
    paths = {"region path": ref.toolpath, **{f"iso-planar {k[-1].upper()}": b.toolpath for k, b in ref.benchmarks.items()}}
    for name, tp in paths.items():
        def run(method, tp=tp):
            return check(zm, tp, radius_mm=radius, scallop_mm=h, step_mm=step, gradient_xy=(diffs.gx, diffs.gy),
                         method=method)

        a, b = paired(lambda: run("capsules"), lambda: run("balls"), repeats=repeats)
        va, vb = a.result, b.result
        err = _twin_error(zm, tp, radius)
        rows.append(Row("verify", f"{name}: exact ball sweep, {va.n_segments:,} segments", a.median_s,
                        "balls 0.5 px apart (previous self)", b.median_s, _ratio(b.median_s, a.median_s),
                        target="<= 1e-4 mm vs the numpy twin", met=bool(err <= 1e-4), error=err, error_unit="mm",
                        compile_s=a.compile_s,
                        exact=f"scallop {va.max_scallop_mm:.5f} (balls {vb.max_scallop_mm:.5f}), gouge "
                              f"{va.max_gouge_mm:.5f} (balls {vb.max_gouge_mm:.5f}) mm; twin on a "
                              f"{min(TWIN_WINDOW_PX, *zm.shape)}² window",
                        extra={"scallop_mm": va.max_scallop_mm, "scallop_balls_mm": vb.max_scallop_mm,
                               "gouge_mm": va.max_gouge_mm, "gouge_balls_mm": vb.max_gouge_mm,
                               "n_balls_sampled": vb.n_balls}))
    rows += _loop_sweep_rows(s, cfg, zm, diffs, ref, repeats=repeats)
    rows += _drop_group_rows(zm, diffs, ref, cfg, repeats=repeats)
    step_all = float(np.min(ref.regions["step_mm"])) if len(ref.regions) else step
    for direction in ("x", "y"):
        def build(method, direction=direction):
            btp = isoplanar(zm, diffs, cfg, direction=direction, step_mm=step_all)
            return check(zm, btp, radius_mm=radius, scallop_mm=h, step_mm=step, gradient_xy=(diffs.gx, diffs.gy),
                         method=method)

        a, b = paired(lambda: build("capsules"), lambda: build("balls"), repeats=repeats)
        rows.append(Row("isoplanar", f"iso-planar {direction.upper()} built and checked", a.median_s,
                        "built, checked with balls (previous self)", b.median_s, _ratio(b.median_s, a.median_s),
                        compile_s=a.compile_s, exact=f"scallop {a.result.max_scallop_mm:.5f} mm"))
    rows += _isoplanar_plan_rows(zm, diffs, cfg, step_all, repeats=repeats)
    region_cfg = region_only_config()
    n = max(repeats, 7)
    a, r = paired(lambda: plan(s, cfg), lambda: plan(s, region_cfg), repeats=n)
    _, b = paired(lambda: None, lambda: plan(s, balls_cfg), repeats=max(1, repeats))
    times_ratio = a.median_s / r.median_s if r.median_s > 0 else math.inf
    stages_warm = json.loads(plan(s, cfg).provenance["stage_seconds_json"])
    rows.append(Row("plan", "default plan (region path, verification, both benchmarks with their checks)", a.median_s,
                    "the same with the sampled sweep (previous self)", b.median_s, _ratio(b.median_s, a.median_s),
                    target=f"<= {EVAL_PLAN_TARGET_S} s and <= {EVAL_PLAN_TARGET_RATIO:g}x the region path",
                    met=bool(a.median_s <= EVAL_PLAN_TARGET_S and times_ratio <= EVAL_PLAN_TARGET_RATIO),
                    compile_s=a.compile_s,
                    exact=f"{times_ratio:.2f}x the region path alone ({r.median_s * 1e3:.0f} ms, same run)",
                    extra={"region_only_s": r.median_s, "ratio_to_region": times_ratio,
                           "stage_seconds_warm": stages_warm}))
    return rows


def _drop_group_rows(zm, diffs, ref, cfg, *, repeats: int) -> list[Row]:
    """The drop-cutter's ball groups (``kernels.dropcutter``: a thread drops 4 x 4 pixels' tangent balls, or 16
    samples of a move, over one candidate list) against dropping the same balls one by one through
    ``tpath.gouge.lift_gouges``: the tangent balls of the whole mask (``tpath.reach.touched``) and the chord
    check of the default plan's region path (``chord_drop``, samples 0.5 px apart), with the same answers.
    (``drop`` itself groups 4 consecutive balls, a path's neighbours; here the pixels of a row.)"""
    from .arrays import run_offsets
    from .gouge import launch_drop, lift_gouges
    from .reach import touched
    from .toolpath import CUT, LINK

    rows: list[Row] = []
    R = cfg.tool.radius_mm
    tol = 1.0 / (zm.resolution ** 2 * R)
    iy, ix = np.nonzero(zm.mask)
    x, y = zm.xy_of(iy, ix)
    cc = np.stack([x, y, zm.z[iy, ix].astype(np.float64)], 1)
    n = np.stack([-diffs.gx[iy, ix].astype(np.float64), -diffs.gy[iy, ix].astype(np.float64), np.ones(iy.size)], 1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    ok = np.all(np.isfinite(n), axis=1)

    def alone():
        cc2, _, _ = lift_gouges(zm, cc[ok], n[ok], np.ones(int(ok.sum()), bool), radius_mm=R, tol_mm=tol)
        out = np.zeros(zm.mask.shape, bool)
        out[iy[ok], ix[ok]] = ~np.any(cc2 != cc[ok], axis=1)
        return out

    a, b = paired(lambda: touched(zm, (diffs.gx, diffs.gy), radius_mm=R, tol_mm=tol), alone, repeats=repeats)
    same = bool(np.array_equal(a.result[iy[ok], ix[ok]], b.result[iy[ok], ix[ok]]))
    rows.append(Row("verify", f"tangent balls of the whole mask ({iy.size:,} px), 4 x 4 pixels a group",
                    a.median_s, "the same balls through lift_gouges (drop kernel)", b.median_s, _ratio(b.median_s, a.median_s),
                    target="the same pixels", met=same, compile_s=a.compile_s,
                    exact=f"{int(a.result.sum()):,} pixels touched, {'the same' if same else 'NOT the same'}"))
    tp = ref.toolpath
    center = tp.cc + R * tp.normal
    seg = np.flatnonzero((tp.move[1:] == CUT) | (tp.move[1:] == LINK)) + 1
    pa, pd = np.ascontiguousarray(center[seg - 1]), np.ascontiguousarray(center[seg] - center[seg - 1])
    ns = np.maximum(np.ceil(np.linalg.norm(pd, axis=1) * zm.resolution / 0.5).astype(np.int64) - 1, 0)
    na, nb = np.ascontiguousarray(tp.normal[seg - 1]), np.ascontiguousarray(tp.normal[seg])
    ctol = 0.5 * cfg.planner.gouge_tolerance_mm

    def grouped():
        o, p = np.empty((seg.size, 3)), np.empty((seg.size, 2), np.int32)
        launch_drop("chord_drop", zm, (pa, pd, na, nb, ns, float(ctol)), R, (o, p))
        return o[:, 0]

    def samples():
        owner = np.repeat(np.arange(seg.size), ns)
        t = (run_offsets(ns) + 1) / (ns[owner] + 1.0)
        c = pa[owner] + t[:, None] * pd[owner]
        h = na[owner] + t[:, None] * (nb[owner] - na[owner])
        up = np.tile([0.0, 0.0, 1.0], (c.shape[0], 1))
        cc2, nrm, _ = lift_gouges(zm, c - R * up, up, np.ones(c.shape[0], bool), radius_mm=R, tol_mm=ctol, hint=h)
        depth = np.where(np.any(cc2 != c - R * up, axis=1), (cc2[:, 2] + R * nrm[:, 2]) - c[:, 2], -1.0)
        out = np.full(seg.size, -1.0)
        np.maximum.at(out, owner, depth)
        return out

    a, b = paired(grouped, samples, repeats=repeats)
    same = bool(np.array_equal(a.result, b.result))
    rows.append(Row("verify", f"chord check, region path ({seg.size:,} moves, {int(ns.sum()):,} samples), "
                    "16 samples a group", a.median_s, "the same balls through lift_gouges (drop kernel)", b.median_s,
                    _ratio(b.median_s, a.median_s), target="the same depths", met=same, compile_s=a.compile_s,
                    exact=f"{int((a.result > ctol).sum()):,} moves over tol, {'the same' if same else 'NOT the same'}"))
    return rows


def _isoplanar_plan_rows(zm, diffs, cfg, step_mm: float, *, repeats: int) -> list[Row]:
    """Each iso-planar benchmark planned (``tpath.isoplanar.isoplanar``: the row limits, samples and contact
    points in Taichi kernels, the rest vectorised over all passes) against its pass-by-pass numpy twin
    (``_reference.isoplanar_reference``, the previous self), alternating; both end in the same drop-cutter
    lift and chord check. Wall and CPU (``time.process_time``, all threads) medians; the paths must be the
    same bit for bit."""
    from ._reference import isoplanar_reference
    from .isoplanar import isoplanar

    rows: list[Row] = []
    for direction in ("x", "y"):
        cpu: dict[str, list[float]] = {"new": [], "twin": []}

        def run(fn, key, direction=direction):
            c0 = time.process_time()
            out = fn(zm, diffs, cfg, direction=direction, step_mm=step_mm)
            cpu[key].append(time.process_time() - c0)
            return out

        a, b = paired(lambda: run(isoplanar, "new"), lambda: run(isoplanar_reference, "twin"), repeats=max(repeats, 5))
        ta, tb = a.result, b.result
        same = all(np.array_equal(getattr(ta, k).view(np.uint8), getattr(tb, k).view(np.uint8))
                   for k in ("cc", "normal", "axis", "b_rad", "c_rad", "move", "curve_id")) and np.array_equal(
            ta.curves, tb.curves)
        cpu_new, cpu_twin = statistics.median(cpu["new"][1:]), statistics.median(cpu["twin"][1:])
        rows.append(Row("isoplanar", f"iso-planar {direction.upper()} planned ({len(ta.curves)} runs, "
                                     f"{ta.n_points:,} points)", a.median_s,
                        "pass-by-pass numpy twin (previous self)", b.median_s, _ratio(b.median_s, a.median_s),
                        target="the same path bit for bit", met=bool(same), compile_s=a.compile_s,
                        exact=f"{'same bits' if same else 'DIFFERENT paths'}; CPU {cpu_new * 1e3:.0f} vs "
                              f"{cpu_twin * 1e3:.0f} ms ({_fmt_ratio(_ratio(cpu_twin, cpu_new))}); both include "
                              f"the shared drop-cutter lift and chord check",
                        extra={"cpu_s": cpu_new, "peer_cpu_s": cpu_twin, "same_bits": bool(same)}))
    return rows


def _loop_sweep_rows(s, cfg, zm, diffs, ref, *, repeats: int) -> list[Row]:
    """The scallop loop's sweep: its last round's update of the kept sweep (``verify.PathSweep``) against
    sweeping the whole new path (the previous self), and the assessment of the image in one kernel pass
    against its numpy twin (``_reference.assess_reference``), on the region path of the default plan."""
    from ._reference import assess_reference
    from .pipeline import plan
    from .verify import PathSweep, assess, segments, sweep_segments

    rows: list[Row] = []
    radius, h, step = cfg.tool.radius_mm, cfg.tool.scallop_mm, cfg.tool.step_mm
    kw = dict(radius_mm=radius, origin_mm=zm.origin_mm, shape=zm.shape, resolution=zm.resolution)
    tp = ref.toolpath
    seg = segments(tp.center, tp.move, radius_mm=radius)
    rounds = int(ref.metrics.get("scallop_rounds", 0))
    if rounds > 0:
        # the path one round earlier: the same part planned with one round fewer
        prev = plan(s, cfg.replace(**{"planner.scallop_rounds": rounds - 1,
                                      "evaluation.verify": False, "evaluation.benchmarks": False})).toolpath
        prev_seg = segments(prev.center, prev.move, radius_mm=radius)

        def update():
            ps = PathSweep(zm, prev_seg, radius_mm=radius)  # (not timed: the loop has it from its last round)
            t0 = time.perf_counter()
            ps.update(seg)
            return time.perf_counter() - t0, ps

        upd = [update() for _ in range(max(1, repeats) + 1)]
        fresh = timed(lambda: sweep_segments(seg, **kw), repeats=repeats)
        t_upd = statistics.median([u[0] for u in upd[1:]])
        ps = upd[-1][1]
        same = bool(np.array_equal(ps.machined(), fresh.result, equal_nan=True))
        swept = ps.n_swept - prev_seg.shape[0]
        rows.append(Row("verify", f"scallop loop, last round ({rounds}): the kept sweep updated, {swept:,} of "
                        f"{seg.shape[0]:,} segments swept", t_upd, "the whole new path swept (previous self)",
                        fresh.median_s, _ratio(fresh.median_s, t_upd), target="the same image, bit for bit",
                        met=same, exact="bit for bit" if same else "differs",
                        extra={"segments_swept": swept, "segments": int(seg.shape[0])}))
    img = sweep_segments(seg, **kw)
    grad = (diffs.gx, diffs.gy)
    a, b = paired(lambda: assess(zm, img, scallop_mm=h, step_mm=step, gradient_xy=grad),
                  lambda: assess_reference(img, zm.z, zm.mask, assess(zm, img, scallop_mm=h, step_mm=step,
                                                                      gradient_xy=grad).interior, *grad),
                  repeats=repeats)
    same = a.result.max_scallop_mm == b.result["max_scallop_mm"] and np.array_equal(
        a.result.scallop.view(np.uint32), b.result["scallop"].view(np.uint32))
    rows.append(Row("verify", f"assessment of a sweep ({zm.shape[0]}x{zm.shape[1]} px): one kernel pass", a.median_s,
                    "numpy twin (whole-image passes)", b.median_s, _ratio(b.median_s, a.median_s),
                    target="the same numbers and image, bit for bit", met=bool(same),
                    exact="bit for bit" if same else "differs", compile_s=a.compile_s))
    return rows


def _write_stl(surface, path: Path) -> None:
    surface.mesh.export(str(path), file_type="stl")


def _child_env(threads: int | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("TI_SKIP_VERSION_CHECK", "ON")
    env.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")
    if threads:
        env["TPATH_THREADS"] = str(threads)
    return env


_MEM_CHILD = r"""
import json, sys, time
from tpath import runtime
from tpath.bench import paper_part, region_only_config
from tpath.pipeline import plan


def status(key):  # kB, this process only (ru_maxrss would carry the parent's peak across fork + exec)
    for line in open("/proc/self/status"):
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return -1


runtime.init(sys.argv[1], freeze_gc=True)
side = int(sys.argv[2])
s = paper_part(0)
cfg = region_only_config(**{"image.resolution_px_per_mm": side / 102.0})  # 100 mm part + 2 x 1 mm margin
plan(s, region_only_config())  # compile everything first
try:  # reset the peak (VmHWM) to the current RSS
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
    reset = True
except OSError:
    reset = False
rss0 = status("VmRSS")
t0 = time.perf_counter()
r = plan(s, cfg)
dt = time.perf_counter() - t0
print(json.dumps({"shape": list(r.image.zmap.shape), "rss0_kb": rss0, "hwm_kb": status("VmHWM"), "reset": reset,
                  "plan_s": dt, "stages": json.loads(r.provenance["stage_seconds_json"])}))
"""


def bench_plan(*, repeats: int, arch: str, process_runs: int = 3, memory_side: int | None = 4096) -> list[Row]:
    """tpath.plan of a paper-sized part (warm), a fresh ``tpath plan`` process, peak memory at memory_side²."""
    from .pipeline import plan

    rows: list[Row] = []
    s = paper_part(0)
    cfg = region_only_config()
    t = timed(lambda: plan(s, cfg), repeats=max(repeats, 11))  # a noisy step on a shared machine: more calls
    r = t.result
    stages = json.loads(r.provenance["stage_seconds_json"])
    warm = t.last  # stage seconds of a warm call
    stages_warm = json.loads(warm.provenance["stage_seconds_json"])
    ratio = _ratio(PAPER_PLAN_S, t.median_s)
    m = warm.metrics
    rows.append(Row("plan", f"paper part ({s.n_faces:,} facets, 100x100 mm, 10 px/mm, region path: {m['spacing']} "
                            f"spacing, scallop loop {'on' if cfg.planner.scallop_rounds else 'off'})", t.median_s,
                    "the paper (MATLAB, i7-7700)", PAPER_PLAN_S, ratio,
                    target=f"<= {REGION_PLAN_TARGET_S} s (>= {PAPER_PLAN_S / REGION_PLAN_TARGET_S:.0f}x)",
                    met=bool(t.median_s <= REGION_PLAN_TARGET_S), compile_s=t.compile_s,
                    exact=f"{m['n_regions']} regions, {m['n_curves']} curves ({m['supplementary_curves']} "
                          f"supplementary, {m['scallop_rounds']} rounds), {m['uncovered_area_mm2']:.2f} mm² uncovered; "
                          f"best of {len(t.times)}: {min(t.times) * 1e3:.0f} ms",
                    extra={"stage_seconds_warm": stages_warm, "stage_seconds_first": stages,
                           "image": list(r.image.zmap.shape)}))
    paper_cfg = region_only_config(**{"planner.spacing": "paper"})
    tp_ = timed(lambda: plan(s, paper_cfg), repeats=max(repeats, 11))
    rows.append(Row("plan", "paper part, region path: the paper's spacing (Eq. 8, no loop)", tp_.median_s,
                    "the paper (MATLAB, i7-7700)", PAPER_PLAN_S, _ratio(PAPER_PLAN_S, tp_.median_s),
                    target=f"<= {PAPER_SPACING_PLAN_TARGET_S} s (>= {PAPER_PLAN_S / PAPER_SPACING_PLAN_TARGET_S:.0f}x)",
                    met=bool(tp_.median_s <= PAPER_SPACING_PLAN_TARGET_S), compile_s=tp_.compile_s,
                    exact=f"{tp_.last.metrics['n_curves']} curves; best of {len(tp_.times)}: "
                          f"{min(tp_.times) * 1e3:.0f} ms"))
    with tempfile.TemporaryDirectory(prefix="tpath-bench-") as tmp:
        stl = Path(tmp) / "paper_part.stl"
        _write_stl(s, stl)
        cmd = [sys.executable, "-m", "tpath.cli", "plan", str(stl), "-o", str(Path(tmp) / "out.h5"), "--arch", arch,
               "--no-benchmarks", "--no-verify", "-q"]
        times = []
        ok = True
        for i in range(process_runs + 1):  # the first run warms the offline cache
            t0 = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True, env=_child_env())
            dt = time.perf_counter() - t0
            if p.returncode != 0:
                ok = False
                log.warning("tpath plan failed: %s", p.stderr.strip()[-400:])
                break
            if i:
                times.append(dt)
        if ok and times:
            med = statistics.median(times)
            rows.append(Row("plan", "fresh `tpath plan` process, warm offline cache", med, "the paper", PAPER_PLAN_S,
                            _ratio(PAPER_PLAN_S, med), target="<= 3 s", met=bool(med <= 3.0),
                            extra={"runs_s": times}))
        else:
            rows.append(Row("plan", "fresh `tpath plan` process", None, "the paper", note="tpath plan failed"))
        if memory_side:
            p = subprocess.run([sys.executable, "-c", _MEM_CHILD, arch, str(memory_side)], capture_output=True,
                               text=True, env=_child_env())
            if p.returncode == 0:
                m = json.loads(p.stdout.strip().splitlines()[-1])
                h, w = m["shape"]
                peak_mb = m["hwm_kb"] / 1024.0
                part_mb = max(0.0, (m["hwm_kb"] - m["rss0_kb"]) / 1024.0)
                bound_mb = 160.0 * h * w / 2**20  # 160 B per pixel
                rows.append(Row("plan", f"peak memory, one part at {h}x{w} px (region path)", m["plan_s"],
                                "bound: 160 B/px", target=f"<= {bound_mb:,.0f} MB above the process",
                                met=bool(part_mb <= bound_mb),
                                exact=f"peak RSS {peak_mb:,.0f} MB, {part_mb:,.0f} MB for the part "
                                      f"({part_mb * 2**20 / (h * w):.0f} B/px)",
                                note="" if m["reset"] else "peak not reset (no /proc/self/clear_refs): includes start-up",
                                extra={"peak_rss_mb": peak_mb, "part_mb": part_mb, "bytes_per_px": part_mb * 2**20 / (h * w),
                                       "stage_seconds": m["stages"]}))
            else:
                rows.append(Row("plan", f"peak memory at {memory_side}²", None, "", note=f"failed: {p.stderr.strip()[-200:]}"))
    return rows


CATALOGUE_TARGET_PPH = 10_000.0


def bench_catalogue(n_parts: int, *, arch: str) -> list[Row]:
    """Parts per hour of a catalogue of paper-sized parts: region path only, then with benchmarks and verification.

    Both are whole ``tpath run`` jobs (worker start-up, part files and the
    catalogue included). The region-path run plans ``n_parts`` parts (worker
    start-up is then a small share, as in a real catalogue); the run with
    benchmarks and verification, three times slower per part, plans the
    first third of them (at least 4).
    """
    from .batch import run_catalogue

    rows: list[Row] = []
    n_full = min(n_parts, max(4, n_parts // 3))
    with tempfile.TemporaryDirectory(prefix="tpath-bench-cat-") as tmp:
        roots = {n: Path(tmp) / f"parts-{n}" for n in sorted({n_parts, n_full})}
        for n, root in roots.items():
            root.mkdir()
            for i in range(n):
                _write_stl(paper_part(i + 1), root / f"part{i:03d}.stl")
        for label, n, cfg, target in (
            ("region path only", n_parts, region_only_config(), CATALOGUE_TARGET_PPH),
            ("with the defaults (iso-planar benchmarks and verification)", n_full,
             region_only_config(**{"evaluation.benchmarks": True, "evaluation.verify": True}), CATALOGUE_TARGET_PPH),
        ):
            out = Path(tmp) / f"out-{len(rows)}"
            summary = run_catalogue(roots[n], out, cfg, arch=arch, run_log=False, force=True, command="tpath bench")
            pph, ok = summary.parts_per_hour, summary.n_ok
            note = f"{summary.workers} workers x {summary.threads} threads, start-up included"
            paper_pph = 3600.0 / PAPER_PLAN_S
            rows.append(Row("catalogue", f"{n} paper-sized parts, {label}", summary.elapsed_s / n,
                            "the paper (15 s per part)", PAPER_PLAN_S, pph / paper_pph,
                            target=f">= {target:,.0f} parts/h" if target else "(parts/h reported)",
                            met=bool(pph >= target and ok == n) if target else None,
                            exact=f"{pph:,.0f} parts/h ({ok}/{n} ok)", note=note,
                            extra={"parts_per_hour": pph, "elapsed_s": summary.elapsed_s, "n_ok": ok}))
    return rows


# ----------------------------------------------------------------------------- driver


def environment() -> dict[str, Any]:
    """Arch, threads and versions, for the table header and the JSON."""
    from . import runtime

    env = {"arch": runtime.arch(), "threads": runtime.threads(), "cpu_count": os.cpu_count(),
           "taichi": runtime.taichi_version(), "numpy": np.__version__, "python": platform.python_version(),
           "machine": platform.machine(), "cpu": _cpu_name()}
    for name in ("embreex", "edt", "cv2", "scipy", "skimage"):
        try:
            mod = __import__(name)
            env[name] = getattr(mod, "__version__", "installed")
        except ImportError:
            env[name] = None
    return env


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def run_bench(
    *,
    quick: bool = False,
    full: bool = False,
    stages: Sequence[str] | None = None,
    arch: str = "cpu",
    zmap_tris: Sequence[int] | None = None,
    zmap_sides: Sequence[int] | None = None,
    edt_sides: Sequence[int] | None = None,
    incl_sides: Sequence[int] | None = None,
    contour_side: int | None = None,
    contour_levels: int = 50,
    catalogue_parts: int | None = None,
    memory_side: int | None | bool = True,
    process_runs: int | None = None,
    repeats: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[Row]:
    """Run the benchmark and return its rows (see the module docstring).

    quick: small sizes only (about a minute); full: every size, 2M triangles
    at 4096² included (minutes). Explicit sizes override the mode's.
    stages: a subset of :data:`STAGES` (default all). arch: Taichi arch.
    memory_side: True = the mode's, None/False = skip the peak-memory child.
    """
    from . import runtime

    runtime.init(arch, freeze_gc=True)  # the bench's own process, as a batch worker
    mode = "full" if full else "quick" if quick else "default"
    cfg = dict(SIZES[mode])
    for k, v in (("zmap_tris", zmap_tris), ("zmap_sides", zmap_sides), ("edt_sides", edt_sides),
                 ("incl_sides", incl_sides), ("contour_side", contour_side), ("catalogue_parts", catalogue_parts),
                 ("repeats", repeats), ("process_runs", process_runs)):
        if v is not None:
            cfg[k] = v
    if memory_side is not True:
        cfg["memory_side"] = memory_side or None
    todo = list(stages) if stages else list(STAGES)
    bad = [s for s in todo if s not in STAGES]
    if bad:
        from .errors import ConfigError

        raise ConfigError(f"stage: expected some of {', '.join(STAGES)}, got {', '.join(bad)}")
    rep = int(cfg["repeats"])
    rows: list[Row] = []
    for st in STAGES:
        if st not in todo:
            continue
        if progress:
            progress(st)
        t0 = time.perf_counter()
        if st == "zmap":
            rows += bench_zmap(cfg["zmap_tris"], cfg["zmap_sides"], repeats=rep,
                               skip=DEFAULT_SKIP_ZMAP if mode == "default" and zmap_tris is None else None)
        elif st == "distance":
            rows += bench_distance(cfg["edt_sides"], repeats=rep)
        elif st == "inclination":
            rows += bench_inclination(cfg["incl_sides"], repeats=max(rep, 5))
        elif st == "contours":
            rows += bench_contours(int(cfg["contour_side"]), n_levels=contour_levels, repeats=rep)
        elif st == "evaluation":
            rows += bench_evaluation(repeats=rep)
        elif st == "plan":
            rows += bench_plan(repeats=rep, arch=arch, process_runs=int(cfg["process_runs"]),
                               memory_side=cfg["memory_side"])
        elif st == "catalogue":
            rows += bench_catalogue(int(cfg["catalogue_parts"]), arch=arch)
        log.info("bench stage %s: %.1f s", st, time.perf_counter() - t0)
    return rows


def _fmt_t(s: float | None) -> str:
    if s is None or not math.isfinite(s):
        return "-"
    if s < 1e-3:
        return f"{s * 1e6:.0f} µs"
    if s < 1.0:
        return f"{s * 1e3:.1f} ms"
    return f"{s:.2f} s"


def _fmt_ratio(r: float | None) -> str:
    return "-" if r is None or not math.isfinite(r) else (f"{r:.0f}x" if r >= 100 else f"{r:.1f}x" if r >= 10 else f"{r:.2f}x")


def _met(m: bool | None) -> str:
    return "" if m is None else ("yes" if m else "NO")


def table_rows(rows: Sequence[Row]) -> list[list[str]]:
    out = []
    for r in rows:
        note = "; ".join(x for x in (r.exact, r.note) if x)
        out.append([r.stage, r.case, _fmt_t(r.tpath_s), _fmt_t(r.compile_s), r.peer, _fmt_t(r.peer_s), _fmt_ratio(r.ratio),
                    r.target, _met(r.met), note])
    return out


HEADERS = ["stage", "case", "tpath", "compile", "peer", "peer time", "ratio", "target", "met", "exactness / notes"]


def header_line(env: dict[str, Any] | None = None) -> str:
    env = env or environment()
    peers = ", ".join(f"{k} {v}" if v else f"{k} missing" for k, v in env.items() if k in ("embreex", "edt", "cv2", "scipy", "skimage"))
    return (f"tpath bench: arch {env['arch']}, {env['threads']} Taichi threads ({env['cpu_count']} cores, {env['cpu']}), "
            f"taichi {env['taichi']}, numpy {env['numpy']}, python {env['python']}; {peers}. "
            f"Times are medians; ratio = peer / tpath; compile = tpath's first call minus its warm median.")


def format_table(rows: Sequence[Row], *, env: dict[str, Any] | None = None, markdown: bool = False) -> str:
    """The rows as a plain-text (or Markdown) table with the environment line above and plan stage seconds below."""
    body = table_rows(rows)
    lines = [header_line(env), ""]
    if markdown:
        lines.append("| " + " | ".join(HEADERS) + " |")
        lines.append("|" + "|".join("---" for _ in HEADERS) + "|")
        lines += ["| " + " | ".join(c.replace("|", "/") for c in r) + " |" for r in body]
    else:
        widths = [max(len(h), *(len(r[i]) for r in body)) if body else len(h) for i, h in enumerate(HEADERS)]
        widths[-1] = len(HEADERS[-1])
        fmt = "  ".join(f"{{:<{w}}}" for w in widths)
        lines.append(fmt.format(*HEADERS).rstrip())
        lines.append("  ".join("-" * w for w in widths))
        lines += [fmt.format(*r).rstrip() for r in body]
    for r in rows:
        st = r.extra.get("stage_seconds_warm") or r.extra.get("stage_seconds")
        if r.stage == "plan" and st:
            lines.append("")
            lines.append(f"plan stages ({r.case}): " + ", ".join(f"{k} {_fmt_t(v)}" for k, v in st.items()))
    return "\n".join(lines)


def rich_table(rows: Sequence[Row], *, env: dict[str, Any] | None = None):
    """The rows as a :class:`rich.table.Table`."""
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=escape(header_line(env)), title_justify="left", show_lines=False)
    for h in HEADERS:
        t.add_column(h, overflow="fold", justify="right" if h in ("tpath", "compile", "peer time", "ratio") else "left")
    for r, cells in zip(rows, table_rows(rows)):
        cells = [escape(c) for c in cells]  # notes hold literal brackets ("pip install tpath[bench]")
        style = None if r.met is None else ("green" if r.met else "red")
        cells[8] = f"[{style}]{cells[8]}[/]" if style else cells[8]
        t.add_row(*cells)
    return t


def write_json(path: Path | str, rows: Sequence[Row], *, env: dict[str, Any] | None = None) -> None:
    """Write the rows (and the environment) as JSON."""
    data = {"environment": env or environment(), "rows": [r.to_json() for r in rows]}
    Path(path).write_text(json.dumps(data, indent=2, default=str) + "\n", encoding="utf-8")


def peak_rss_mb() -> float:
    """This process's peak resident set size, MB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
