"""The scallop loop: its sweep kept exact as the path changes (tpath.verify.PathSweep), and no blob above h
on a C0 ridge."""

import numpy as np
import pytest

from tpath import runtime
from tpath.config import Config, MachineConfig
from tpath.kernels import sweep as ksweep
from tpath.toolpath import CUT, LINK, RAPID, Toolpath
from tpath.verify import PathSweep, segments, sweep_segments

from conftest import grid_zmap

R = 3.0


def _surface(x, y):
    return 0.02 * x + 0.01 * y * y / 20.0


def _zigzag(rows=6, offset_x=0.0, bend=0.0, reverse=(), extra=None):
    """Zigzag passes over a 20 x 20 mm patch: CUT along each pass, a LINK (on the surface) into each next
    pass, rapids at both ends; ``bend`` moves pass 2's middle points across, passes in ``reverse`` run the
    other way, ``extra`` (y) adds a pass after a rapid."""
    pts, mv = [], []
    ys = [2.0 + 2.7 * k for k in range(rows)] + ([extra] if extra is not None else [])
    for k, y in enumerate(ys):
        xs = np.linspace(2.0 + offset_x, 18.0, 33)
        xs = xs if (k % 2 == 0) != (k in reverse) else xs[::-1]
        for j, x in enumerate(xs):
            yy = y + (bend * np.sin(np.pi * j / 32) if k == 2 else 0.0)
            pts.append((x, yy, _surface(x, yy)))
            mv.append(RAPID if (k == rows and j == 0) else LINK if j == 0 else CUT)
    mv[0] = RAPID
    cc = np.array(pts)
    normal = np.tile([0.0, 0.0, 1.0], (cc.shape[0], 1))
    return Toolpath.build(cc=cc, normal=normal, axis=normal, move=np.array(mv, np.uint8), radius_mm=R,
                          machine=MachineConfig())


def _zm():
    zm, _, _ = grid_zmap(lambda x, y: _surface(x, y) - 0.2)
    return zm


def test_updated_sweep_is_the_new_paths_own_sweep():
    # each change of the path (moves added, moved, run the other way, removed) leaves the kept image equal,
    # bit for bit, to a fresh sweep of the new path, and sweeps fewer rows than that would
    zm = _zm()
    kw = dict(radius_mm=R, origin_mm=zm.origin_mm, shape=zm.shape, resolution=zm.resolution)
    paths = [_zigzag(), _zigzag(extra=9.3), _zigzag(extra=9.3, bend=0.6), _zigzag(extra=9.3, bend=0.6, reverse=(4,)),
             _zigzag(rows=5, bend=0.6), _zigzag(offset_x=0.05)]
    ps = PathSweep(zm, segments(paths[0].center, paths[0].move, radius_mm=R), radius_mm=R)
    assert np.array_equal(ps.machined(), sweep_segments(ps.seg, **kw), equal_nan=True)
    for tp in paths[1:]:
        seg = segments(tp.center, tp.move, radius_mm=R)
        before = ps.n_swept
        ps.update(seg)
        assert np.array_equal(ps.machined(), sweep_segments(seg, **kw), equal_nan=True)
        assert np.array_equal(ps.seg, seg)
        if tp is not paths[-1]:  # a local change sweeps only part of the path again
            assert ps.n_swept - before < seg.shape[0]
    ps.update(ps.seg)  # no change: nothing swept
    n = ps.n_swept
    ps.update(ps.seg.copy())
    assert ps.n_swept == n


