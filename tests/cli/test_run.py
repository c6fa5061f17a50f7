"""``tpath run DIR``: the command in-process (CliRunner), as a real subprocess killed
with SIGKILL and resumed, two runs on one OUT, and a real Dask cluster on 127.0.0.1.

Parts are small domes planned at 5 px/mm; every file is read back with h5py.
"""

from __future__ import annotations

import io
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest
import typer
from rich.console import Console
from typer.testing import CliRunner

from tpath import catalogue
from tpath.batch import PartRecord, ProgressEvent, run_catalogue
from tpath.cli.run import _RichProgress, run_command
from tpath.config import Config
from tpath.lock import RunLock
from conftest import assert_same_part

CONFIG_TOML = "[image]\nresolution_px_per_mm = 5.0\n"
ENV = {"COLUMNS": "200", "TPATH_ARCH": "cpu"}


def make_app() -> typer.Typer:
    app = typer.Typer(add_completion=False)
    app.command()(run_command)
    return app


def dome(path: Path, height: float = 10.0, n: int = 21) -> Path:
    from tpath.surface import Surface

    s = Surface.from_function(lambda x, y: height - (x * x + y * y) / 40.0, (-10, 10), (-10, 10), n)
    path.parent.mkdir(parents=True, exist_ok=True)
    s.mesh.export(path)
    return path


def catalogue_dir(tmp_path: Path, n_good: int, *, bad: bool = True) -> tuple[Path, Path]:
    root = tmp_path / "cat"
    root.mkdir()
    for i in range(n_good):
        dome(root / ("sub" if i % 2 else "") / f"dome{i}.stl", height=10.0 + i)
    if bad:
        (root / "broken.stl").write_bytes(b"solid nothing here\n")
    cfg = tmp_path / "tpath.toml"
    cfg.write_text(CONFIG_TOML)
    return root, cfg


def invoke(args: list[str]):
    return CliRunner().invoke(make_app(), [str(a) for a in args], env=ENV)


def read_statuses(out: Path) -> dict[str, str]:
    got = catalogue.read_catalogue(out / "catalogue.h5")
    return {r["part_id"]: r["status"] for r in got["summary"]}


def assert_files_sound(out: Path) -> None:
    """Every part file opens and says who it is; no temporary is left; the catalogue agrees."""
    assert not list(out.rglob("*.tmp"))
    names = sorted(p.stem for p in (out / "parts").glob("*.h5"))
    for name in names:
        with h5py.File(out / "parts" / f"{name}.h5", "r") as f:
            assert f.attrs["tpath_format"] == "tpath.part" and f.attrs["part_id"] == name
    with h5py.File(out / "catalogue.h5", "r") as f:
        assert f.attrs["tpath_format"] == "tpath.catalogue"
        table = f["summary"][()]
        ids = [x.decode() for x in table["part_id"]]
        assert len(ids) == len(set(ids))  # no duplicates
        for pid in ids:
            assert f["parts"][pid].attrs["part_id"] == pid


# --------------------------------------------------------------------------- in-process


def test_good_and_bad_parts_exit_1_with_a_summary(tmp_path):
    root, cfg = catalogue_dir(tmp_path, 2)
    r = invoke([root, "-c", cfg, "--workers", "0", "--gcode"])
    assert r.exit_code == 1, r.output
    out = tmp_path / "cat.tpath"
    assert read_statuses(out) == {"broken.stl": "failed", "dome0.stl": "ok", "sub__dome1.stl": "ok"}
    assert sorted(p.name for p in (out / "gcode").iterdir()) == ["dome0.stl.ngc", "sub__dome1.stl.ngc"]
    # plain progress lines (not a TTY), then the tables
    assert "[1/3] failed broken.stl" in r.stderr and "[3/3] ok     sub/dome1.stl" in r.stderr
    assert "failed parts" in r.stdout and "broken.stl" in r.stdout and "ASCII STL" in r.stdout
    assert "slowest" in r.stdout and "parts/h" in r.stdout
    log = (out / "run.log").read_text()
    assert "run started" in log and "broken.stl" in log and "run finished: 3 part(s), 2 ok, 1 failed" in log

    r2 = invoke([root, "-c", cfg, "--workers", "0", "--gcode"])  # resume: only the failed one again
    assert r2.exit_code == 1
    assert "1 part(s) to plan, 2 up to date" in r2.stderr
    assert log in (out / "run.log").read_text() and (out / "run.log").read_text().count("run started") == 2

    (root / "broken.stl").unlink()
    r3 = invoke([root, "-c", cfg, "--workers", "0", "-q"])
    assert r3.exit_code == 0 and r3.stdout == ""
    assert read_statuses(out) == {"dome0.stl": "ok", "sub__dome1.stl": "ok"}
    assert_files_sound(out)


