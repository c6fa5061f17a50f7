"""Runtime set-up: Taichi's class-kernel test after tpath's patch, glibc allocator settings."""

# no "from __future__ import annotations": Taichi reads the kernels' annotations as objects
import os
import subprocess
import sys

import numpy as np

from tpath import runtime


def test_kernels_in_and_out_of_classes_after_the_cheap_class_check():
    runtime.ensure_init()
    import taichi as ti
    from taichi.lang import kernel_impl

    assert kernel_impl._tpath_cheap

    @ti.data_oriented
    class Filler:
        def __init__(self):
            self.x = ti.field(ti.f32, 4)

        @ti.kernel
        def fill(self, v: ti.f32):
            for i in self.x:
                self.x[i] = v

    @ti.kernel
    def plain(x: ti.types.ndarray(dtype=ti.i32, ndim=1)):
        for i in x:
            x[i] = 3

    f = Filler()
    f.fill(2.5)
    assert np.array_equal(f.x.to_numpy(), np.full(4, 2.5, np.float32))
    y = np.zeros(5, np.int32)
    plain(y)
    assert np.array_equal(y, np.full(5, 3)) and not plain._is_classkernel and Filler.fill._is_classkernel


def test_malloc_setting_can_be_turned_off():
    code = "from tpath import runtime; print(runtime.MALLOC_TUNED)"
    on = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    env = dict(os.environ, TPATH_MALLOC="0")
    off = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout.strip()
    assert off == "False"
    assert on == ("True" if sys.platform.startswith("linux") else "False")


def test_cpu_loops_are_scheduled_in_tasks_and_rep_loops_visit_every_item_once():
    runtime.ensure_init()
    import taichi as ti

    cfg = ti.lang.impl.current_cfg()
    if not runtime.is_gpu():
        # Taichi's static split (one chunk of >= 512 iterations per thread) is off
        assert cfg.make_cpu_multithreading_loop is False
        assert cfg.cpu_block_dim_adaptive is False
        assert cfg.default_cpu_block_dim == runtime.CPU_BLOCK_DIM == runtime.loop_rep()

    @ti.kernel
    def visit(out: ti.types.ndarray(dtype=ti.i32, ndim=1), rep: ti.i32):
        for t in range(out.shape[0] * rep):
            if t % rep != 0:
                continue
            ti.atomic_add(out[t // rep], t // rep + 1)

    for n in (1, 7, 85, 1021):
        out = np.zeros(n, dtype=np.int32)
        visit(out, runtime.loop_rep())
        assert np.array_equal(out, np.arange(1, n + 1))


def test_mask_u8_views_bool_and_converts_the_rest():
    from tpath.arrays import mask_u8

    m = np.array([[True, False], [False, True]])
    v = mask_u8(m)
    assert v.dtype == np.uint8 and v.tolist() == [[1, 0], [0, 1]] and np.shares_memory(v, m)
    t = mask_u8(m.T)  # not C-contiguous: a converted copy
    assert t.flags.c_contiguous and t.tolist() == [[1, 0], [0, 1]] and not np.shares_memory(t, m)
    assert mask_u8(np.array([0, 2, 3])).tolist() == [0, 2, 3]


def test_run_offsets_and_concat_ranges():
    from tpath.arrays import concat_ranges, run_offsets

    assert run_offsets([2, 0, 3]).tolist() == [0, 1, 0, 1, 2]
    assert concat_ranges([5, 9, 0], [2, 0, 3]).tolist() == [5, 6, 0, 1, 2]
    assert run_offsets([]).tolist() == [] and concat_ranges([], []).dtype == np.int64


_PLAN_IN_A_CLI_LIKE_PROCESS = """
import sys
import numpy as np
import tpath
from tpath import runtime
runtime.init("cpu", freeze_gc=True)  # as the CLI and the batch workers start
s = tpath.Surface.from_function(lambda x, y: 0.02 * (x * x + y * y), (-8, 8), (-8, 8), 33)
r = tpath.plan(s, tpath.Config())
print(r.status, r.metrics["max_scallop_mm"] > 0)
"""


def _cache_files(folder):
    return {p.name: (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.glob("*.tic")}


def test_a_second_process_with_the_same_cache_dir_compiles_no_kernel(tmp_path):
    """TPATH_CACHE_DIR is created, the first process leaves its kernels there, the second adds none."""
    folder = tmp_path / "new" / "kernels"
    env = dict(os.environ, TPATH_CACHE_DIR=str(folder))
    first = subprocess.run([sys.executable, "-c", _PLAN_IN_A_CLI_LIKE_PROCESS], capture_output=True, text=True,
                           env=env, check=True)
    assert first.stdout.split() == ["ok", "True"]
    after_first = _cache_files(folder)
    assert len(after_first) >= 10  # every kernel of a default plan
    second = subprocess.run([sys.executable, "-c", _PLAN_IN_A_CLI_LIKE_PROCESS], capture_output=True, text=True,
                            env=env, check=True)
    assert second.stdout == first.stdout
    assert _cache_files(folder) == after_first  # nothing compiled, so nothing new written


def test_an_unusable_cache_dir_is_a_config_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code = "from tpath import runtime\ntry:\n    runtime.cache_dir()\nexcept Exception as e:\n    print(type(e).__name__, e)"
    env = dict(os.environ, TPATH_CACHE_DIR=str(blocker / "sub"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
    assert out.startswith("ConfigError TPATH_CACHE_DIR") and "cannot create" in out
