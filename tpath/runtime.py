"""Taichi runtime: initialised once per process, nowhere else.

``init(arch)`` is the only place in tpath that calls ``ti.init``. ``"auto"``
tries CUDA, then Vulkan, then the CPU, and the arch Taichi actually chose is
read back and kept for provenance. The offline cache is on, so a second
process loads the compiled kernels from disk instead of compiling again.

On the CPU every parallel loop is scheduled dynamically: Taichi's own
splitting (``make_cpu_multithreading_loop``: one contiguous chunk of at least
512 iterations per thread) is turned off, so a loop runs as tasks of
``default_cpu_block_dim`` (32) iterations that the threads take in turn. A
loop over fewer than 1,024 rows no longer leaves a thread idle, and a thread
that the OS pauses no longer holds up the other.

Environment:

- ``TPATH_ARCH``: default arch when ``init`` is called without one.
- ``TPATH_THREADS``: CPU threads per process (default: all cores); batch
  workers set it so that workers x threads never exceed the cores.
- ``TPATH_CACHE_DIR``: the offline kernel cache folder, created if missing
  (default ``~/.cache/taichi/tpath-<CACHE_TAG>``: Taichi 1.7's cache key leaves
  out the CPU scheduling settings below, so kernels compiled under other
  settings must not be picked up from Taichi's shared folder).

Taichi 1.7 writes the kernels it compiled to the offline cache only when its
program is finalised (``ti.reset()``, or the program object's destructor). A
process whose objects were moved out of the garbage collector's reach
(``gc.freeze``, see :func:`init`) never ran that destructor at exit, so the
CLI and the batch workers compiled every new kernel again in every process:
:func:`init` registers an exit hook that finalises the program.
- ``TPATH_MALLOC``: ``0`` leaves glibc's allocator settings alone (see
  :func:`_keep_freed_memory`).
"""

from __future__ import annotations

import atexit
import contextlib
import gc
import functools
import io
import logging
import os
import sys

from .errors import ConfigError

# Taichi's version check wants the network and its banner goes to stdout:
# both off before taichi is imported anywhere.
os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

log = logging.getLogger(__name__)


def _keep_freed_memory() -> bool:
    """Let glibc reuse freed image buffers instead of returning them to the OS.

    A plan allocates and frees dozens of image-sized temporaries (4 MB each
    at 1000^2, 64 MB at 4096^2). By default glibc serves each from a fresh
    mmap and unmaps it on free, so every temporary pays a page fault per
    page on first touch: 10-15 % of a paper-sized plan, and about 12 ms per
    64 MB image. Raising the mmap and trim thresholds (to glibc's maximum,
    32 MiB, and 1 GiB) keeps such buffers on the heap for reuse, and
    ``M_MMAP_MAX = 0`` does the same for the larger images of big parts.
    Peak memory barely moves (a 4096^2 part: 995 -> 1,012 MB); freed memory
    stays with the process. Linux/glibc only; ``TPATH_MALLOC=0`` turns it off.
    """
    if os.environ.get("TPATH_MALLOC", "1") == "0":
        return False
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold, m_mmap_max = -1, -3, -4
        return (bool(libc.mallopt(m_mmap_threshold, 32 * 2**20)) and bool(libc.mallopt(m_trim_threshold, 2**30))
                and bool(libc.mallopt(m_mmap_max, 0)))
    except (OSError, AttributeError):  # not glibc
        return False


MALLOC_TUNED = _keep_freed_memory()

ARCHES = ("auto", "cpu", "cuda", "vulkan")

_state: dict[str, object] = {"arch": None, "threads": None}


def _import_taichi():
    import taichi as ti

    _lighten_debug_info()
    _cheap_class_check()
    return ti


def _cheap_class_check() -> None:
    """Make Taichi's "is this kernel defined in a class body?" test read one source line.

    ``@ti.kernel`` asks ``inspect.getframeinfo`` for the caller's source line,
    which walks every loaded module to map the file (``inspect.getmodule``):
    several milliseconds per kernel, over 0.1 s for tpath's kernels in a fresh
    process. ``linecache`` gives the same line directly.
    """
    try:
        from taichi.lang import kernel_impl
    except ImportError:
        return
    if getattr(kernel_impl, "_tpath_cheap", False) or not hasattr(kernel_impl, "_KERNEL_CLASS_STACKFRAME_STMT_RES"):
        return
    import linecache
    import sys

    patterns = kernel_impl._KERNEL_CLASS_STACKFRAME_STMT_RES

    def _inside_class(level_of_class_stackframe):
        try:
            frame = sys._getframe(level_of_class_stackframe)  # the same frame Taichi's own test reads
            line = linecache.getline(frame.f_code.co_filename, frame.f_lineno).strip()
        except (ValueError, AttributeError):
            return False
        return any(p.match(line) for p in patterns)

    kernel_impl._inside_class = _inside_class
    kernel_impl._tpath_cheap = True


