"""The scallop loop's sweep in parts: the curves' cutting moves and the links swept one onto the other."""

import numpy as np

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