def test_erase_empties_where_the_rows_may_be_lowest():
    # erasing a set X of rows from the sweep of S: every pixel where X alone is lowest is emptied, and only
    # pixels where X's own sweep equals the image are
    zm = _zm()
    kw = dict(radius_mm=R, origin_mm=zm.origin_mm, shape=zm.shape, resolution=zm.resolution)
    tp = _zigzag(bend=0.6)
    seg = segments(tp.center, tp.move, radius_mm=R)
    rng = np.random.default_rng(5)
    for _ in range(3):
        pick = rng.random(seg.shape[0]) < 0.2
        x, rest = np.ascontiguousarray(seg[pick]), np.ascontiguousarray(seg[~pick])
        whole = sweep_segments(seg, **kw)
        img = np.where(np.isnan(whole), np.float32(ksweep.EMPTY), whole).astype(np.float32)
        t = 8
        flags = np.zeros((-(-img.shape[0] // t), -(-img.shape[1] // t)), np.uint8)
        runtime.ensure_init()
        with runtime.kernel_settings():
            ksweep.erase_capsules(x, R, float(zm.origin_mm[0]), float(zm.origin_mm[1]), float(zm.resolution), img,
                                  np.empty(img.shape[1]), np.empty(img.shape[0]), flags, t)
        erased = img >= np.float32(ksweep.EMPTY)
        reached = ~np.isnan(whole)
        own = sweep_segments(x, **kw)
        others = sweep_segments(rest, **kw)
        assert erased[reached].any()
        assert np.all(own[erased & reached] == whole[erased & reached])
        only_x = reached & (np.isnan(others) | (others > whole))
        assert np.all(erased[only_x])
        assert np.array_equal(img[~erased], whole[~erased])  # the rest untouched
        rows, cols = np.nonzero(erased & reached)
        assert np.all(flags[rows // t, cols // t] == 1)
        assert flags.sum() == len(set(zip((rows // t).tolist(), (cols // t).tolist())))


def test_tiles_sweep_lowers_only_the_flagged_tiles():
    # the sweep restricted to flagged tiles gives the full sweep's pixels there and leaves the rest as it was
    from tpath.verify import RESWEEP_TILE, lower_segments

    zm = _zm()
    kw = dict(radius_mm=R, origin_mm=zm.origin_mm, resolution=zm.resolution)
    tp = _zigzag(bend=0.6)
    seg = segments(tp.center, tp.move, radius_mm=R)
    full = lower_segments(np.full(zm.shape, ksweep.EMPTY, dtype=np.float32), seg, **kw)
    t = RESWEEP_TILE
    rng = np.random.default_rng(2)
    flags = (rng.random((-(-zm.shape[0] // t), -(-zm.shape[1] // t))) < 0.3).astype(np.uint8)
    start = np.full(zm.shape, np.float32(7.0))
    got = lower_segments(start.copy(), seg, **kw, tiles=flags)
    on = np.kron(flags, np.ones((t, t), np.uint8))[: zm.shape[0], : zm.shape[1]].astype(bool)
    assert np.array_equal(got[on], np.minimum(full, np.float32(7.0))[on])
    assert np.all(got[~on] == np.float32(7.0))
    assert (got[on] < 7.0).any()


def _ridge_plan(surface):
    import tpath
    from tpath.config import Config

    c = Config().replace(**{"evaluation.benchmarks": False})
    return c, tpath.plan(surface, c)


def _ball_sweep_scallop(r, c):
    """The largest interior scallop along the normal of an independent ball sweep (method="balls")
    of the part's path on its own Z-map, and the deepest gouge."""
    from tpath.inclination import differentials
    from tpath.verify import check
    from tpath.zmap import ZMap

    im = r.image
    zm = ZMap(z=im.zmap, mask=im.mask, origin_mm=im.origin_mm, resolution=im.resolution_px_per_mm)
    d = differentials(zm.z, zm.mask, resolution=zm.resolution)
    v = check(zm, r.toolpath, radius_mm=c.tool.radius_mm, scallop_mm=c.tool.scallop_mm, step_mm=c.tool.step_mm,
              gradient_xy=(d.gx, d.gy), method="balls", spacing_px=0.5)
    return v.max_scallop_mm, v.max_gouge_mm


@pytest.mark.parametrize("which", ["bundled", "steep"])
def test_no_blob_above_h_on_a_c0_ridge(which):
    # the bundled ridge part (a 0.46 rad convex crease; its regions meet the crease in slivers one or
    # two pixels wide) and a steeper ridge (0.93 rad, five regions along the crease): the loop leaves
    # no interior pixel above 1.04 h, by its own exact sweep and by an independent ball sweep
    from tpath.example_surfaces import ridge_surface
    from tpath.surface import Surface

    if which == "bundled":
        s = ridge_surface()
    else:
        s = Surface.from_function(lambda x, y: 60 - 0.5 * np.abs(x - 5) - x * x / 100 - y * y / 90,
                                  (-40, 40), (-40, 40), 81, name="steep_ridge")
    c, r = _ridge_plan(s)
    h = c.tool.scallop_mm
    assert r.metrics["n_regions"] >= 4 and r.metrics["supplementary_curves"] > 0
    assert r.metrics["max_scallop_mm"] <= 1.04 * h
    assert r.metrics["scallop_rounds"] <= c.planner.scallop_rounds
    swept, gouge = _ball_sweep_scallop(r, c)
    assert swept <= 1.04 * h
    assert abs(swept - r.metrics["max_scallop_mm"]) <= 0.02
    assert gouge <= 0.01


def test_loop_measures_the_scallop_against_the_reachable_surface():
    # a V-groove narrower than the ball: its bottom is out of reach, so against the Z-map the loop would see
    # over a millimetre "above h" there; it measures, and warns, against the reachable surface, as the check does
    import tpath
    from tpath.surface import Surface

    f = lambda x, y: 3.0 + 0.9 * np.abs(x - 10.0) ** 1.2  # noqa: E731
    s = Surface.from_function(lambda x, y: np.minimum(f(x, y), 8.0), (0, 20), (0, 12), 81)
    r = tpath.plan(s, Config().replace(**{"image.resolution_px_per_mm": 5.0}))
    m = r.metrics
    assert m["max_residual_mm"] > 0.5  # the groove's bottom: material no ball reaches
    assert m["max_scallop_mm"] < 0.5 * m["max_residual_mm"]
    loop_said = [w for w in r.warnings if "remains after" in w]
    for w in loop_said:  # the loop's figure is the check's
        assert f"{m['max_scallop_mm']:.3f} mm" in w


def test_ridge_line_runs_along_the_blob_through_its_worst_pixel():
    # a thin diagonal blob and a thin one along a row that runs into the mask's edge: each gets a straight
    # pass along its principal axis, through its worst pixel, over its length and a pixel beyond, on the mask
    from tpath.scallop import _ridge_lines

    h, w = 40, 40
    labels = np.zeros((h, w), dtype=np.int32)
    labels[:, 35:] = -1
    blobs = np.full((h, w), -1, dtype=np.int32)
    k = np.arange(5, 31)
    blobs[k, k] = 0
    blobs[k[:-1] + 1, k[:-1]] = 0  # two pixels wide
    blobs[20, 25:35] = 1
    at = np.flatnonzero(blobs >= 0)
    b_at = blobs.ravel()[at]
    worst = np.array([15 * w + 15, 20 * w + 30])
    field = np.full((h, w), 3.0, dtype=np.float32)
    pl = _ridge_lines(blobs, at, b_at, worst, np.array([True, True]), labels, field, np.array([10.0]))
    assert pl.label.tolist() == [0, 1]
    diag = pl.curve(0)
    assert np.all(np.abs(diag[:, 0] - diag[:, 1] - 0.5) <= 0.5 + 1e-9)  # parallel to the blob's axis, within it
    assert diag[:, 1].min() <= 5.0 and diag[:, 1].max() >= 30.0  # over its whole length
    assert np.min(np.hypot(diag[:, 0] - 15, diag[:, 1] - 15)) <= 1e-9  # through the worst pixel
    row = pl.curve(1)
    assert np.allclose(row[:, 0], 20.0) and row[:, 1].min() <= 25.0
    assert np.rint(row[:, 1]).max() == 34  # cut where it leaves the mask
    assert np.all(pl.level == 3.0)


def test_iso_scallop_first_curves_lie_inside_half_a_step():
    # the regular levels of the iso-scallop field are (i + 0.45) s: two neighbouring regions' first
    # curves stand 0.9 s apart across their boundary, leaving room for its pixel staircase
    import tpath
    from tpath.curves import ISO_SCALLOP_FIRST_LEVEL
    from tpath.surface import Surface

    s = Surface.from_function(lambda x, y: 0.3 * x + 0.2 * y, (0, 30), (0, 20), 31)
    c = Config().replace(**{"evaluation.benchmarks": False, "evaluation.verify": False, "planner.scallop_rounds": 0})
    r = tpath.plan(s, c)
    step = r.regions["step_px"][0]
    lv = r.toolpath.curves["level_px"] / step - ISO_SCALLOP_FIRST_LEVEL
    regular = np.isclose(lv, np.rint(lv), atol=1e-9)
    assert regular.sum() >= 3
    assert np.isclose(r.toolpath.curves["level_px"][regular].min(), ISO_SCALLOP_FIRST_LEVEL * step)
    assert ISO_SCALLOP_FIRST_LEVEL == 0.45
