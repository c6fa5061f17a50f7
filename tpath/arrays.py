"""Adapters between numpy arrays and kernel arguments."""

from __future__ import annotations

import numpy as np


def mask_u8(mask) -> np.ndarray:
    """A mask as the contiguous uint8 array (0 / nonzero) the kernels take, without a copy where it can.

    A C-contiguous bool array is returned as a uint8 view of the same
    bytes (True is 1); anything else is converted as
    ``np.ascontiguousarray(mask, dtype=np.uint8)`` would.
    """
    a = np.asarray(mask)
    if a.dtype == np.bool_ and a.flags.c_contiguous:
        return a.view(np.uint8)
    return np.ascontiguousarray(a, dtype=np.uint8)
