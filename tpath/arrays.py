"""Adapters between numpy arrays and kernel arguments."""

from __future__ import annotations

import numpy as np


def mask_u8(mask) -> np.ndarray:
    """A mask as the contiguous uint8 array the kernels take (0 = off), without a copy where it can.

    A C-contiguous bool array is returned as a uint8 view of the same
    bytes (numpy's True is 1). Anything else is converted as
    ``np.ascontiguousarray(mask, dtype=np.uint8)`` would, so a non-bool
    mask keeps numpy's casting (0.5 and 256 become 0): pass bool masks.
    On a GPU Taichi copies the array to the device and back, so the view
    saves nothing there, and the mask's bytes are written back unchanged.
    """
    a = np.asarray(mask)
    if a.dtype == np.bool_ and a.flags.c_contiguous:
        return a.view(np.uint8)
    return np.ascontiguousarray(a, dtype=np.uint8)


def aligned_empty(shape, dtype, *, align: int = 64) -> np.ndarray:
    """An uninitialised C-contiguous array whose data start on an ``align``-byte boundary.

    numpy aligns its buffers to 16 bytes; the SIMD kernels store vectors of
    up to 64 bytes, which must start on a multiple of their size. The array
    is a view of a buffer ``align`` bytes longer (its ``base``).
    """
    dt = np.dtype(dtype)
    shape = tuple(int(s) for s in np.atleast_1d(shape)) if not isinstance(shape, int) else (int(shape),)
    n = int(np.prod(shape, dtype=np.int64)) * dt.itemsize
    buf = np.empty(n + align, dtype=np.uint8)
    off = (-buf.ctypes.data) % align
    return buf[off:off + n].view(dt).reshape(shape)


def lanes_fit(*arrays: np.ndarray) -> bool:
    """True when the SIMD lane kernels (``tpath.kernels.lanes``) can take these (H, W) images.

    The CPU (on a GPU every pixel is a thread anyway), 2-D non-empty images
    of one width that is a multiple of 4, each buffer starting on a multiple
    of a 4-vector of its dtype (16 bytes for 32-bit values; any numpy
    allocation has it). Otherwise the callers run their one-pixel kernels.
    """
    from . import runtime

    if runtime.is_gpu() or not arrays:
        return False
    w = arrays[0].shape[-1] if arrays[0].ndim else 0
    return all(a.ndim == 2 and a.size and a.shape[1] == w and w % 4 == 0 and a.flags.c_contiguous
               and a.ctypes.data % (4 * a.dtype.itemsize) == 0 for a in arrays)


def run_offsets(counts) -> np.ndarray:
    """Position of every element within its run, runs of ``counts`` (K,) laid end to end: (sum,) int64.

    ``run_offsets([2, 3])`` is ``[0, 1, 0, 1, 2]``.
    """
    c = np.asarray(counts, dtype=np.int64)
    return np.arange(int(c.sum()), dtype=np.int64) - np.repeat(np.cumsum(c) - c, c)


def concat_ranges(starts, counts) -> np.ndarray:
    """The index ranges ``starts[k] .. starts[k] + counts[k] - 1`` one after another: (sum,) int64.

    ``concat_ranges([5, 0], [2, 3])`` is ``[5, 6, 0, 1, 2]``.
    """
    c = np.asarray(counts, dtype=np.int64)
    return np.repeat(np.asarray(starts, dtype=np.int64), c) + run_offsets(c)