def _lighten_debug_info() -> None:
    """Make Taichi's per-node debug info a plain "File ..., line N, in f" string.

    Taichi 1.7 renders, for every syntax-tree node of every kernel it
    transforms (also when the compiled kernel then comes from the offline
    cache), the source line wrapped with a caret underline. That text only
    decorates compile errors in kernels, and it costs a fresh process about
    0.4 s. Kernel errors keep their file and line.
    """
    try:
        from taichi.lang.ast.ast_transformer_utils import ASTTransformerContext
    except ImportError:  # another Taichi layout: leave it alone
        return
    if getattr(ASTTransformerContext, "_tpath_light", False):
        return

    def get_pos_info(self, node):
        return f'File "{self.file}", line {node.lineno + self.lineno_offset}, in {self.func.func.__name__}:\n'

    ASTTransformerContext.get_pos_info = get_pos_info
    ASTTransformerContext._tpath_light = True


def init(arch: str | None = None, *, threads: int | None = None, freeze_gc: bool = False) -> str:
    """Initialise Taichi once for this process and return the arch in use.

    Parameters
    ----------
    arch : {"auto", "cpu", "cuda", "vulkan"}, optional
        Wanted backend; default ``$TPATH_ARCH`` or ``"auto"``. A second call
        returns the arch already chosen (asking for another one raises).
    threads : int, optional
        CPU threads Taichi may use; default ``$TPATH_THREADS`` or all cores.
    freeze_gc : bool, optional
        For a process tpath owns (the CLI, a batch worker): once Taichi has
        started, move every object made so far out of the cyclic garbage
        collector's way (``gc.freeze``). They live as long as the process,
        and a full collection mid-plan would walk them all again (pauses of
        up to ~20 ms). Not for a user's own process: objects frozen there are
        never collected.

    Returns
    -------
    str
        The arch Taichi runs on: ``"x64"``/``"arm64"`` (CPU), ``"cuda"`` or
        ``"vulkan"``.
    """
    want = (arch or os.environ.get("TPATH_ARCH") or "auto").lower()
    if want not in ARCHES:
        raise ConfigError(f"arch: expected one of {', '.join(ARCHES)}, got {want!r}")
    if _state["arch"] is not None:
        got = str(_state["arch"])
        if arch is not None and want != "auto" and not _matches(want, got):
            raise ConfigError(
                f"arch: Taichi already runs on {got} in this process; cannot switch to {want}"
            )
        return got
    ti = _import_taichi()
    if threads is None:
        env = os.environ.get("TPATH_THREADS")
        threads = int(env) if env else (os.cpu_count() or 1)
    threads = max(1, int(threads))
    kwargs = dict(
        offline_cache=True,
        cpu_max_num_threads=threads,
        log_level=ti.ERROR,
        default_fp=ti.f32,
        default_ip=ti.i32,
        # CPU: dynamic scheduling in tasks of CPU_BLOCK_DIM iterations (see the module docstring)
        make_cpu_multithreading_loop=False,
        cpu_block_dim_adaptive=False,
        default_cpu_block_dim=CPU_BLOCK_DIM,
    )
    kwargs["offline_cache_file_path"] = cache_dir()
    candidates = {"auto": [c for c in ("cuda", "vulkan") if _driver_present(c)] + ["cpu"]}.get(want, [want])
    last_error: Exception | None = None
    for name in candidates:
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # "[Taichi] Starting on ..."
                ti.init(arch=getattr(ti, name), enable_fallback=(name == "cpu"), **kwargs)
            chosen = ti.lang.impl.current_cfg().arch.name
        except Exception as exc:  # a missing driver raises RuntimeError & co.
            last_error = exc
            continue
        if want == "auto" and name != "cpu" and not _matches(name, chosen):
            # Taichi fell back silently; try the next candidate explicitly.
            ti.reset()
            continue
        if want != "auto" and not _matches(want, chosen):
            raise ConfigError(f"arch: {want} was asked for but Taichi could only start {chosen}")
        _state["arch"] = chosen
        _state["threads"] = threads
        atexit.register(_write_cache)
        if freeze_gc:
            gc.freeze()
        log.info("taichi initialised on %s with %d CPU threads", chosen, threads)
        return chosen
    raise ConfigError(f"arch: could not initialise Taichi on {want}: {last_error}")