def test_usage_errors_exit_2_with_one_line(tmp_path):
    root, cfg = catalogue_dir(tmp_path, 0)
    for args, text in (
        ([tmp_path / "missing"], "no such folder"),
        ([root / "broken.stl"], "not a folder"),
        ([root, "--scheduler", "127.0.0.1:8786"], "expected tcp://HOST:PORT"),
        ([root, "-c", tmp_path / "none.toml"], "config file not found"),
        ([root, "--workers", "-1"], "--workers: expected >= 0"),
        ([root, "--timeout", "0"], "--timeout: expected > 0"),
    ):
        r = invoke(args)
        assert r.exit_code == 2, (args, r.output)
        assert r.stderr.count("\n") == 1 and r.stderr.startswith("tpath run: error: ") and text in r.stderr
    (tmp_path / "bad.toml").write_text("[tool]\nradius_mm = -1\n")
    r = invoke([root, "-c", tmp_path / "bad.toml"])
    assert r.exit_code == 2 and "tool.radius_mm" in r.stderr
    with RunLock(tmp_path / "cat.tpath"):
        r = invoke([root])
    assert r.exit_code == 2 and f"is in use by tpath run pid {os.getpid()}" in r.stderr


def test_empty_folder_is_a_complete_empty_catalogue(tmp_path):
    (tmp_path / "empty").mkdir()
    r = invoke([tmp_path / "empty", "--workers", "0"])
    assert r.exit_code == 0, r.output
    got = catalogue.read_catalogue(tmp_path / "empty.tpath" / "catalogue.h5")
    assert got["summary"] == [] and got["attrs"]["n_parts"] == 0
    assert "0 part(s) to plan, 0 up to date" in r.stderr
    assert "empty: no surface files found (looked for .stl" in r.stderr  # a folder with nothing to plan is said so


def test_rich_progress_on_a_terminal():
    buf = io.StringIO()
    console = Console(file=buf, force_terminal=True, color_system=None, width=160)
    p = _RichProgress(console)
    p(ProgressEvent("start", total=2, skipped=1))
    rec = PartRecord("a.stl", "a.stl", "failed", error="a.stl: empty file [0 bytes]", kind="planner")
    p(ProgressEvent("part", total=2, done=1, failed=1, record=rec))
    p(ProgressEvent("part", total=2, done=2, failed=1,
                    record=PartRecord("b.stl", "b.stl", "ok", elapsed_s=1.0)))
    p(ProgressEvent("end", total=2, done=2, failed=1))
    text = buf.getvalue()
    assert "1 part(s) up to date" in text and "failed a.stl: a.stl: empty file [0 bytes]" in text
    assert "2/2" in text and "1 failed" in text and "remaining" in text and "elapsed" in text


# --------------------------------------------------------------------------- subprocesses


def start_run(root: Path, out: Path, cfg: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, **ENV)
    cmd = [sys.executable, "-m", "tpath.cli", "run", str(root), "-o", str(out), "-c", str(cfg), "--arch", "cpu", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)


def wait_for(predicate, timeout: float, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"run ended early ({proc.returncode}): {proc.stderr.read()}")
        if time.monotonic() > deadline:
            raise AssertionError("timed out waiting")
        time.sleep(0.05)


