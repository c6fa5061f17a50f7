"""Batch engine: discovery and part ids, the lock, the process pool, the catalogue,
resume and faults (tpath.batch, tpath.pool, tpath.lock, tpath.catalogue).

Fault paths (a worker that dies, a part that hangs) use a fake planner defined
here, imported by the spawned workers as ``<this module>:fake_plan``; the
real planner runs on small parts at the end, and every file is read back with
h5py and checked against SPEC 6.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tpath import batch, catalogue
from tpath.batch import UsageError, assign_part_ids, discover, part_id_for, run_catalogue
from tpath.config import Config
from tpath.errors import LockError
from tpath.lock import RunLock
from tpath.pool import PoolError, ProcessPool
from tpath.result import PartResult
from conftest import assert_same_part

FAKE = f"{__name__}:fake_plan"

PROVENANCE_ATTRS = (
    "source_path", "source_sha256", "source_bytes", "config_json", "config_sha256", "tpath_version",
    "taichi_version", "numpy_version", "python_version", "arch", "host", "command", "started_utc",
    "finished_utc", "elapsed_s", "stage_seconds_json",
)
METRIC_ATTRS = (
    "path_length_mm", "link_length_mm", "rapid_length_mm", "n_regions", "n_curves", "n_points", "est_time_s",
    "max_deviation_rad", "uncovered_area_mm2", "max_scallop_mm", "max_gouge_mm", "b_travel_deg", "c_travel_deg",
)


# --------------------------------------------------------------------------- fakes (run in workers)


def fake_plan(data: bytes, *, suffix, name, config, source_path, sidecar_bytes=None) -> PartResult:
    """Stand-in for tpath.pipeline.plan_part, steered by the file's first bytes."""
    if data.startswith(b"DIE"):
        os._exit(7)
    if data.startswith(b"KILL"):
        os.kill(os.getpid(), signal.SIGKILL)
    if data.startswith(b"HANG"):
        time.sleep(120)
    if data.startswith(b"RAISE"):
        raise RuntimeError("fake planner bug")
    if data.startswith(b"SLOW"):
        time.sleep(0.05)
    if data.startswith(b"BAD"):
        return PartResult(part_id=name, status="failed", error=f"{source_path}: bad input", provenance={})
    side = len(sidecar_bytes) if sidecar_bytes is not None else -1
    metrics = {"path_length_mm": float(len(data)), "n_points": len(data), "n_regions": 1, "n_curves": side}
    prov = {"config_sha256": config.sha256, "elapsed_s": 0.001, "stage_seconds_json": "{}"}
    return PartResult(part_id=name, status="ok", provenance=prov, metrics=metrics)


def square(x: int) -> int:
    if x == -1:
        os._exit(5)
    if x == -2:
        time.sleep(120)
    if x == -3:
        raise ValueError("negative three")
    return x * x


def failing_init() -> None:
    raise RuntimeError("no runtime here")


