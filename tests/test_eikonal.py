"""The surface eikonal field of the iso-scallop spacing against closed forms, and its numpy twin."""

import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import pytest

from tpath import eikonal
from tpath.config import Config
from tpath.errors import ConfigError
from tpath.stepover import step_mm


def eikonal_reference(labels, seed, u0, gx, gy, slowness, *, cycles=40, tol=1e-5):
    """numpy twin of ``kernels.eikonal.sweep_regions``: the same Gauss-Seidel sweeps, pixel by pixel."""
    h, w = labels.shape
    u = np.where(seed, u0, np.inf).astype(np.float64)
    dirs = [(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)]

    def norm(e, g):
        s = g[0] * e[1] + g[1] * e[0]
        return np.sqrt(e[0] ** 2 + e[1] ** 2 + s * s)

    def solve(i, j):
        g = (float(gx[i, j]), float(gy[i, j]))
        f = float(slowness[i, j])
        vals = []
        for dr, dc in dirs:
            ni, nj = i + dr, j + dc
            ok = 0 <= ni < h and 0 <= nj < w and labels[ni, nj] == labels[i, j]
            vals.append(float(np.float32(u[ni, nj])) if ok else np.inf)
        best = np.inf
        for k in range(8):
            if vals[k] < np.inf:
                best = min(best, vals[k] + f * norm(dirs[k], g))
                k2 = (k + 1) % 8
                if vals[k2] < np.inf:
                    lam = np.linspace(1e-4, 1 - 1e-4, 2001)
                    e = (lam * dirs[k][0] + (1 - lam) * dirs[k2][0], lam * dirs[k][1] + (1 - lam) * dirs[k2][1])
                    best = min(best, float(np.min(lam * vals[k] + (1 - lam) * vals[k2] + f * norm(e, g))))
        return best

    for _ in range(cycles):
        change = 0.0
        for s in range(4):
            for a in range(h):
                i = a if s % 2 == 0 else h - 1 - a
                for b in range(w):
                    j = b if s < 2 else w - 1 - b
                    if labels[i, j] >= 0 and not seed[i, j]:
                        v = solve(i, j)
                        if v < u[i, j]:
                            change = max(change, u[i, j] - v) if np.isfinite(u[i, j]) else np.inf
                            u[i, j] = float(np.float32(v))
        if change <= tol:
            break
    return u


def _grid(h, w, res):
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    return rows, cols, (cols + 0.5) / res, (rows + 0.5) / res


def test_kernel_matches_numpy_twin():
    rng = np.random.default_rng(3)
    h, w = 14, 17
    labels = np.zeros((h, w), np.int32)
    labels[:, 9:] = 1
    labels[5:8, 3:6] = -1
    seed = np.zeros((h, w), bool)
    seed[0, :] = seed[:, 0] = seed[:, 9] = True
    u0 = np.where(seed, rng.uniform(0, 0.5, (h, w)), 0).astype(np.float32)
    gx = rng.uniform(-1, 1, (h, w)).astype(np.float32)
    gy = rng.uniform(-1, 1, (h, w)).astype(np.float32)
    slow = rng.uniform(0.5, 1.5, (h, w)).astype(np.float32)
    u, cycles = eikonal.solve(labels, seed, u0, gx, gy, slow, 2)
    ref = eikonal_reference(labels, seed, u0, gx, gy, slow)
    inside = labels >= 0
    assert np.all(cycles >= 1)
    # the twin minimises the triangles on a grid of 2001 points: agreement to its resolution
    assert np.allclose(u[inside], ref[inside], rtol=0, atol=2e-3)
    assert np.array_equal(u[~inside], np.zeros((h, w), np.float32)[~inside] + u0[~inside])


@pytest.mark.parametrize("slope", [0.0, 0.6, 1.5])
def test_solver_on_a_tilted_plane_is_the_surface_distance(slope):
    # z = slope x: from the column x = 0 the surface distance is sqrt(1 + slope^2) dx, from the row y = 0 it is dy,
    # from a point it is the metric norm sqrt(dx^2 (1 + slope^2) + dy^2)
    h = w = 61
    rows, cols, _, _ = _grid(h, w, 1.0)
    lab = np.zeros((h, w), np.int32)
    gx = np.full((h, w), slope, np.float32)
    gy = np.zeros((h, w), np.float32)
    one = np.ones((h, w), np.float32)
    zero = np.zeros((h, w), np.float32)
    for seed, exact, tol in (
        (cols == 0, np.sqrt(1 + slope**2) * cols, 1e-4),
        (rows == 0, rows, 1e-4),
        ((rows == 30) & (cols == 30), np.sqrt((cols - 30) ** 2 * (1 + slope**2) + (rows - 30) ** 2), None),
    ):
        u, _ = eikonal.solve(lab, seed, zero, gx, gy, one, 1)
        if tol is None:  # first order from a point source: the error grows with the log of the distance
            assert np.max(np.abs(u - exact)) < 0.75  # px, out to 40 px and more
        else:
            assert np.max(np.abs(u - exact)) < tol * max(1.0, exact.max())


