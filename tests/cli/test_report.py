"""``tpath report OUT`` and ``tpath run --report``: the HTML QA report of a run with ok and
failed parts. Every page and picture a page links exists and is not blank, nothing refers
to a network address, unchanged parts are not drawn again, and (where Chromium is
installed) both pages render headless with their scripts run, offline."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import time
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import h5py
import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

import tpath.cli
from tpath.batch import run_catalogue
from tpath.config import Config
from tpath.qa_report import write_report
from tpath.qa_report import figures, view3d
from tpath.toolpath import CUT, LINK, RAPID, Toolpath

ENV = {"COLUMNS": "200", "TPATH_ARCH": "cpu"}
PICTURES = ("hillshade.png", "inclination.png", "regions.png", "scallop.png", "axes.png", "bars.png")


def _dome(path: Path, height: float, tilt: float = 0.0) -> None:
    from tpath.surface import Surface

    s = Surface.from_function(lambda x, y: height - (x * x + y * y) / 40.0 + tilt * x, (-10, 10), (-10, 10), 21)
    path.parent.mkdir(parents=True, exist_ok=True)
    s.mesh.export(path)


@pytest.fixture(scope="module")
def run_out(tmp_path_factory) -> Path:
    """A run folder: two ok parts (one in a subfolder), an empty STL and a text file posing as OBJ."""
    tmp = tmp_path_factory.mktemp("report")
    root = tmp / "cat"
    _dome(root / "dome.stl", 10.0)
    _dome(root / "sub" / "tilted dome.stl", 12.0, tilt=0.2)
    (root / "empty.stl").write_bytes(b"")
    (root / "notamesh.obj").write_text("this is not a mesh\n")
    cfg = Config().replace(**{"image.resolution_px_per_mm": 5.0})
    summary = run_catalogue(root, tmp / "out", cfg, workers=0, arch="cpu", command="tpath run cat")
    assert (summary.n_ok, summary.n_failed) == (2, 2)
    return tmp / "out"


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.links: list[tuple[str, str]] = []  # (tag/attr, value)

    def handle_starttag(self, tag, attrs):
        for k, v in attrs:
            if k in ("href", "src", "data-plotly", "data-view") and v is not None:
                self.links.append((f"{tag}.{k}", v))


def links_of(page: Path) -> list[tuple[str, str]]:
    p = _Links()
    p.feed(page.read_text(encoding="utf-8"))
    return p.links


def assert_not_blank(png: Path, min_colours: int = 8) -> None:
    im = np.asarray(Image.open(png).convert("RGB"))
    assert im.shape[0] >= 48 and im.shape[1] >= 48, png
    flat = im.reshape(-1, 3)
    assert len(np.unique(flat, axis=0)) >= min_colours, f"{png}: {len(np.unique(flat, axis=0))} colours"
    assert float(flat.std()) > 5.0, png


URL = re.compile(r"(?i)\b(?:https?|ftp|wss?):|(?:src|href)\s*=\s*[\"']?//|url\(\s*[\"']?(?:https?:|//)")


def test_report_of_ok_and_failed_parts(run_out):
    s = write_report(run_out)
    rep = run_out / "report"
    assert s.index == rep / "index.html" and (s.n_parts, s.n_ok, s.n_failed, s.n_drawn) == (4, 2, 2, 4)
    index = s.index.read_text(encoding="utf-8")
    ids = sorted(p.stem for p in (run_out / "parts").glob("*.h5"))
    assert ids == ["dome.stl", "empty.stl", "notamesh.obj", "sub__tilted_dome.stl"]
    for pid in ids:
        assert f">{pid}</a>" in index
    # failed parts first, with their reasons, as the part files state them
    rows = re.findall(r'<tr class="(\w+)" data-flags', index)
    assert rows == ["failed", "failed", "ok", "ok"]
    for pid in ("empty.stl", "notamesh.obj"):
        with h5py.File(run_out / "parts" / f"{pid}.h5") as f:
            reason = f.attrs["error"]
        assert reason and f'<div class="reason">{reason}</div>' in index.replace("&#x27;", "'")

    # every link of every page is a relative path to a file of the report that exists
    pages = [s.index]
    for kind, ref in links_of(s.index):
        assert not URL.search(ref) and not ref.startswith("/"), ref
        target = (s.index.parent / unquote(ref)).resolve()
        assert target.is_file() and rep.resolve() in target.parents, ref
        if target.suffix == ".png":
            assert_not_blank(target, min_colours=4)
        if target.name == "index.html":
            pages.append(target)
    assert len(set(pages)) == 1 + len(ids)
    for page in set(pages[1:]):
        for kind, ref in links_of(page):
            assert not URL.search(ref) and not ref.startswith("/"), ref
            target = (page.parent / unquote(ref)).resolve()
            assert target.is_file() and rep.resolve() in target.parents, (page, ref)
            if target.suffix == ".png":
                assert_not_blank(target)
    # the planned parts' pages show at least four pictures, B/C over time and the scallop map among them
    for pid in ("dome.stl", "sub__tilted_dome.stl"):
        page = rep / "parts" / pid / "index.html"
        pics = [ref for kind, ref in links_of(page) if kind == "img.src"]
        assert pics == list(PICTURES)
        assert (page.parent / "view3d.js").stat().st_size > 1000
    # the failed parts' pages state the reason and show no pictures of a path
    page = (rep / "parts" / "empty.stl" / "index.html").read_text()
    assert "Planning failed." in page and "axes.png" not in page
    # no network address anywhere in what tpath wrote (plotly's own bundle aside)
    for f in rep.rglob("*"):
        if f.suffix in (".html", ".js", ".json") and f.name != "plotly.min.js":
            assert not URL.search(f.read_text(encoding="utf-8")), f
    from plotly.offline import get_plotlyjs

    assert (rep / "assets" / "plotly.min.js").read_text(encoding="utf-8") == get_plotlyjs()


def test_numbers_are_the_part_files_and_totals_are_compares(run_out):
    s = write_report(run_out)
    rows = {r["part_id"]: r for r in s.rows}
    for pid in ("dome.stl", "sub__tilted_dome.stl"):
        with h5py.File(run_out / "parts" / f"{pid}.h5") as f:
            m = dict(f["metrics"].attrs)
            bench = {k: float(g.attrs["est_time_s"]) for k, g in f["benchmarks"].items()}
            h = json.loads(f["provenance"].attrs["config_json"])["tool"]["scallop_mm"]
        r = rows[pid]
        assert r["est_time_s"] == float(m["est_time_s"]) and r["path_length_mm"] == float(m["path_length_mm"])
        assert r["n_regions"] == int(m["n_regions"]) and r["h_mm"] == h == 0.25
        assert r["max_scallop_mm"] == float(m["max_scallop_mm"]) and r["max_gouge_mm"] == float(m["max_gouge_mm"])
        assert r["saving"] == {k: 1.0 - float(m["est_time_s"]) / v for k, v in bench.items()}
    # the totals line says what `tpath compare` says
    res = CliRunner().invoke(tpath.cli.app, ["compare", str(run_out)], env=ENV)
    assert res.exit_code == 0, res.output
    want = [ln.strip() for ln in res.output.splitlines() if ln.startswith("all parts:")]
    assert len(want) == 2
    text = re.sub(r"<[^>]+>", "", s.index.read_text(encoding="utf-8"))
    for line in want:
        assert line in text


def test_unchanged_parts_are_not_drawn_again(run_out, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(run_out, out)
    first = write_report(out, force=True)
    assert first.n_drawn == 4
    pics = sorted((out / "report" / "parts").rglob("*.png"))
    before = {p: p.stat().st_mtime_ns for p in pics}
    again = write_report(out)
    assert (again.n_drawn, again.n_up_to_date) == (0, 4)
    assert {p: p.stat().st_mtime_ns for p in pics} == before
    # the same bytes with a new mtime (a copy, a touch): still not drawn
    part = out / "parts" / "dome.stl.h5"
    os.utime(part, ns=(time.time_ns(), time.time_ns() + 10**9))
    assert write_report(out).n_drawn == 0
    # a changed part file: only that part is drawn again, and its page says what changed
    with h5py.File(part, "r+") as f:
        f.attrs["warnings_json"] = json.dumps(["B reaches 119.5 deg, near the limit 120 deg"])
    changed = write_report(out)
    assert (changed.n_drawn, changed.n_up_to_date) == (1, 3)
    assert "B reaches 119.5 deg" in (out / "report" / "parts" / "dome.stl" / "index.html").read_text()
    flags = re.findall(r'data-flags="([^"]*)"', (out / "report" / "index.html").read_text())
    assert sorted("warnings" in f.split() for f in flags) == [False, False, False, True]
    others = {p: t for p, t in before.items() if "dome.stl" != p.parent.name}
    assert {p: p.stat().st_mtime_ns for p in others} == others
    # a part file gone: its page goes too
    (out / "parts" / "notamesh.obj.h5").unlink()
    gone = write_report(out)
    assert gone.n_parts == 3 and gone.n_removed == 1 and not (out / "report" / "parts" / "notamesh.obj").exists()


def test_report_command(run_out, tmp_path):
    dest = tmp_path / "qa"
    res = CliRunner().invoke(tpath.cli.app, ["report", str(run_out), "-o", str(dest)], env=ENV)
    assert res.exit_code == 0, res.output
    assert f"report of 4 part(s) (2 ok, 2 failed; 4 drawn, 0 up to date)" in res.output
    assert (dest / "index.html").is_file() and (dest / "parts" / "dome.stl" / "axes.png").is_file()
    res = CliRunner().invoke(tpath.cli.app, ["report", str(tmp_path / "nope")], env=ENV)
    assert res.exit_code == 2 and "no such folder" in res.stderr
    (tmp_path / "empty").mkdir()
    res = CliRunner().invoke(tpath.cli.app, ["report", str(tmp_path / "empty")], env=ENV)
    assert res.exit_code == 1 and res.stderr.count("\n") == 1 and "no part files found" in res.stderr


def test_run_with_report(tmp_path):
    root = tmp_path / "cat"
    _dome(root / "a.stl", 9.0)
    (root / "bad.stl").write_bytes(b"solid nothing here\n")
    cfg = tmp_path / "c.toml"
    cfg.write_text("[image]\nresolution_px_per_mm = 5.0\n[evaluation]\nbenchmarks = false\n")
    out = tmp_path / "out"
    res = CliRunner().invoke(tpath.cli.app, ["run", str(root), "-o", str(out), "-c", str(cfg), "--workers", "0",
                                             "--report"], env=ENV)
    assert res.exit_code == 1, res.output  # a part failed: the run's status, report written all the same
    assert "tpath run: report of 2 part(s) (1 ok, 1 failed; 2 drawn, 0 up to date)" in res.stdout
    index = (out / "report" / "index.html").read_text()
    assert ">a.stl</a>" in index and ">bad.stl</a>" in index
    pics = [ref for kind, ref in links_of(out / "report" / "parts" / "a.stl" / "index.html") if kind == "img.src"]
    # without benchmarks: the axes and bar charts show the region path alone
    assert pics == list(PICTURES)


# --------------------------------------------------------------------------- pieces


def test_envelope_keeps_every_bins_extremes():
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0, 0.01, 100_003))
    y = np.cumsum(rng.normal(size=t.size))
    te, ye = figures._envelope(t, y, bins=1000)
    edges = np.linspace(0, t.size, 1001).astype(np.int64)
    assert te.size == ye.size == 2000
    for b in range(1000):
        seg = y[edges[b]:edges[b + 1]]
        assert ye[2 * b] == seg.min() and ye[2 * b + 1] == seg.max() and te[2 * b] == t[edges[b]]
    short = y[:50]
    assert figures._envelope(t[:50], short, bins=1000)[1] is short


def _toolpath(move: np.ndarray, curve: np.ndarray, region: np.ndarray) -> Toolpath:
    n = move.size
    cc = np.stack([np.arange(n, dtype=float), np.zeros(n), np.zeros(n)], 1)
    z = np.tile([0.0, 0.0, 1.0], (n, 1))
    return Toolpath(cc, z, z, cc + z, cc, np.zeros(n), np.zeros(n), np.zeros((n, 5)), move.astype(np.uint8),
                    region.astype(np.int32), curve.astype(np.int32))


def test_3d_traces_break_where_the_path_leaves_a_curve():
    # curve 0: points 0-3, a link into 4, curve 1: 4-6 (region 1), rapid into 7, curve 2: 7-9 (same region)
    move = np.array([RAPID, CUT, CUT, CUT, LINK, CUT, CUT, RAPID, CUT, CUT])
    curve = np.array([0, 0, 0, 0, 1, 1, 1, 2, 2, 2])
    region = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1, 1])
    tp = _toolpath(move, curve, region)
    traces = view3d.path_traces(tp.cc, tp.move, tp.curve_id, tp.region_id, np.arange(10.0))
    by_region, by_b, links = traces
    # cut points are 1-3, 5-6, 8-9 (a point reached by a link or rapid starts no cut line)
    assert by_region["x"] == [1.0, 2.0, 3.0, None, 5.0, 6.0, None, 8.0, 9.0]
    assert by_region["line"]["color"] == [0.0, 0.0, 0.0, None, 1.0, 1.0, None, 1.0, 1.0]
    assert by_b["xyz_from"] == -1 and by_b["line"]["color"] == [1.0, 2.0, 3.0, None, 5.0, 6.0, None, 8.0, 9.0]
    assert by_b["visible"] is False
    # links: the segments into points 4 and 7
    assert links["x"] == [3.0, 4.0, None, 6.0, 7.0, None]
    # subsampled: never more than MAX_POINTS cut points, breaks kept where a kept pair spans a link
    n = 3 * view3d.MAX_POINTS
    move = np.zeros(n, dtype=np.uint8)
    move[n // 2] = LINK
    tp = _toolpath(move, np.zeros(n), np.zeros(n))
    (t0, t1) = view3d.path_traces(tp.cc, tp.move, tp.curve_id, tp.region_id, np.zeros(n))[:2]
    vals = [v for v in t0["x"] if v is not None]
    assert len(vals) <= view3d.MAX_POINTS and t0["x"].count(None) == 1
    gap = t0["x"].index(None)
    assert t0["x"][gap - 1] < n // 2 <= t0["x"][gap + 1]


def test_time_along_the_path_is_the_kinematic_model(run_out):
    """The B/C plots' time axis: cumulative segment times of tpath.kinematics, ending at the total."""
    from tpath.io import read_part
    from tpath.kinematics import estimate_time
    from tpath.qa_report.build import _path_times

    r = read_part(run_out / "parts" / "dome.stl.h5")
    machine = Config.from_json(r.provenance["config_json"]).machine
    t, split = _path_times(r.toolpath, machine)
    est = estimate_time(r.toolpath, machine)
    assert t.shape == (r.toolpath.n_points,) and t[0] == 0.0 and (np.diff(t) >= 0).all()
    assert math.isclose(t[-1], est.total_s, rel_tol=1e-12) and split["total_s"] == est.total_s
    assert math.isclose(split["cut_s"] + split["link_s"] + split["rapid_s"], est.total_s, rel_tol=1e-12)


