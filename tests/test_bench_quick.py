"""tpath bench on its smallest sizes: rows are filled in and the numbers are sane (no timing asserted)."""

from __future__ import annotations

import json
import math

import numpy as np

from tpath import bench


def test_run_bench_smallest_sizes_gives_times_and_exactness(tmp_path):
    rows = bench.run_bench(stages=["zmap", "distance"], zmap_tris=[2_000], zmap_sides=[256], edt_sides=[256], repeats=1)
    assert {r.stage for r in rows} == {"zmap", "distance"}
    for r in rows:
        assert r.tpath_s is not None and r.tpath_s > 0
        assert r.note or (r.peer_s is not None and r.peer_s > 0 and r.ratio > 0)
    z = [r for r in rows if r.stage == "zmap"]
    assert len(z) == 1 and z[0].extra["miss_px"] == 0
    assert z[0].extra["err_ulp_f32"] <= 0.5 + 1e-6  # the float64 height rounded once
    d = [r for r in rows if r.stage == "distance" and r.target]
    assert len(d) == 2 and all(r.error == 0.0 for r in d)  # exact EDT, bit for bit float32 of scipy
    path = tmp_path / "rows.json"
    bench.write_json(path, rows)
    data = json.loads(path.read_text())
    assert data["environment"]["threads"] >= 1 and len(data["rows"]) == len(rows)
    text = bench.format_table(rows)
    assert "ratio" in text and "threads" in text


def test_mesh_height_is_the_meshes_own_height():
    v, f, grid = bench.wavy_mesh(200, seed=3)
    # vertices lie on the truth, and so do edge midpoints
    assert np.allclose(bench.mesh_height(grid, v[:, 0], v[:, 1]), v[:, 2], atol=1e-9)
    mid = 0.5 * (v[f[:, 0]] + v[f[:, 1]])
    assert np.allclose(bench.mesh_height(grid, mid[:, 0], mid[:, 1]), mid[:, 2], atol=1e-9)
    assert f.shape == (2 * grid["n"] ** 2, 3) and math.isclose(grid["h"] * grid["n"], 100.0)


def test_missing_peer_gives_a_skip_row(monkeypatch):
    monkeypatch.setattr(bench, "_peer", lambda name: None)
    rows = bench.bench_zmap([200], [64], repeats=1)
    assert len(rows) == 1 and rows[0].peer_s is None and rows[0].note == bench.SKIP_NOTE
    assert rows[0].tpath_s > 0 and rows[0].extra["miss_px"] == 0


def test_isoplanar_plan_rows_compare_against_the_numpy_twin():
    from tpath.config import Config
    from tpath.inclination import differentials
    from conftest import grid_zmap

    zm, _, _ = grid_zmap(lambda x, y: 10.0 - (x * x + y * y) / 50.0, xlim=(-10.0, 10.0), ylim=(-8.0, 8.0))
    diffs = differentials(zm.z, zm.mask, resolution=zm.resolution)
    cfg = Config()
    rows = bench._isoplanar_plan_rows(zm, diffs, cfg, cfg.tool.step_mm, repeats=1)
    assert [r.case.split()[1] for r in rows] == ["X", "Y"]
    for r in rows:
        assert r.met is True and r.extra["same_bits"] and r.exact.startswith("same bits")
        assert r.tpath_s > 0 and r.peer_s > 0 and r.ratio > 0
        assert r.extra["cpu_s"] > 0 and r.extra["peer_cpu_s"] > 0