def test_scallop_field_tilted_plane_counts_steps_along_the_surface():
    # a tilted plane z = a x on a square region: u = (surface distance to the square's edge) / w, w the flat step
    res, a, n = 10.0, 0.7, 400
    rows, cols, x, y = _grid(n, n, res)
    z = (a * x).astype(np.float32)
    gx = np.full((n, n), a, np.float32)
    gy = np.zeros((n, n), np.float32)
    lab = np.zeros((n, n), np.int32)
    lab[[0, -1], :] = -1
    lab[:, [0, -1]] = -1
    sf = eikonal.scallop_field(z, gx, gy, lab, 1, np.zeros((n, n), np.float32), resolution=res, radius_mm=2.0,
                               scallop_mm=0.25)
    assert sf.step_px == pytest.approx(step_mm(2.0, 0.25) * res)
    w = eikonal.STEP_MARGIN * step_mm(2.0, 0.25)
    u = sf.field / sf.step_px
    # the edge lies half a pixel beyond the outermost region pixels
    ex = np.minimum.reduce([np.sqrt(1 + a * a) * (cols - 0.5), np.sqrt(1 + a * a) * (n - 1.5 - cols),
                            rows - 0.5, n - 1.5 - rows]) / res / w
    inside = lab >= 0
    err = (u - ex)[inside]
    # the chord runs to the nearest edge pixel in XY, which near a corner of the square can be the edge
    # across the slope: u is then too high there (curves nearer the edge, the safe side), never too low
    assert err.min() > -0.07  # (the coarse solve's bilinear interpolation at the medial axis' ridge)
    assert np.percentile(np.abs(err), 99) < 0.03  # in steps: 3 % of a step, about 0.06 mm
    # along the edges, away from the corners, the first curve's band (u < 1) is the exact chord
    near = inside & (ex < 0.9) & (np.minimum(rows, n - 1 - rows) > 40)
    # (to the half pixel added in XY, not along the slope: 0.5 px (sqrt(1 + a^2) - 1) / w = 0.006 step)
    assert np.abs(u - ex)[near].max() < 0.007


def test_scallop_field_spherical_cap_is_the_geodesic_arc():
    # a spherical cap of radius rho seen from above: u from the cap's rim is the geodesic (arc) length / w;
    # concave side (a bowl) so the local step stays the flat one
    res, rho, r_cap = 10.0, 30.0, 18.0
    n = int(2 * r_cap * res) + 20
    rows, cols, x, y = _grid(n, n, res)
    cx = cy = n / (2 * res)
    rr = np.hypot(x - cx, y - cy)
    inside = rr < r_cap
    zz = rho - np.sqrt(np.maximum(rho**2 - rr**2, 0))  # bowl
    z = np.where(inside, zz, np.nan).astype(np.float32)
    with np.errstate(invalid="ignore", divide="ignore"):
        dzdr = rr / np.sqrt(rho**2 - rr**2)
        gx = np.where(inside, dzdr * (x - cx) / np.maximum(rr, 1e-12), np.nan).astype(np.float32)
        gy = np.where(inside, dzdr * (y - cy) / np.maximum(rr, 1e-12), np.nan).astype(np.float32)
    lab = np.where(inside, 0, -1).astype(np.int32)
    sf = eikonal.scallop_field(z, gx, gy, lab, 1, np.zeros((n, n), np.float32), resolution=res, radius_mm=2.0,
                               scallop_mm=0.25)
    w = eikonal.STEP_MARGIN * step_mm(2.0, 0.25)
    u = sf.field / sf.step_px
    # geodesic from the rim: rho (asin(r_cap / rho) - asin(r / rho)); the rim of the pixel mask is within a pixel
    arc = rho * (np.arcsin(r_cap / rho) - np.arcsin(np.minimum(rr, r_cap) / rho)) / w
    err = (u - arc)[inside & (arc > 0.2)]
    # the boundary pixels of a pixelated circle (Roberts cross) lie up to 1.4 px inside the rim, so u runs
    # about a pixel (0.05 step) short of the arc; the rest is the first-order error
    assert err.max() < 0.02
    assert err.min() > -0.17
    assert np.median(np.abs(err)) < 0.07