# --------------------------------------------------------------------------- headless Chromium


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        p = shutil.which(name)
        if p:
            return p
    return None


OFFLINE = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-extensions",
           "--host-resolver-rules=MAP * ~NOTFOUND", "--proxy-server=127.0.0.1:9", "--virtual-time-budget=15000"]


def _browser(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    exe = _chromium()
    return subprocess.run([exe, *OFFLINE, *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_pages_render_in_headless_chromium(run_out, tmp_path):
    if _chromium() is None:
        pytest.skip("Chromium is not installed (apt-get install chromium); the report's pages were not rendered")
    s = write_report(run_out)
    home = tmp_path / "home"  # a profile of its own
    part = run_out / "report" / "parts" / "sub__tilted_dome.stl" / "index.html"
    for name, url, size in (("catalogue", s.index.as_uri(), (1400, 1000)),
                            ("part", part.as_uri() + "#3d", (1400, 2400))):
        shot = tmp_path / f"{name}.png"
        r = _browser(f"--user-data-dir={home}", f"--screenshot={shot}", f"--window-size={size[0]},{size[1]}", url)
        assert r.returncode == 0 and shot.is_file(), r.stderr[-2000:]
        im = np.asarray(Image.open(shot).convert("RGB"))
        assert im.shape[:2] == (size[1], size[0])
        assert_not_blank(shot, min_colours=64)
    # the scripts ran offline: the catalogue's sorter is ready, the part's 3D view drew with plotly
    dom = _browser(f"--user-data-dir={home}", "--dump-dom", s.index.as_uri()).stdout
    assert 'data-ready="1"' in dom and "4 of 4 parts" in dom
    dom = _browser(f"--user-data-dir={home}", "--dump-dom", part.as_uri() + "#3d").stdout
    assert 'data-view3d="drawn"' in dom and "js-plotly-plot" in dom
