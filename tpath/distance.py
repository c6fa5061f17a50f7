"""Distance field to seed pixels and region boundary pixels (SPEC 2.6).

Two kernels compute the Euclidean distance (px, between pixel centres) from
every pixel to its nearest seed:

- ``"exact"``: the separable exact EDT of Felzenszwalb & Huttenlocher
  (``tpath.kernels.edt``): one parallel pass over columns, one over rows.
  Bit for bit ``np.float32(scipy.ndimage.distance_transform_edt(~seeds))``.
  On 2 CPU threads it runs in about 0.6x the time of the ``edt`` package's
  2-thread transform at 2048^2 and 4096^2.
- ``"jfa"``: jump flooding (Rong & Tan 2006) from the edge seeds, JFA+2, then
  steps of 1 until no pixel changes (``tpath.kernels.jfa``). Made for GPUs;
  it can pick a seed that is not the nearest, the error bound measured by
  ``tests/test_distance.py`` is stated there (at most 0.5 px, typically
  below 0.05 px, exact on most images).

``method="auto"`` takes the exact kernel on CPU archs and jump flooding on
CUDA/Vulkan (``tpath.runtime.is_gpu()``).

Conventions: arrays are indexed ``[row, col]``; a seed is a True pixel;
an image without any seed gets ``+inf`` everywhere (and nearest index -1).
Images are at most 32767 px a side (packed seeds of the JFA kernel; the
exact kernel is exact far beyond that).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from . import runtime
from .arrays import aligned_empty, lanes_fit

log = logging.getLogger(__name__)

METHODS = ("auto", "exact", "jfa")
MAX_SIDE = 32767

_DUMMY_INDEX: dict[str, np.ndarray] = {}


def resolve_method(method: str = "auto") -> str:
    """The kernel ``method`` names on the current arch: ``"exact"`` or ``"jfa"``.

    Initialises Taichi (``runtime.ensure_init``) when ``method == "auto"``.
    """
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    if method == "auto":
        runtime.ensure_init()
        return "jfa" if runtime.is_gpu() else "exact"
    return method


def _coerce_seeds(seeds) -> np.ndarray:
    """(H, W) bool/integer (nonzero = seed) -> C-contiguous (H, W) bool, no copy when already so."""
    a = np.asarray(seeds)
    if a.ndim != 2:
        raise ValueError(f"seeds: expected a 2-D (H, W) image, got shape {a.shape}")
    if a.dtype != np.bool_:
        if not np.issubdtype(a.dtype, np.integer):
            raise TypeError(f"seeds: expected a bool (or integer, nonzero = seed) image, got dtype {a.dtype}")
        a = a != 0
    a = np.ascontiguousarray(a, dtype=np.bool_)
    if max(a.shape) > MAX_SIDE:
        raise ValueError(f"seeds: expected at most {MAX_SIDE} px a side, got shape {a.shape}")
    return a


def distance_field(seeds, *, method: str = "auto", within: float | None = None) -> np.ndarray:
    """Euclidean distance (px) from every pixel to the nearest seed.

    Parameters
    ----------
    seeds : (H, W) bool
        True = seed pixel (integer images are taken as ``!= 0``).
    method : {"auto", "exact", "jfa"}
        ``"auto"``: exact on CPU archs, jump flooding on CUDA/Vulkan.

    Returns
    -------
    (H, W) float32, px
        Distance between pixel centres; 0 on seeds; ``+inf`` everywhere when
        there is no seed at all. ``"exact"`` equals
        ``np.float32(scipy.ndimage.distance_transform_edt(~seeds))``; with
        ``within`` (px) it does so for the pixels within that distance of a
        seed and is +inf beyond (see :func:`nearest_seed`).
    """
    _check_within(within)
    return _run(seeds, method, want_index=False, within=within)[0]


def _check_within(within) -> None:
    if within is not None and not within >= 0:
        raise ValueError(f"within: expected a distance >= 0 px, got {within!r}")


def nearest_seed(seeds, *, method: str = "auto", within: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distance to and flat index of the nearest seed of every pixel.

    Parameters are those of :func:`distance_field`, and ``within`` (px,
    optional): only seeds within this distance count (exact transform): a
    pixel farther from every seed gets +inf and index -1, every other pixel
    the distance and seed of the whole transform, in less time for sparse
    seeds. Jump flooding ignores it (its whole transform is returned).

    Returns
    -------
    dist : (H, W) float32, px
        As :func:`distance_field`.
    index : (H, W) int32
        ``row * W + col`` of a nearest seed (``np.unravel_index(index,
        seeds.shape)`` gives row, column); when several seeds are equally
        near, any one of them; -1 everywhere when there is no seed (and,
        with ``within``, where none is that near).
    """
    _check_within(within)
    return _run(seeds, method, want_index=True, within=within)