def test_scallop_field_cylinder_is_the_arc_and_convex_steps_are_shorter():
    # a convex cylinder z = sqrt(rho^2 - x^2) along y, region = |x| < X: u = arc length from the edges / w(kappa),
    # w the exact circle-geometry step for the cylinder's curvature 1/rho
    res, rho, half = 10.0, 20.0, 14.0
    n = int(2 * half * res) + 10
    rows, cols, x, y = _grid(n, n, res)
    xc = x - n / (2 * res)
    inside = (np.abs(xc) < half) & (rows > 2) & (rows < n - 3)
    z = np.sqrt(rho**2 - np.minimum(xc**2, rho**2 * 0.99)).astype(np.float32)
    gx = (-xc / z).astype(np.float32)
    gy = np.zeros((n, n), np.float32)
    lab = np.where(inside, 0, -1).astype(np.int32)
    kappa = np.full((n, n), 1.0 / rho, np.float32)
    sf = eikonal.scallop_field(z, gx, gy, lab, 1, kappa, resolution=res, radius_mm=2.0, scallop_mm=0.25)
    w = eikonal.STEP_MARGIN * step_mm(2.0, 0.25, 1.0 / rho)
    assert step_mm(2.0, 0.25, 1.0 / rho) < step_mm(2.0, 0.25)
    u = sf.field / sf.step_px  # in local steps w
    x_edge = np.abs(xc[inside]).max() + 0.5 / res
    arc = rho * (np.arcsin(x_edge / rho) - np.arcsin(np.abs(xc) / rho)) / w
    # away from the ends in y: rows within 4 mm of the middle, within 8 mm of the edges in x (the ends are 10 mm off)
    mid = inside & (np.abs(rows - n // 2) < 40) & (np.abs(xc) > half - 8.0)
    assert np.abs(u - arc)[mid].max() < 0.03


def test_local_steps_is_step_mm():
    k = np.array([0.0, 0.01, 0.1, 0.5, 3.0])
    assert np.allclose(eikonal.local_steps(k, radius_mm=2.0, scallop_mm=0.25),
                       [step_mm(2.0, 0.25, v) for v in k], rtol=1e-6)


def test_spacing_config():
    assert Config().planner.spacing in ("paper", "iso-scallop")
    with pytest.raises(ConfigError, match="planner.spacing"):
        dataclasses.replace(Config().planner, spacing="tight")
    with pytest.raises(ConfigError, match="planner.scallop_rounds"):
        dataclasses.replace(Config().planner, scallop_rounds=-1)


def _hash(tp):
    return hashlib.sha256(np.ascontiguousarray(tp.cc).tobytes() + np.ascontiguousarray(tp.axis).tobytes()
                          + tp.move.tobytes()).hexdigest()


def test_paper_spacing_is_todays_path():
    # the tool path of the bundled convex part with spacing = "paper", as it was before the iso-scallop spacing
    # (its curves and linking), thinned to the planner's tolerances and chord-refined as every path now is
    # (samples every half pixel, every eighth beside steep slopes and edges); the side step's formula without
    # cancellation (tpath.stepover.step_mm) moved its points by 1.3e-10 mm at most, the same points and moves
    from tpath.pipeline import plan
    from tpath.surface import load

    c = Config()
    cfg = dataclasses.replace(c, planner=dataclasses.replace(c.planner, spacing="paper"),
                              evaluation=dataclasses.replace(c.evaluation, verify=False, benchmarks=False))
    r = plan(load(Path(__file__).resolve().parents[1] / "datasets" / "convex.stl", name="convex"), cfg)
    assert _hash(r.toolpath) == "442d2aa6e9a73dffc1700414278b9251b618bdae21d278b0ca610a797100298c"
    assert r.metrics["spacing"] == "paper" and r.metrics["scallop_rounds"] == 0


def test_scallop_loop_brings_the_swept_scallop_within_h():
    # the bundled concave part at 5 px/mm: without the loop the iso-scallop curves leave more than h at the
    # level sets' corners and region boundaries; the loop's supplementary curves bring the independent
    # check (evaluation.verify) within h, and it runs with verify off too
    from tpath.pipeline import plan
    from tpath.surface import load

    c = Config()
    s = load(Path(__file__).resolve().parents[1] / "datasets" / "concave.stl", name="concave")
    h = c.tool.scallop_mm
    out = {}
    for rounds in (0, 3):
        cfg = dataclasses.replace(c, planner=dataclasses.replace(c.planner, spacing="iso-scallop", scallop_rounds=rounds),
                                  image=dataclasses.replace(c.image, resolution_px_per_mm=5.0),
                                  evaluation=dataclasses.replace(c.evaluation, benchmarks=False))
        out[rounds] = plan(s, cfg)
    assert out[0].metrics["max_scallop_mm"] > h
    assert out[0].metrics["scallop_rounds"] == 0 and out[0].metrics["supplementary_curves"] == 0
    m = out[3].metrics
    assert m["spacing"] == "iso-scallop"
    assert 1 <= m["scallop_rounds"] <= 3 and m["supplementary_curves"] > 0
    assert m["max_scallop_mm"] <= h
    assert m["max_gouge_mm"] < 0.01
    assert not any("above h" in w for w in out[3].warnings)
    # the verification reuses the loop's last sweep of the final path: the same image and numbers as a
    # fresh check of that path on the part's own (SPEC-sized) Z-map
    from tpath.inclination import differentials
    from tpath.verify import check
    from tpath.zmap import ZMap

    im = out[3].image
    zm = ZMap(z=im.zmap, mask=im.mask, origin_mm=im.origin_mm, resolution=im.resolution_px_per_mm,
              margin_mm=im.margin_mm)
    d = differentials(np.ascontiguousarray(im.zmap), np.ascontiguousarray(im.mask), resolution=zm.resolution)
    v = check(zm, out[3].toolpath, radius_mm=c.tool.radius_mm, scallop_mm=h, step_mm=c.tool.step_mm,
              gradient_xy=(d.gx, d.gy))
    assert np.array_equal(v.scallop, out[3].scallop, equal_nan=True)
    assert (v.max_scallop_mm, v.max_gouge_mm) == (m["max_scallop_mm"], m["max_gouge_mm"])


def test_locked_sweeps_are_the_plain_sweeps_bit_for_bit():
    # locking skips only evaluations whose inputs did not change: the same field and cycles on random
    # regions, metrics and slownesses, and on a region pixel-for-pixel like a part's
    rng = np.random.default_rng(11)
    for trial in range(4):
        h, w = 40 + 7 * trial, 53
        labels = (np.add.outer(np.arange(h) // (9 + trial), np.arange(w) // 13) % 3).astype(np.int32)
        labels[rng.random((h, w)) < 0.05] = -1
        seed = rng.random((h, w)) < 0.02
        seed[0, :] = True
        u0 = np.where(seed, rng.uniform(0, 2.0, (h, w)), 0).astype(np.float32)
        gx = rng.uniform(-1.5, 1.5, (h, w)).astype(np.float32)
        gy = rng.uniform(-1.5, 1.5, (h, w)).astype(np.float32)
        slow = rng.uniform(0.3, 2.0, (h, w)).astype(np.float32)
        n = int(labels.max()) + 1
        a, ca = eikonal.solve(labels, seed, u0, gx, gy, slow, n)
        b, cb = eikonal.solve(labels, seed, u0, gx, gy, slow, n, locked=False)
        assert np.array_equal(a, b) and np.array_equal(ca, cb)
        assert np.isfinite(a[labels >= 0]).mean() > 0.5


def test_iso_scallop_curves_follow_the_level_sets_not_the_pixel_staircase():
    # the bundled saddle's region path: its ball centres run along curves of radius 18 mm (median of the
    # circle through each cutting block and its two neighbours) with a median block of 0.66 mm; the level
    # sets' pixel ripple, kept unsmoothed, made that 2.4 mm and 0.26 mm (blocks turning about 7 degrees
    # left and right), and the path 16,386 blocks instead of 9,749
    from tpath.pipeline import plan
    from tpath.surface import load
    from tpath.toolpath import CUT

    c = Config()
    cfg = dataclasses.replace(c, evaluation=dataclasses.replace(c.evaluation, verify=False, benchmarks=False))
    tp = plan(load(Path(__file__).resolve().parents[1] / "datasets" / "saddle.stl", name="saddle"), cfg).toolpath
    p, mv = tp.center, tp.move
    inside = np.zeros(tp.n_points, dtype=bool)
    inside[1:-1] = (mv[1:-1] == CUT) & (mv[2:] == CUT)
    i = np.flatnonzero(inside)
    a, b, e = p[i - 1], p[i], p[i + 1]
    ab, be, ae = (np.linalg.norm(v, axis=1) for v in (b - a, e - b, e - a))
    radius = ab * be * ae / np.maximum(2.0 * np.linalg.norm(np.cross(b - a, e - a), axis=1), 1e-12)
    assert np.median(radius) > 10.0
    assert np.median(ab) > 0.5  # mm
    assert tp.n_points < 12_000