def _write(path: Path, data: bytes | str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


# --------------------------------------------------------------------------- part ids


def test_part_id_spec_rule():
    assert part_id_for("a.stl") == "a.stl"
    assert part_id_for("sub/dir/b-1_x.STL") == "sub__dir__b-1_x.STL"
    assert part_id_for("my part (v2).stl") == "my_part__v2_.stl"
    assert part_id_for("ü/é.obj") == "____.obj"


def test_collisions_keep_the_plain_name_and_suffix_the_others():
    rels = ["a b.stl", "a_b.stl", "x/y.stl", "x__y.stl", "a+b.stl"]
    ids = assign_part_ids(rels)
    assert len(set(ids.values())) == len(rels)
    assert ids["a_b.stl"] == "a_b.stl"  # the path that is its own id keeps it
    assert ids["x__y.stl"] == "x__y.stl"
    for rel in ("a b.stl", "a+b.stl", "x/y.stl"):
        pid = ids[rel]
        assert pid.startswith(part_id_for(rel) + "-") and len(pid) == len(part_id_for(rel)) + 9
        assert pid == f"{part_id_for(rel)}-{batch._short_hash(rel)}"
    # adding another colliding file does not rename the existing ones
    ids2 = assign_part_ids(rels + ["a-b.stl", "a=b.stl"])
    assert all(ids2[r] == ids[r] for r in rels)


def test_long_ids_are_cut_and_unique():
    long1 = "d/" + "x" * 300 + "1.stl"
    long2 = "d/" + "x" * 300 + "2.stl"
    ids = assign_part_ids([long1, long2])
    assert len(set(ids.values())) == 2
    assert all(len(v) <= batch.MAX_PART_ID for v in ids.values())


@settings(max_examples=60, deadline=None)
@given(st.lists(st.text(alphabet="ab _/.+", min_size=1, max_size=6), min_size=1, max_size=12, unique=True))
def test_part_ids_unique_valid_and_order_independent(rels):
    ids = assign_part_ids(rels)
    assert sorted(ids) == sorted(rels)
    assert len(set(ids.values())) == len(rels)
    assert all(all(c.isalnum() or c in "._-" for c in v) for v in ids.values())
    assert assign_part_ids(list(reversed(rels))) == ids


# --------------------------------------------------------------------------- discovery


def test_discovery_recursive_sorted_links_and_sidecars(tmp_path):
    root = tmp_path / "cat"
    _write(root / "b.stl", "x")
    _write(root / "A.STL", "x")
    _write(root / "sub" / "deep" / "c.obj", "x")
    _write(root / "hm.png", "x")
    _write(root / "hm.json", "{}")
    _write(root / "lonely.json", "{}")
    _write(root / "notes.txt", "x")
    _write(root / "part.step", "x")
    _write(root / ".hidden" / "h.stl", "x")
    _write(root / ".h.stl", "x")
    outside = _write(tmp_path / "outside" / "o.stl", "x")
    (root / "link_out.stl").symlink_to(outside)
    (root / "link_out_dir").symlink_to(outside.parent, target_is_directory=True)
    (root / "link_in.stl").symlink_to(root / "b.stl")
    (root / "sub" / "loop").symlink_to(root, target_is_directory=True)  # a cycle
    (root / "alias").symlink_to(root / "sub" / "deep", target_is_directory=True)
    out_inside = root / "out"
    _write(out_inside / "parts" / "z.stl", "x")

    parts = discover(root, exclude=(out_inside,))
    rels = [p.rel_path for p in parts]
    # "alias" sorts before "sub": the linked folder is walked once, under the first name met;
    # a STEP file is a part (it fails with the loader's "export to a mesh" reason), notes.txt is not
    assert rels == ["A.STL", "alias/c.obj", "b.stl", "hm.png", "link_in.stl", "part.step"]
    assert [p.part_id for p in parts] == ["A.STL", "alias__c.obj", "b.stl", "hm.png", "link_in.stl", "part.step"]
    hm = parts[3]
    assert hm.suffix == ".png" and hm.sidecar == root / "hm.json"
    assert all(p.sidecar is None for p in parts if p.suffix != ".png")
    assert all(p.path.is_absolute() and p.size == 1 for p in parts)
    assert discover(root, exclude=(out_inside,)) == parts  # stable


def test_discovery_of_empty_folder(tmp_path):
    assert discover(tmp_path) == []


# --------------------------------------------------------------------------- lock


def test_lock_refuses_a_second_holder_and_names_the_first(tmp_path):
    with RunLock(tmp_path / "out") as first:
        assert first.held
        text = (tmp_path / "out" / ".tpath.lock").read_text()
        assert text.startswith(f"pid {os.getpid()} on ")
        with pytest.raises(LockError, match=rf"is in use by tpath run pid {os.getpid()} on .+ since \d{{4}}-"):
            RunLock(tmp_path / "out").acquire()
    with RunLock(tmp_path / "out"):  # released
        pass


def test_stale_lock_of_a_killed_process_does_not_block(tmp_path):
    out = tmp_path / "out"
    code = textwrap.dedent(f"""
        import sys, time
        from tpath.lock import RunLock
        RunLock({str(out)!r}).acquire()
        print("locked", flush=True)
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "locked"
        with pytest.raises(LockError, match=f"pid {proc.pid}"):
            RunLock(out).acquire()
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        with RunLock(out) as lock:
            assert lock.held
    finally:
        proc.kill()
        proc.wait()


# --------------------------------------------------------------------------- pool


def test_pool_survives_dead_hung_and_raising_workers():
    tasks = [(i, x) for i, x in enumerate([2, -1, 3, -2, 4, -3, 5])]
    with ProcessPool(square, 2, timeout_s=2.0) as pool:
        got = {o.task_id: o for o in pool.imap_unordered(tasks)}
        assert pool.n_replaced == 2  # the dead one and the hung one
    assert sorted(got) == list(range(7))
    for i, x in tasks:
        o = got[i]
        if x >= 0:
            assert o.ok and o.value == x * x and o.kind == "ok"
    assert got[1].kind == "died" and got[1].error == "worker process died: exit code 5"
    assert got[3].kind == "timeout" and got[3].error == "timed out after 2 s" and got[3].elapsed_s >= 2.0
    assert got[5].kind == "exception" and got[5].error == "ValueError: negative three"
    assert "Traceback" in got[5].traceback


def test_pool_gives_up_when_workers_cannot_start():
    with pytest.raises(PoolError, match="no runtime here"):
        with ProcessPool(square, 1, initializer=failing_init, max_start_failures=2) as pool:
            list(pool.imap_unordered([(0, 1)]))


# --------------------------------------------------------------------------- catalogue


def test_catalogue_round_trip_and_links(tmp_path, monkeypatch):
    out = tmp_path / "out"
    from tpath import io as tio

    for pid, status in (("b.stl", "ok"), ("a.stl", "failed")):
        r = PartResult(part_id=pid, status=status, error="" if status == "ok" else "a.stl: bad",
                       provenance={"source_path": pid, "source_sha256": "ab" * 32, "source_bytes": 9,
                                   "config_sha256": "cd" * 32, "elapsed_s": 1.5},
                       metrics={"n_points": 10, "path_length_mm": 2.5} if status == "ok" else {})
        tio.write_part(catalogue.part_file(out, pid), r)
    rows = catalogue.build_catalogue(out, config_json=Config().to_json())
    assert [r["part_id"] for r in rows] == ["a.stl", "b.stl"]
    assert not list(out.glob(".*tmp"))
    monkeypatch.chdir(tmp_path)  # links resolve relative to the catalogue, not the cwd
    got = catalogue.read_catalogue(out / "catalogue.h5")
    a = got["attrs"]
    assert a["tpath_format"] == "tpath.catalogue" and a["schema_version"] == 1
    assert (a["n_parts"], a["n_ok"], a["n_failed"], a["n_pending"]) == (2, 1, 1, 0)
    assert json.loads(a["config_json"]) == Config().to_dict() | json.loads(a["config_json"])
    s = {r["part_id"]: r for r in got["summary"]}
    assert s["b.stl"]["n_points"] == 10 and s["b.stl"]["path_length_mm"] == 2.5 and s["b.stl"]["elapsed_s"] == 1.5
    assert s["a.stl"]["status"] == "failed" and s["a.stl"]["error"] == "a.stl: bad"
    assert s["a.stl"]["n_points"] == -1 and math.isnan(s["a.stl"]["path_length_mm"])
    created = a["created_utc"]
    catalogue.build_catalogue(out, config_json="{}")
    with h5py.File(out / "catalogue.h5", "r") as f:
        assert f.attrs["created_utc"] == created  # kept across rebuilds
        assert f["parts"].get("b.stl", getlink=True).filename == "parts/b.stl.h5"
        assert f["parts/b.stl"].attrs["status"] == "ok"
        assert f["parts/a.stl/provenance"].attrs["source_bytes"] == 9


def test_empty_catalogue(tmp_path):
    catalogue.write_catalogue(tmp_path, [], config_json="{}")
    got = catalogue.read_catalogue(tmp_path / "catalogue.h5")
    assert got["summary"] == [] and got["attrs"]["n_parts"] == 0


# --------------------------------------------------------------------------- runs with the fake planner


def check_catalogue(out: Path, expect: dict[str, str]) -> dict[str, dict]:
    """The catalogue lists exactly ``expect`` ({part_id: status}), each row matching its part file."""
    got = catalogue.read_catalogue(out / "catalogue.h5")
    a = got["attrs"]
    assert a["n_parts"] == len(expect)
    assert a["n_ok"] == sum(v == "ok" for v in expect.values())
    assert a["n_failed"] == len(expect) - a["n_ok"]
    assert a["n_pending"] == 0
    rows = {r["part_id"]: r for r in got["summary"]}
    assert {k: r["status"] for k, r in rows.items()} == expect
    with h5py.File(out / "catalogue.h5", "r") as f:
        assert sorted(f["parts"]) == sorted(expect)
        for pid, row in rows.items():
            part = f["parts"][pid]
            assert part.attrs["part_id"] == pid and part.attrs["status"] == row["status"]
            assert part["provenance"].attrs["source_sha256"] == row["source_sha256"]
            assert row["file"] == f"parts/{pid}.h5"
    assert not [p for p in out.rglob(".*.tmp")]
    return rows


def test_run_records_every_kind_of_failure_and_goes_on(tmp_path):
    root = tmp_path / "cat"
    _write(root / "good.stl", "solid good")
    _write(root / "sub" / "good2.obj", "v 1 2 3")
    _write(root / "bad.stl", "BAD")
    _write(root / "raise.ply", "RAISE")
    _write(root / "die.off", "DIE")
    _write(root / "hang.stl", "HANG")
    _write(root / "hm.npy", "npy")
    _write(root / "hm.json", '{"pixel_mm": 1}')
    events = []
    s = run_catalogue(root, None, Config(), workers=2, timeout_s=3.0, planner=FAKE, progress=events.append,
                      command="tpath run cat")
    out = tmp_path / "cat.tpath"
    assert s.out == out and s.exit_code == 1
    assert (s.n_parts, s.n_ok, s.n_failed, s.n_skipped) == (7, 3, 4, 0)
    by = {r.part_id: r for r in s.records}
    assert by["bad.stl"].kind == "planner" and by["bad.stl"].error == "bad.stl: bad input"
    assert by["raise.ply"].kind == "exception" and by["raise.ply"].error == "planner raised RuntimeError: fake planner bug"
    assert by["die.off"].kind == "died" and by["die.off"].error == "worker process died: exit code 7"
    assert by["hang.stl"].kind == "timeout" and by["hang.stl"].error == "timed out after 3 s"
    assert by["hm.npy"].ok and by["hm.npy"].metrics["n_curves"] == len('{"pixel_mm": 1}')  # sidecar passed
    assert [e.kind for e in events] == ["start"] + ["part"] * 7 + ["end"]
    assert events[-1].done == 7 and events[-1].failed == 4 and events[0].total == 7
    rows = check_catalogue(out, {k: r.status for k, r in by.items()})
    # part files of failures made by the parent carry full provenance too
    for pid in ("die.off", "hang.stl", "raise.ply"):
        with h5py.File(out / "parts" / f"{pid}.h5", "r") as f:
            prov = f["provenance"].attrs
            assert all(k in prov for k in ("source_path", "source_sha256", "config_sha256", "command", "host"))
            assert prov["command"] == "tpath run cat" and prov["config_sha256"] == Config().sha256
    assert rows["sub__good2.obj"]["source_path"] == "sub/good2.obj"
    import hashlib

    assert rows["good.stl"]["source_sha256"] == hashlib.sha256(b"solid good").hexdigest()
    log_text = (out / "run.log").read_text()
    assert "run started" in log_text and "die.off: worker process died" in log_text
    assert "run finished: 7 part(s), 3 ok, 4 failed" in log_text


def test_resume_skips_up_to_date_and_retries_the_rest(tmp_path):
    root = tmp_path / "cat"
    _write(root / "a.stl", "aaaa")
    _write(root / "b.stl", "bbbb")
    _write(root / "c.stl", "BAD")
    out = tmp_path / "out"
    kw = dict(workers=0, planner=FAKE)
    s1 = run_catalogue(root, out, Config(), **kw)
    assert (s1.n_ok, s1.n_failed) == (2, 1)
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "parts").glob("*.h5")}

    s2 = run_catalogue(root, out, Config(), **kw)
    assert {r.part_id for r in s2.records if r.skipped} == {"a.stl", "b.stl"}
    assert [r.part_id for r in s2.records if not r.skipped] == ["c.stl"]  # the failed one, retried
    assert (out / "parts" / "a.stl.h5").stat().st_mtime_ns == mtimes["a.stl.h5"]

    _write(root / "b.stl", "bbbbb")  # changed source
    _write(root / "c.stl", "fixed")  # repaired part
    (root / "a.stl").touch()  # same bytes, new mtime: still up to date
    s3 = run_catalogue(root, out, Config(), **kw)
    assert {r.part_id: r.skipped for r in s3.records} == {"a.stl": True, "b.stl": False, "c.stl": False}
    assert s3.exit_code == 0
    check_catalogue(out, {"a.stl": "ok", "b.stl": "ok", "c.stl": "ok"})

    cfg = Config().replace(**{"tool.radius_mm": 3.0})  # another config: everything again
    s4 = run_catalogue(root, out, cfg, **kw)
    assert s4.n_skipped == 0
    s5 = run_catalogue(root, out, cfg, force=True, **kw)
    assert s5.n_skipped == 0 and s5.n_ok == 3
    # a source removed from DIR drops out of the catalogue (its part file stays)
    (root / "c.stl").unlink()
    s6 = run_catalogue(root, out, cfg, **kw)
    assert s6.n_parts == 2 and (out / "parts" / "c.stl.h5").exists()
    check_catalogue(out, {"a.stl": "ok", "b.stl": "ok"})


def test_resume_notices_a_changed_sidecar_and_a_corrupt_part_file(tmp_path):
    root = tmp_path / "cat"
    _write(root / "h.npy", "npy")
    _write(root / "h.json", "{}")
    _write(root / "x.stl", "x")
    out = tmp_path / "out"
    run_catalogue(root, out, Config(), workers=0, planner=FAKE)
    _write(root / "h.json", '{"pixel_mm": 2}')
    (out / "parts" / "x.stl.h5").write_bytes(b"not hdf5 at all")
    s = run_catalogue(root, out, Config(), workers=0, planner=FAKE)
    assert s.n_skipped == 0 and s.n_ok == 2
    assert {r.part_id: r.metrics["n_curves"] for r in s.records}["h.npy"] == len('{"pixel_mm": 2}')


def test_catalogue_is_rewritten_during_the_run(tmp_path, monkeypatch):
    root = tmp_path / "cat"
    for i in range(4):
        _write(root / f"p{i}.stl", f"SLOW {i}")
    out = tmp_path / "out"
    monkeypatch.setattr(batch, "CATALOGUE_EVERY_PARTS", 1)
    monkeypatch.setattr(batch, "CATALOGUE_MAX_SHARE", 0.0)  # no throttle: deterministic
    seen = []

    def progress(ev):
        if ev.kind == "part" and (out / "catalogue.h5").exists():
            a = catalogue.read_catalogue(out / "catalogue.h5")["attrs"]
            seen.append((a["n_parts"], a["n_pending"]))

    run_catalogue(root, out, Config(), workers=0, planner=FAKE, progress=progress)
    # each part event sees the catalogue written after the previous part
    assert seen == [(1, 3), (2, 2), (3, 1)]
    check_catalogue(out, {f"p{i}.stl": "ok" for i in range(4)})


def test_temporaries_of_a_killed_run_are_removed(tmp_path):
    root = tmp_path / "cat"
    _write(root / "a.stl", "a")
    out = tmp_path / "out"
    _write(out / "parts" / ".a.stl.h5.123.456.tmp", "half")
    _write(out / ".catalogue.h5.123.tmp", "half")
    run_catalogue(root, out, Config(), workers=0, planner=FAKE)
    assert not list(out.rglob("*.tmp"))


def test_usage_errors(tmp_path):
    root = _write(tmp_path / "cat" / "a.stl", "a").parent
    with pytest.raises(UsageError, match="no such folder"):
        run_catalogue(tmp_path / "missing", planner=FAKE)
    with pytest.raises(UsageError, match="not a folder"):
        run_catalogue(root / "a.stl", planner=FAKE)
    with pytest.raises(UsageError, match="tcp://HOST:PORT"):
        run_catalogue(root, scheduler="localhost", planner=FAKE)
    with pytest.raises(UsageError, match="tcp://HOST:PORT"):
        run_catalogue(root, scheduler="tcp://host:99999", planner=FAKE)
    with pytest.raises(UsageError, match="OUT must not be DIR"):
        run_catalogue(root, root, planner=FAKE)
    with pytest.raises(UsageError, match="planner"):
        run_catalogue(root, planner="nope")
    with RunLock(tmp_path / "cat.tpath"):
        with pytest.raises(LockError, match="is in use by tpath run pid"):
            run_catalogue(root, planner=FAKE)
    assert batch.check_scheduler_address(" tcp://127.0.0.1:8786 ") == "tcp://127.0.0.1:8786"


def test_out_inside_dir_is_not_discovered(tmp_path):
    root = tmp_path / "cat"
    _write(root / "a.stl", "a")
    s = run_catalogue(root, root / "results", Config(), workers=0, planner=FAKE)
    s = run_catalogue(root, root / "results", Config(), workers=0, planner=FAKE)
    assert [r.part_id for r in s.records] == ["a.stl"] and s.n_skipped == 1


# --------------------------------------------------------------------------- the real planner


def small_config() -> Config:
    return Config().replace(**{"image.resolution_px_per_mm": 5.0})


def dome_stl(path: Path, height: float = 10.0) -> Path:
    from tpath.surface import Surface

    s = Surface.from_function(lambda x, y: height - (x * x + y * y) / 40.0, (-10, 10), (-10, 10), 21)
    path.parent.mkdir(parents=True, exist_ok=True)
    s.mesh.export(path)
    return path


def wall_stl(path: Path) -> Path:
    import trimesh

    v = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0], [10, 0, 5], [10, 10, 5]], float)
    f = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]])
    trimesh.Trimesh(v, f, process=False).export(path)
    return path


def check_part_file(path: Path, *, status: str) -> None:
    """SPEC 6, part file: root attrs, provenance; for ok parts every group and dataset."""
    with h5py.File(path, "r") as f:
        a = f.attrs
        assert a["tpath_format"] == "tpath.part" and a["schema_version"] == 1
        assert a["part_id"] == path.stem and a["status"] == status
        assert (a["error"] == "") == (status == "ok")
        prov = f["provenance"].attrs
        missing = [k for k in PROVENANCE_ATTRS if k not in prov]
        assert not missing, missing
        assert prov["config_sha256"] == small_config().sha256
        assert Config.from_json(prov["config_json"]).sha256 == prov["config_sha256"]
        if status != "ok":
            return
        for k in ("n_faces", "n_vertices", "watertight", "bounds_mm", "projectable", "overhang_area_fraction"):
            assert k in f["mesh"].attrs, k
        im = f["image"]
        h, w = im["zmap"].shape
        for name, dt in (("zmap", "f4"), ("mask", "u1"), ("inclination", "f4"), ("mean_curvature", "f4"),
                         ("labels", "i4")):
            assert im[name].shape == (h, w) and im[name].dtype == np.dtype(dt), name
        assert im.attrs["resolution_px_per_mm"] == 5.0
        regions = f["regions"]
        for k in ("region_id", "group_id", "beta_rad", "theta_min_rad", "theta_max_rad", "theta_mean_rad",
                  "area_mm2", "pixel_count", "step_mm", "step_px", "n_curves"):
            assert k in regions.dtype.names, k
        tp = f["toolpath"]
        n = tp["cc"].shape[0]
        assert n > 0
        for k in ("cc", "normal", "axis", "center", "tip"):
            assert tp[k].shape == (n, 3) and tp[k].dtype == np.float64, k
        assert tp["machine"].shape == (n, 5) and tp["move"].dtype == np.uint8
        for k in ("b_rad", "c_rad", "region_id", "curve_id"):
            assert tp[k].shape == (n,), k
        assert set(tp["curves"].dtype.names) >= {"curve_id", "region_id", "start", "count", "level_px", "closed"}
        m = f["metrics"].attrs
        assert all(k in m for k in METRIC_ATTRS)
        assert m["n_points"] == n


def test_real_planner_good_and_bad_parts(tmp_path):
    root = tmp_path / "parts"
    dome_stl(root / "dome.stl")
    dome_stl(root / "nested" / "dome 2.stl", height=12.0)
    _write(root / "empty.stl", b"")
    _write(root / "truncated.stl", b"\0" * 80 + (1000).to_bytes(4, "little"))
    _write(root / "nan.obj", "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    _write(root / "hm.png", b"\x89PNG not really")  # no sidecar
    wall_stl(root / "wall.stl")  # a plane with a vertical wall: not projectable
    s = run_catalogue(root, None, small_config(), workers=0, gcode=True, arch="cpu")
    out = tmp_path / "parts.tpath"
    by = {r.part_id: r for r in s.records}
    assert sorted(by) == ["dome.stl", "empty.stl", "hm.png", "nan.obj", "nested__dome_2.stl", "truncated.stl",
                          "wall.stl"]
    assert s.exit_code == 1 and s.n_ok == 2, [(r.part_id, r.error) for r in s.records]
    for pid, r in by.items():
        check_part_file(out / "parts" / f"{pid}.h5", status=r.status)
        if not r.ok:
            assert r.error.startswith(r.source_path + ":") and "\n" not in r.error
    assert "empty" in by["empty.stl"].error
    assert "not projectable" in by["wall.stl"].error and "0.3333" in by["wall.stl"].error
    rows = check_catalogue(out, {k: r.status for k, r in by.items()})
    with h5py.File(out / "parts" / "dome.stl.h5", "r") as f:
        assert rows["dome.stl"]["n_points"] == f["metrics"].attrs["n_points"]
        assert rows["dome.stl"]["path_length_mm"] == f["metrics"].attrs["path_length_mm"]
    assert sorted(p.name for p in (out / "gcode").iterdir()) == ["dome.stl.ngc", "nested__dome_2.stl.ngc"]
    text = (out / "gcode" / "dome.stl.ngc").read_text()
    assert "G1" in text and "dome.stl" in text
    # with gcode asked again and a program missing, the part is planned again
    (out / "gcode" / "dome.stl.ngc").unlink()
    s2 = run_catalogue(root, None, small_config(), workers=0, gcode=True, arch="cpu")
    assert {r.part_id for r in s2.records if not r.skipped} == {"dome.stl", "empty.stl", "hm.png", "nan.obj",
                                                                 "truncated.stl", "wall.stl"}
    assert (out / "gcode" / "dome.stl.ngc").read_text() == text


@pytest.mark.slow
def test_local_workers_match_in_process_planning(tmp_path):
    """Worker processes (1 thread each) and the in-process path write the same part files."""
    root = tmp_path / "cat"
    dome_stl(root / "a.stl")
    dome_stl(root / "b.stl", height=14.0)
    s1 = run_catalogue(root, tmp_path / "o1", small_config(), workers=2, arch="cpu")
    s0 = run_catalogue(root, tmp_path / "o0", small_config(), workers=0, arch="cpu")
    assert s1.n_ok == s0.n_ok == 2 and s1.workers == 2 and s1.threads == 1
    for pid in ("a.stl", "b.stl"):
        assert_same_part(tmp_path / "o1" / "parts" / f"{pid}.h5", tmp_path / "o0" / "parts" / f"{pid}.h5")