def _run(seeds, method: str, *, want_index: bool, within: float | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    kind = resolve_method(method)
    s = _coerce_seeds(seeds)
    h, w = s.shape
    if s.size == 0 or not s.any():
        dist = np.full((h, w), np.inf, dtype=np.float32)
        return dist, (np.full((h, w), -1, dtype=np.int32) if want_index else None)
    runtime.ensure_init()
    if kind == "exact":
        return _exact(s.view(np.uint8), want_index, within=within)
    return _jfa(s.view(np.uint8), want_index, gpu=runtime.is_gpu())


def _dummy() -> np.ndarray:
    d = _DUMMY_INDEX.get("i32")
    if d is None:
        d = _DUMMY_INDEX["i32"] = np.zeros((1, 1), dtype=np.int32)
    return d


def column_block(w: int) -> int:
    """Adjacent columns one task sweeps in the exact EDT's column pass (``kernels.edt.column_nearest``).

    On the CPU at least 4 blocks per thread for load balance, and at most 256
    int32 columns (1 KiB of a row, whole cache lines); 1 on a GPU.
    """
    if runtime.is_gpu():
        return 1
    threads = runtime.threads() or 1
    return max(16, min(256, -(-w // (4 * threads))))


def column_pass(seeds_u8: np.ndarray, out: np.ndarray) -> bool:
    """The exact EDT's column pass into ``out`` in SIMD vectors, where it fits; True when it ran.

    seeds_u8 : (H, W) uint8; out : (H, W) int32, the row of the nearest seed
    in each column (``kernels.edt.column_nearest``'s result, bit for bit).
    It runs where the lane kernels can take the images
    (:func:`tpath.arrays.lanes_fit`; ``kernels.edt.column_nearest_lanes``);
    else nothing is done and False tells the caller to run the scalar pass.
    """
    from .kernels import edt as k

    h, w = seeds_u8.shape
    if not lanes_fit(seeds_u8, out):
        return False
    with runtime.kernel_settings(lanes=True):
        k.column_nearest_lanes()(seeds_u8.reshape(h, w // 4, 4), out.reshape(h, w // 4, 4), runtime.loop_rep())
    return True


def _exact(seeds_u8: np.ndarray, want_index: bool, *, within: float | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    from .kernels import edt as k

    h, w = seeds_u8.shape
    threads = runtime.threads() or 1
    block = column_block(w)
    # >= 8 row chunks per thread for load balance on the CPU
    n_chunks = min(h, 1024) if runtime.is_gpu() else min(h, 8 * threads)
    out = aligned_empty((h, w), np.int32)  # becomes the float32 result in place
    v = np.empty((n_chunks, w + 1), dtype=np.int32)
    rv = np.empty((n_chunks, w + 1), dtype=np.int32)
    fv = np.empty((n_chunks, w + 1), dtype=np.float64)
    z = np.empty((n_chunks, w + 1), dtype=np.float64)
    index = np.empty((h, w), dtype=np.int32) if want_index else _dummy()
    done = column_pass(seeds_u8, out)
    # squared distances are integers: d <= within exactly when d2 <= floor(within^2) (up to float rounding
    # of within^2 itself, which the integer search below corrects)
    # a bound at or past the image's size bounds nothing (and +inf or a huge one needs no integer search)
    bounded = within is not None and float(within) < h + w
    far2 = -1
    if bounded:
        far2 = int(math.floor(float(within) ** 2))
        while far2 >= 0 and math.sqrt(far2) > within:
            far2 -= 1
        while math.sqrt(far2 + 1) <= within:
            far2 += 1
    k.edt_exact(seeds_u8, out, v, rv, fv, z, block, index, want_index, runtime.loop_rep(), not done, far2, bounded)
    return out.view(np.float32), (index if want_index else None)


def _jfa_steps(h: int, w: int) -> list[int]:
    """Jump steps N/2, ..., 1 (N: power of two >= max(h, w)), then 2, 1 (JFA+2)."""
    n = 1
    while n < max(h, w):
        n *= 2
    steps = []
    k = n // 2
    while k >= 1:
        steps.append(k)
        k //= 2
    return steps + [2, 1]


def _jfa(
    seeds_u8: np.ndarray, want_index: bool, *, gpu: bool, cap: int | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Jump flooding. ``gpu``: buffers in Taichi ndarrays (on the device) and the per-pixel
    step kernel; else numpy buffers and the per-row step kernel (CPU). Same result.
    ``cap``: work-list capacity in pixels (default max(4096, H * W / 8)); tests lower it."""
    import taichi as ti

    from .kernels import jfa as k

    h, w = seeds_u8.shape
    if cap is None:
        cap = max(1 << 12, (h * w) // 8)
    step_kernel = k.jfa_step if gpu else k.jfa_step_rows
    if gpu:

        def new(shape, dtype):
            return ti.ndarray(dtype, shape)

        s = new((h, w), ti.u8)
        s.from_numpy(seeds_u8)
        i32, f32 = ti.i32, ti.f32
    else:
        new = np.empty
        s = seeds_u8
        i32, f32 = np.int32, np.float32
    a, b = new((h, w), i32), new((h, w), i32)
    n_changed, n_active = new((1,), i32), new((1,), i32)
    changed, active, value = new((cap,), i32), new((cap,), i32), new((cap,), i32)
    dist = new((h, w), f32)
    index = new((h, w), i32) if want_index else (new((1, 1), i32) if gpu else _dummy())

    k.jfa_init(s, a)
    for step in _jfa_steps(h, w):
        step_kernel(a, b, step, n_changed, changed, False)
        a, b = b, a
    # correction: steps of 1 until nothing changes (each change lowers a
    # pixel's (distance, packed seed) pair, so this ends); full passes while
    # the changes are many, then on the work list, b serving as the marks.
    full, n_pass = True, 0
    while True:
        n_pass += 1
        if full:
            n_changed[0] = 0
            step_kernel(a, b, 1, n_changed, changed, True)
            a, b = b, a
            n = int(n_changed[0])
            if n == 0:
                break
            if 9 * n <= cap:
                full = False
                k.jfa_clear(b)
        else:
            n_active[0] = 0
            k.jfa_expand(changed, n, b, active, n_active)
            m = int(n_active[0])
            k.jfa_relax(a, active, m, value)
            n_changed[0] = 0
            k.jfa_commit(a, active, m, value, b, n_changed, changed)
            n = int(n_changed[0])
            if n == 0:
                break
            full = 9 * n > cap
    log.debug("jump flooding %dx%d: %d correction passes", h, w, n_pass)
    k.jfa_finish(s, a, dist, index, want_index)
    if gpu:
        return dist.to_numpy(), (index.to_numpy() if want_index else None)
    return dist, (index if want_index else None)


def boundary_pixels(labels) -> np.ndarray:
    """Boundary pixels of the regions of a label image (Roberts cross).

    A pixel ``(i, j)`` of a region (label >= 0) is a boundary pixel when one
    of the four Roberts-cross diagonal pairs that contain it, i.e. its
    neighbours ``(i +- 1, j +- 1)``, has another label (-1, outside any
    region, included), or when it lies on the first/last row or column of
    the image. Pixels outside (label < 0) are never boundary pixels. As the
    rule looks along the diagonals only, a pixel whose only differing
    neighbours are its 4-neighbours (e.g. beside a one-pixel hole) is not a
    boundary pixel; the hole's diagonal neighbours are.

    Parameters
    ----------
    labels : (H, W) int
        Region id per pixel, -1 outside (int32; other integer dtypes are
        converted). A bool mask is taken as one region (True = 0, False = -1).

    Returns
    -------
    (H, W) bool
    """
    a = np.asarray(labels)
    if a.ndim != 2:
        raise ValueError(f"labels: expected a 2-D (H, W) image, got shape {a.shape}")
    if a.dtype == np.bool_:
        a = np.where(a, np.int32(0), np.int32(-1))
    elif not np.issubdtype(a.dtype, np.integer):
        raise TypeError(f"labels: expected an int32 label image (-1 outside), got dtype {a.dtype}")
    elif a.dtype != np.int32:
        if a.size and (a.min() < np.iinfo(np.int32).min or a.max() > np.iinfo(np.int32).max):
            raise ValueError("labels: expected values that fit int32")
    a = np.ascontiguousarray(a, dtype=np.int32)
    out = np.zeros(a.shape, dtype=np.uint8)
    if a.size:
        from .kernels import jfa as k

        runtime.ensure_init()
        h, w = a.shape
        if lanes_fit(a, out):
            q = lambda x: x.reshape(h, w // 4, 4)  # noqa: E731
            with runtime.kernel_settings(lanes=True):
                k.roberts_boundary_lanes()(q(a), q(out))
        else:
            k.roberts_boundary(a, out)
    return out.view(np.bool_)
