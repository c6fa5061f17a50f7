"""The whole quick benchmark (off by default: ``pytest -m bench``). Checks exactness, not speed."""

from __future__ import annotations

import json

import pytest

from tpath import bench

pytestmark = pytest.mark.bench


def test_quick_bench_runs_every_stage_and_tools_agree(tmp_path):
    rows = bench.run_bench(quick=True)
    print("\n" + bench.format_table(rows))
    assert {r.stage for r in rows} == set(bench.STAGES)
    for r in rows:
        if r.stage == "zmap":
            assert r.extra["miss_px"] == 0 and r.extra["err_ulp_f32"] <= 0.5 + 1e-6
            if r.peer_s is not None:
                assert r.extra["tpath_vs_embree_mm"] < 1e-3
        elif r.stage == "distance" and r.target:
            assert r.error == 0.0
        elif r.stage == "contours":
            assert r.extra["vertices_tpath"] == r.extra["vertices_skimage"] and r.error < 1e-6
        elif r.stage == "inclination" and r.peer_s is not None:
            assert r.error < 1e-3
        elif r.stage == "catalogue":
            assert r.extra["n_ok"] == bench.SIZES["quick"]["catalogue_parts"]
    bench.write_json(tmp_path / "bench.json", rows)
    assert json.loads((tmp_path / "bench.json").read_text())["rows"]


def test_bench_command_prints_the_table(tmp_path):
    import typer
    from typer.testing import CliRunner

    from tpath.cli.bench import bench_command

    app = typer.Typer()
    app.command()(bench_command)
    app.command("noop")(lambda: None)  # keep `bench` a subcommand
    res = CliRunner().invoke(app, ["bench-command", "--quick", "--stage", "distance", "--markdown", "--json", str(tmp_path / "b.json")])
    assert res.exit_code in (0, 1), res.output
    assert "| stage |" in res.output and (tmp_path / "b.json").exists()
