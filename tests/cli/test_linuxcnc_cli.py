"""`tpath machine-config` and `tpath compare --controller linuxcnc` as a user runs them."""

from __future__ import annotations

import configparser

import pytest
from typer.testing import CliRunner

import tpath
from tpath.cli import app
from tpath.config import Config, MachineConfig
from tpath.io import write_part
from tpath.linuxcnc import available
from tpath.surface import Surface

runner = CliRunner()


def test_machine_config_writes_the_machine_limits(tmp_path):
    toml = tmp_path / "m.toml"
    toml.write_text("[machine]\nmax_velocity = [9000, 8000, 7000, 600, 5400]\nmax_acceleration = [1500, 1400, 1300, 20, 360]\n")
    res = runner.invoke(app, ["machine-config", str(tmp_path / "lcnc"), "-c", str(toml)])
    assert res.exit_code == 0, res.output
    ini = configparser.ConfigParser(strict=False, inline_comment_prefixes=("#",))
    ini.read(tmp_path / "lcnc" / "tpath_machine.ini")
    m = Config.from_toml(toml).machine
    for j, axis in enumerate("XYZBC"):
        for sec in (f"AXIS_{axis}", f"JOINT_{j}"):
            assert float(ini[sec]["MAX_VELOCITY"]) == pytest.approx(m.max_velocity[j] / 60.0)
            assert float(ini[sec]["MAX_ACCELERATION"]) == pytest.approx(m.max_acceleration[j])
            assert float(ini[sec]["MAX_LIMIT"]) >= 1e6  # continuous C winds far
    assert ini["KINS"]["KINEMATICS"] == "trivkins coordinates=XYZBC" and ini["EMCMOT"]["SERVO_PERIOD"] == "1000000"
    assert (tmp_path / "lcnc" / "tpath_machine.hal").read_text().count("motor-pos-cmd") == 5


@pytest.fixture(scope="module")
def part_file(tmp_path_factory):
    s = Surface.from_function(lambda x, y: 6 - 0.01 * (x**2 + y**2), (-8, 8), (-6, 6), 17, name="cap")
    cfg = Config.from_dict({"image": {"resolution_px_per_mm": 4.0}, "evaluation": {"verify": False}})
    r = tpath.plan(s, cfg)
    out = tmp_path_factory.mktemp("cmp") / "cap.h5"
    write_part(out, r)
    return out


def test_compare_without_linuxcnc_says_so_in_one_line(part_file, monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))  # no linuxcnc on it
    res = runner.invoke(app, ["compare", str(part_file), "--controller", "linuxcnc"])
    assert res.exit_code == 0, res.output
    skip = [ln for ln in res.output.splitlines() if "LinuxCNC times skipped" in ln]
    assert len(skip) == 1 and "not installed" in skip[0]
    assert "isoplanar_x" in res.output and "LinuxCNC s" not in res.output


def test_compare_rejects_an_unknown_controller(part_file):
    res = runner.invoke(app, ["compare", str(part_file), "--controller", "fanuc"])
    assert res.exit_code == 2 and "--controller" in res.output


@pytest.mark.skipif(not available(), reason="LinuxCNC is not installed")
def test_compare_with_linuxcnc_prints_both_times(part_file):
    res = runner.invoke(app, ["compare", str(part_file), "--controller", "linuxcnc", "--json"])
    assert res.exit_code == 0, res.output
    import json

    rows = json.loads(res.output)
    assert {r["path"] for r in rows} == {"region", "isoplanar_x", "isoplanar_y"}
    for r in rows:
        assert abs(r["est_time_s"] / r["linuxcnc_time_s"] - 1) < 0.10, r
    res = runner.invoke(app, ["compare", str(part_file), "--controller", "linuxcnc"])
    assert res.exit_code == 0 and "LinuxCNC s" in res.output