def cache_dir() -> str:
    """The offline kernel cache folder (``$TPATH_CACHE_DIR`` or the default, see the module doc), created here."""
    path = os.path.abspath(os.path.expanduser(os.environ.get("TPATH_CACHE_DIR") or os.path.join(
        "~", ".cache", "taichi", f"tpath-{CACHE_TAG}")))
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"TPATH_CACHE_DIR {path}: cannot create the kernel cache folder ({exc.strerror})") from exc
    return path


def _write_cache() -> None:
    """At exit: finalise Taichi's program, which writes the kernels compiled in this process to the offline cache."""
    if _state["arch"] is None:
        return
    try:
        import taichi as ti

        ti.reset()
    except Exception as exc:  # at exit: a cache not written only costs the next process a compile
        log.debug("offline cache not written: %s", exc)
    _state["arch"] = None
    _state["threads"] = None


#: the driver library each GPU backend loads (Linux); "auto" skips a backend whose library is missing
_DRIVERS = {"cuda": "libcuda.so.1", "vulkan": "libvulkan.so.1"}


def _driver_present(backend: str) -> bool:
    """False only when, on Linux, the backend's driver library cannot be loaded (Taichi would fail to start
    on it after some 0.1 s of trying); True elsewhere, where Taichi itself decides."""
    lib = _DRIVERS.get(backend)
    if lib is None or not sys.platform.startswith("linux"):
        return True
    import ctypes

    try:
        ctypes.CDLL(lib)
    except OSError:
        return False
    return True


def _matches(want: str, chosen: str) -> bool:
    if want == "cpu":
        return chosen in ("x64", "arm64")
    return want == chosen


def ensure_init() -> str:
    """Initialise with the defaults unless already done; return the arch."""
    return str(_state["arch"]) if _state["arch"] is not None else init()


def arch() -> str | None:
    """The arch in use, or None before :func:`init`."""
    return None if _state["arch"] is None else str(_state["arch"])


def threads() -> int | None:
    """CPU threads given to Taichi, or None before :func:`init`."""
    return None if _state["threads"] is None else int(_state["threads"])


#: Iterations per task of a parallel loop on the CPU (Taichi's ``default_cpu_block_dim``).
CPU_BLOCK_DIM = 32

#: Names the compile settings in the default offline cache folder (see TPATH_CACHE_DIR).
CACHE_TAG = f"dynamic{CPU_BLOCK_DIM}"

#: A CPU task runs CPU_BLOCK_DIM consecutive iterations, so a loop over a few
#: heavy items (column strips, row bands, curves) would hand all of them to one
#: or two tasks. Such kernels take a ``rep`` argument, run ``items * rep``
#: iterations and work on every rep-th: with rep = CPU_BLOCK_DIM each task
#: holds one item, and the threads share the items as they finish them.
FEW_ITEMS_REP = CPU_BLOCK_DIM


def loop_rep() -> int:
    """The ``rep`` of the loops over few heavy items: :data:`FEW_ITEMS_REP` on the CPU, 1 on a GPU."""
    return 1 if is_gpu() else FEW_ITEMS_REP


@contextlib.contextmanager
def kernel_settings(*, lanes: bool = False):
    """Compile settings for the kernels that need their own (``tpath.kernels.stencil``).

    Inside, fast math is off (float arithmetic in the order written) and,
    with ``lanes``, Taichi's vectors stay LLVM vectors instead of being split
    into scalars (``real_matrix_scalarize`` off), which makes a kernel over
    vectors of pixels SIMD code on the CPU. These are Taichi's program-wide
    compile settings, changed around the call and restored after it; a
    kernel is compiled (or found in the offline cache, whose key holds
    them) on its first call, so each such kernel must always be called
    inside the same settings. Kernels are launched from one thread per
    process in tpath, so no other kernel is compiled meanwhile.
    """
    ti = _import_taichi()
    cfg = ti.lang.impl.current_cfg()
    old = (cfg.fast_math, cfg.real_matrix_scalarize)
    cfg.fast_math = False
    if lanes:
        cfg.real_matrix_scalarize = False
    try:
        yield
    finally:
        cfg.fast_math, cfg.real_matrix_scalarize = old


def is_gpu() -> bool:
    """True when kernels run on CUDA or Vulkan."""
    return arch() in ("cuda", "vulkan")


def utc_now() -> str:
    """The current UTC time as ISO 8601 with a Z, e.g. ``2026-12-12T22:31:14.057123Z`` (every provenance time)."""
    import datetime as _dt

    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


@functools.lru_cache(maxsize=1)
def tpath_version() -> str:
    """The installed tpath version, or ``"unknown"`` when running from an uninstalled source tree (looked up once)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("tpath")
    except PackageNotFoundError:
        return "unknown"


def taichi_version() -> str:
    ti = _import_taichi()
    return ".".join(str(v) for v in ti.__version__)
