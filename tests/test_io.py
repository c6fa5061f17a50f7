"""Part files: tpath's own shuffle + deflate chunks are exactly what HDF5's filters make."""

from __future__ import annotations

import io
import zlib

import h5py
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tpath import io as tio


def _pair(arr: np.ndarray, kw: dict):
    """(tpath's dataset, HDF5's dataset) of arr with the same creation arguments, in two in-memory files."""
    files = [h5py.File(io.BytesIO(), "w") for _ in range(2)]
    ours = tio._write_filtered(files[0], "a", arr, kw)
    theirs = files[1].create_dataset("a", data=arr, **kw)
    return files, ours, theirs


def _assert_same_chunks(ours: h5py.Dataset, theirs: h5py.Dataset) -> None:
    assert ours.chunks == theirs.chunks and ours.compression == "gzip" and ours.compression_opts == 1
    assert ours.shuffle == theirs.shuffle
    counts = [-(-n // c) for n, c in zip(ours.shape, ours.chunks)]
    for index in np.ndindex(*counts):
        offset = tuple(i * c for i, c in zip(index, ours.chunks))
        mask_a, data_a = ours.id.read_direct_chunk(offset)
        mask_b, data_b = theirs.id.read_direct_chunk(offset)
        assert mask_a == mask_b == 0
        assert zlib.decompress(data_a) == zlib.decompress(data_b), offset  # the filtered bytes, edge padding included


@settings(deadline=None, max_examples=25)
@given(
    st.integers(1, 700),
    st.integers(1, 700),
    st.sampled_from(["f4", "u1", "i4"]),
    st.booleans(),
    st.integers(0, 2**32 - 1),
)
def test_image_chunks_equal_hdf5s_own_filters(h, w, dtype, shuffle, seed):
    rng = np.random.default_rng(seed)
    if dtype == "f4":
        arr = np.cumsum(rng.normal(size=(h, w)), axis=1).astype(np.float32)
        arr[rng.random((h, w)) < 0.2] = np.nan  # NaN outside the mask, as the images hold it
    else:
        arr = rng.integers(-3 if dtype == "i4" else 0, 5, size=(h, w)).astype(dtype)
    kw = tio._image_kwargs(arr.shape)
    if kw:
        kw["shuffle"] = shuffle
    files, ours, theirs = _pair(arr, kw)
    got = ours[()]
    assert got.dtype == arr.dtype and np.array_equal(got, arr, equal_nan=dtype == "f4")
    if kw:
        _assert_same_chunks(ours, theirs)
    else:
        assert ours.compression is None  # small images are stored plainly
    for f in files:
        f.close()


@settings(deadline=None, max_examples=20)
@given(st.integers(0, 40_000), st.sampled_from([(), (3,), (5,)]), st.sampled_from(["f8", "u1", "i4"]),
       st.integers(0, 2**32 - 1))
def test_toolpath_arrays_chunks_equal_hdf5s_own_filters(n, tail, dtype, seed):
    rng = np.random.default_rng(seed)
    arr = (rng.normal(size=(n,) + tail) * 50).astype(dtype)
    kw = tio._rows_kwargs(arr)
    files, ours, theirs = _pair(arr, kw)
    assert np.array_equal(ours[()], arr)
    if arr.size > 4096:
        assert ours.chunks[1:] == arr.shape[1:] and ours.shuffle
        _assert_same_chunks(ours, theirs)
    else:
        assert ours.compression is None
    for f in files:
        f.close()