@pytest.mark.slow
def test_kill_9_mid_run_then_resume(tmp_path):
    psutil = pytest.importorskip("psutil")
    root, cfg = catalogue_dir(tmp_path, 12, bad=False)
    out = tmp_path / "out"
    proc = start_run(root, out, cfg, "--workers", "2")
    try:
        wait_for(lambda: len(list((out / "parts").glob("*.h5"))) >= 2, 120, proc)
        workers = psutil.Process(proc.pid).children(recursive=True)
        assert len([w for w in workers if "spawn_main" in " ".join(w.cmdline())]) == 2
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    # the workers die with the parent (no orphan finishes parts behind the next run's back)
    gone, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive
    done_before = sorted(p.stem for p in (out / "parts").glob("*.h5"))
    assert 2 <= len(done_before) < 12
    with RunLock(out):  # the lock died with the process
        pass

    r = invoke([root, "-o", out, "-c", cfg, "--workers", "2"])
    assert r.exit_code == 0, r.output
    assert f"{12 - len(done_before)} part(s) to plan, {len(done_before)} up to date" in r.stderr
    statuses = read_statuses(out)
    assert len(statuses) == 12 and set(statuses.values()) == {"ok"}
    assert_files_sound(out)
    assert len(list((out / "parts").glob("*.h5"))) == 12


@pytest.mark.slow
def test_second_run_on_the_same_out_is_refused(tmp_path):
    root, cfg = catalogue_dir(tmp_path, 4, bad=False)
    out = tmp_path / "out"
    proc = start_run(root, out, cfg, "--workers", "1")
    try:
        lock = out / ".tpath.lock"
        wait_for(lambda: lock.exists() and lock.read_text().startswith("pid"), 60, proc)
        r = invoke([root, "-o", out, "-c", cfg, "--workers", "0"])
        assert r.exit_code == 2
        assert r.stderr.startswith(f"tpath run: error: {out} is in use by tpath run pid {proc.pid} on ")
        assert not r.stdout
        assert proc.wait(120) == 0  # the first run is not disturbed
        assert set(read_statuses(out).values()) == {"ok"} and len(read_statuses(out)) == 4
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(tmp_path):
    """A real scheduler and two single-thread workers on 127.0.0.1."""
    distributed = pytest.importorskip("distributed")
    dask_cli = Path(sys.executable).with_name("dask")
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = []
    procs = []

    def spawn(*args: str) -> None:
        log = open(tmp_path / f"dask{len(procs)}.log", "w")
        logs.append(log)
        env = dict(os.environ, TPATH_ARCH="cpu")
        procs.append(subprocess.Popen([str(dask_cli), *args], stdout=log, stderr=subprocess.STDOUT, env=env))

    try:
        spawn("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard")
        for _ in range(2):
            spawn("worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1")
        with distributed.Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        # workers first (they say goodbye to the scheduler), then the scheduler
        for group in (procs[1:], procs[:1]):
            for p in group:
                p.terminate()
            for p in group:
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        for log in logs:
            log.close()


@pytest.mark.slow
def test_dask_cluster_gives_the_local_results(tmp_path, dask_cluster):
    root, _ = catalogue_dir(tmp_path, 3)
    cfg = Config.from_toml(tmp_path / "tpath.toml")
    remote = run_catalogue(root, tmp_path / "dask", cfg, scheduler=dask_cluster, arch="cpu", gcode=True)
    local = run_catalogue(root, tmp_path / "local", cfg, workers=2, arch="cpu", gcode=True)
    assert remote.scheduler == dask_cluster and remote.workers == 2
    assert [(r.part_id, r.status, r.error) for r in remote.records] == [
        (r.part_id, r.status, r.error) for r in local.records
    ]
    assert (remote.n_ok, remote.n_failed) == (3, 1)
    for rec in local.records:
        assert_same_part(tmp_path / "dask" / rec.file, tmp_path / "local" / rec.file)
    for name in ("dome0.stl.ngc", "sub__dome1.stl.ngc", "dome2.stl.ngc"):
        assert (tmp_path / "dask" / "gcode" / name).read_text() == (tmp_path / "local" / "gcode" / name).read_text()
    assert_files_sound(tmp_path / "dask")
    # a rerun through the cluster skips everything that is up to date
    again = run_catalogue(root, tmp_path / "dask", cfg, scheduler=dask_cluster, arch="cpu", gcode=True)
    assert again.n_skipped == 3 and again.n_planned == 1

