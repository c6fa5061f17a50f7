"""The scallop loop's sweep in parts: the curves' cutting moves and the links swept one onto the other."""

import numpy as np
import pytest

from tpath.config import MachineConfig
from tpath.scallop import _split_segments, new_segments
from tpath.toolpath import CUT, LINK, RAPID, Toolpath
from tpath.verify import segments, sweep_segments

from conftest import grid_zmap


def _zigzag(offset_x=0.0, rows=6):
    """Zigzag passes over a flat-ish 20 x 20 mm patch: CUT along each pass, a LINK (on the surface) into
    each next pass, rapids at both ends."""
    pts, mv = [], []
    for k in range(rows):
        y = 2.0 + 2.7 * k
        xs = np.linspace(2.0 + offset_x, 18.0, 33)
        xs = xs if k % 2 == 0 else xs[::-1]
        for j, x in enumerate(xs):
            pts.append((x, y, 0.02 * x + 0.01 * y * y / 20.0))
            mv.append(LINK if j == 0 else CUT)
    mv[0] = RAPID
    cc = np.array(pts)
    normal = np.tile([0.0, 0.0, 1.0], (cc.shape[0], 1))
    return Toolpath.build(cc=cc, normal=normal, axis=normal, move=np.array(mv, np.uint8), radius_mm=3.0,
                                machine=MachineConfig())


def test_cuts_then_links_is_the_whole_sweep():
    zm, _, _ = grid_zmap(lambda x, y: 0.02 * x + 0.01 * y * y / 20.0 - 0.2)
    tp = _zigzag()
    kw = dict(radius_mm=3.0, origin_mm=zm.origin_mm, shape=zm.shape, resolution=zm.resolution)
    whole = sweep_segments(segments(tp.center, tp.move, radius_mm=3.0), **kw)
    cut, link = _split_segments(tp, 3.0)
    assert cut.shape[0] == np.count_nonzero(tp.move == CUT) and link.shape[0] == np.count_nonzero(tp.move == LINK)
    parts = sweep_segments(link, **kw, into=sweep_segments(cut, **kw))
    assert np.array_equal(whole, parts, equal_nan=True)


def test_new_segments_are_the_rows_an_earlier_path_lacks():
    rng = np.random.default_rng(3)
    old = rng.random((40, 21))
    flipped = old[5:9].copy()
    flipped[:, 0:6] = old[5:9][:, [3, 4, 5, 0, 1, 2]]  # the same moves the other way round
    added = rng.random((7, 21))
    seg = np.vstack([old[10:30], flipped, added, old[:3]])
    out = new_segments(seg, old)
    assert np.array_equal(out, added)
    assert new_segments(old, old).shape == (0, 21)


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
