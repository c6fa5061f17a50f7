"""Part files (HDF5, schema 1; SPEC 6): write, read, and read the summary attributes only.

Only standard HDF5 types are written: numbers, fixed-size arrays, compound
tables and UTF-8 strings, so ``h5dump`` and any HDF5 library read them.
Images are stored chunked with gzip level 1 (standard filters), shuffled
where that pays (all but the mean curvature); so are the tool path's arrays.
tpath applies the two filters itself and writes each finished chunk
(:func:`_write_filtered`): the byte shuffle in numpy and the deflate with
ISA-L (``isal``, the same zlib stream as zlib's level 1, about ten times
faster; stdlib ``zlib`` when isal is missing). The file declares the
standard shuffle and deflate filters, so every HDF5 reader inflates it as
if HDF5 had compressed it.
A part file is written to a temporary name beside its destination and
renamed, so a reader never sees half a file.
"""

from __future__ import annotations

import io as _io
import json
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

try:  # ISA-L's deflate: the same zlib stream, about ten times faster than zlib at level 1
    from isal.isal_zlib import compress as _deflate
except ImportError:  # pragma: no cover - isal is a dependency; stdlib zlib gives the same format
    from zlib import compress as _deflate

from .atomic import temp_beside
from .errors import TpathError
from .regions import REGION_DTYPE
from .result import SCHEMA_VERSION, Benchmark, ImageResult, PartResult
from .toolpath import CURVE_DTYPE, Toolpath

PART_FORMAT = "tpath.part"

_TOOLPATH_ARRAYS = ("cc", "normal", "axis", "center", "tip", "b_rad", "c_rad", "machine", "move")
_TOOLPATH_EXTRA = ("region_id", "curve_id")
_IMAGE_ARRAYS = ("zmap", "mask", "inclination", "mean_curvature", "labels")
_IMAGE_DTYPES = {"zmap": "f4", "mask": "u1", "inclination": "f4", "mean_curvature": "f4", "labels": "i4"}


def _attr(value: Any) -> Any:
    """Coerce a Python value into a standard HDF5 attribute value."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return np.uint8(bool(value))
    if isinstance(value, (list, tuple)):
        arr = np.asarray(value)
        if arr.dtype.kind in "OUS":
            return json.dumps(list(value))
        return arr
    if isinstance(value, dict):
        return json.dumps(value, sort_keys=True)
    return value


def _set_attrs(obj: h5py.HLObject, attrs: dict[str, Any]) -> None:
    for k, v in attrs.items():
        obj.attrs[k] = _attr(v)


# Byte shuffle helps smooth images (the Z-map: 2x smaller, 2x faster to deflate); the
# curvature's low bytes are mostly zero runs already, and shuffling them costs 50 % more time.
_NO_SHUFFLE = {"mean_curvature"}


_CHUNK_BYTES = 2**18  # 256 KiB: a 256 x 256 float32 image tile


def _image_kwargs(shape: tuple[int, ...], name: str = "") -> dict[str, Any]:
    if len(shape) != 2 or shape[0] * shape[1] < 4096:
        return {}
    return dict(chunks=(min(shape[0], 256), min(shape[1], 256)), compression="gzip", compression_opts=1,
                shuffle=name not in _NO_SHUFFLE)


def _rows_kwargs(arr: np.ndarray) -> dict[str, Any]:
    """Chunks of whole rows (about 256 KiB) with shuffle + gzip 1 for an array of more than 4096 values."""
    if arr.size <= 4096 or arr.ndim == 0:
        return {}
    row = max(1, int(np.prod(arr.shape[1:], dtype=np.int64)) * arr.dtype.itemsize)
    rows = int(min(arr.shape[0], max(1, _CHUNK_BYTES // row)))
    return dict(chunks=(rows,) + arr.shape[1:], compression="gzip", compression_opts=1, shuffle=True)


def _filtered_chunk(block: np.ndarray, shuffle: bool) -> bytes:
    """The bytes HDF5's shuffle then deflate (level 1) filters make of one full chunk."""
    raw = np.ascontiguousarray(block)
    if shuffle and raw.dtype.itemsize > 1:  # HDF5's shuffle: byte k of every element, k = 0 .. itemsize - 1
        data = raw.view(np.uint8).reshape(-1, raw.dtype.itemsize).T.tobytes()
    else:
        data = raw.tobytes()
    return _deflate(data, 1)


def _write_filtered(g: h5py.Group, name: str, arr: np.ndarray, kw: dict[str, Any]) -> h5py.Dataset:
    """Create dataset ``name`` with ``kw`` (chunks, gzip 1, shuffle or not) and write ``arr`` chunk by chunk,
    each filtered here (:func:`_filtered_chunk`); without filters in ``kw``, a plain write.

    Edge chunks are padded to the full chunk shape with zeros, as HDF5 stores
    them; readers see only the dataset's extent.
    """
    if kw.get("compression") != "gzip" or kw.get("compression_opts") != 1:
        return g.create_dataset(name, data=arr, **kw)
    arr = np.ascontiguousarray(arr)
    ds = g.create_dataset(name, shape=arr.shape, dtype=arr.dtype, **kw)
    chunks = ds.chunks
    shuffle = bool(kw.get("shuffle"))
    counts = [-(-n // c) for n, c in zip(arr.shape, chunks)]
    for index in np.ndindex(*counts):
        start = tuple(i * c for i, c in zip(index, chunks))
        block = arr[tuple(slice(s0, s0 + c) for s0, c in zip(start, chunks))]
        if block.shape != chunks:
            full = np.zeros(chunks, dtype=arr.dtype)
            full[tuple(slice(0, n) for n in block.shape)] = block
            block = full
        ds.id.write_direct_chunk(start, _filtered_chunk(block, shuffle), 0)
    return ds


def _write_toolpath(g: h5py.Group, tp: Toolpath, *, full: bool) -> None:
    names = _TOOLPATH_ARRAYS + (_TOOLPATH_EXTRA if full else ())
    for name in names:
        arr = np.asarray(getattr(tp, name))
        _write_filtered(g, name, arr, _rows_kwargs(arr))
    if full:
        g.create_dataset("curves", data=np.asarray(tp.curves, dtype=CURVE_DTYPE))


def _write(f: h5py.File, r: PartResult) -> None:
    f.attrs["tpath_format"] = PART_FORMAT
    f.attrs["schema_version"] = np.int32(SCHEMA_VERSION)
    f.attrs["part_id"] = r.part_id
    f.attrs["status"] = r.status
    f.attrs["error"] = r.error or ""
    f.attrs["warnings_json"] = json.dumps(list(r.warnings))
    _set_attrs(f.create_group("provenance"), r.provenance)
    _set_attrs(f.create_group("mesh"), r.mesh_info)
    if r.image is not None:
        im = f.create_group("image")
        for name in _IMAGE_ARRAYS:
            arr = np.asarray(getattr(r.image, name)).astype(_IMAGE_DTYPES[name], copy=False)
            _write_filtered(im, name, arr, _image_kwargs(arr.shape, name))
        im.attrs["resolution_px_per_mm"] = float(r.image.resolution_px_per_mm)
        im.attrs["margin_mm"] = float(r.image.margin_mm)
        im.attrs["origin_mm"] = np.asarray(r.image.origin_mm, dtype=np.float64)
    if r.image is not None or len(r.regions):
        f.create_dataset("regions", data=np.asarray(r.regions, dtype=REGION_DTYPE))
    if r.toolpath is not None:
        _write_toolpath(f.create_group("toolpath"), r.toolpath, full=True)
    if r.metrics:
        _set_attrs(f.create_group("metrics"), r.metrics)
    if r.benchmarks:
        bg = f.create_group("benchmarks")
        for name, bench in r.benchmarks.items():
            g = bg.create_group(name)
            _write_toolpath(g, bench.toolpath, full=False)
            _set_attrs(g, bench.metrics)
    if r.scallop is not None:
        vg = f.create_group("verify")
        s = np.asarray(r.scallop, dtype=np.float32)
        _write_filtered(vg, "scallop", s, _image_kwargs(s.shape))
        vg["scallop"].attrs["units"] = "mm"
    if r.residual is not None:
        vg = f["verify"] if "verify" in f else f.create_group("verify")
        s = np.asarray(r.residual, dtype=np.float32)
        _write_filtered(vg, "residual", s, _image_kwargs(s.shape))
        vg["residual"].attrs["units"] = "mm"


def write_part(path: str | Path, result: PartResult) -> Path:
    """Write a part file atomically (temporary name in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_beside(path)
    try:
        with h5py.File(tmp, "w") as f:
            _write(f, result)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def part_to_bytes(result: PartResult) -> bytes:
    """The HDF5 file image of a part file, e.g. to ship a result from a remote worker."""
    buf = _io.BytesIO()
    with h5py.File(buf, "w") as f:
        _write(f, result)
    return buf.getvalue()


def _attrs_dict(obj: h5py.HLObject) -> dict[str, Any]:
    out = {}
    for k, v in obj.attrs.items():
        if isinstance(v, bytes):
            v = v.decode("utf-8")
        elif isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    return out


def open_hdf5(path: str | Path) -> h5py.File:
    """Open a tpath HDF5 file read-only, or raise TpathError with one plain reason (no such file, a
    directory, not HDF5)."""
    p = Path(path)
    if not p.is_file():
        raise TpathError(f"{path}: {'is a directory, not a tpath file' if p.is_dir() else 'no such file'}")
    try:
        return h5py.File(path, "r")
    except OSError:  # h5py's text carries its C-library errno dump; the reason is plain
        raise TpathError(f"{path}: not an HDF5 file (a tpath part file is written by `tpath plan` or `tpath run`)") from None


def _open(path: str | Path) -> h5py.File:
    f = open_hdf5(path)
    fmt = f.attrs.get("tpath_format", "")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt != PART_FORMAT:
        f.close()
        raise TpathError(f"{path}: not a tpath part file (tpath_format = {fmt!r}, expected {PART_FORMAT!r})")
    return f


def read_part_attrs(path: str | Path) -> dict[str, Any]:
    """Root, /provenance, /mesh and /metrics attributes of a part file (no datasets read).

    Returns a dict with keys ``root``, ``provenance``, ``mesh``, ``metrics``.
    """
    with _open(path) as f:
        return {
            "root": _attrs_dict(f),
            "provenance": _attrs_dict(f["provenance"]) if "provenance" in f else {},
            "mesh": _attrs_dict(f["mesh"]) if "mesh" in f else {},
            "metrics": _attrs_dict(f["metrics"]) if "metrics" in f else {},
        }


def _read_toolpath(g: h5py.Group, *, full: bool) -> Toolpath:
    kw = {name: g[name][()] for name in _TOOLPATH_ARRAYS}
    n = kw["cc"].shape[0]
    if full:
        kw["region_id"] = g["region_id"][()]
        kw["curve_id"] = g["curve_id"][()]
        kw["curves"] = g["curves"][()]
    else:
        kw["region_id"] = np.full(n, -1, dtype=np.int32)
        kw["curve_id"] = np.full(n, -1, dtype=np.int32)
    return Toolpath(**kw)


def read_part(path: str | Path) -> PartResult:
    """Read a whole part file back into a :class:`PartResult`."""
    with _open(path) as f:
        root = _attrs_dict(f)
        r = PartResult(part_id=str(root.get("part_id", "")), status=str(root.get("status", "")), error=str(root.get("error", "")))
        r.warnings = json.loads(root.get("warnings_json", "[]") or "[]")
        r.provenance = _attrs_dict(f["provenance"]) if "provenance" in f else {}
        r.mesh_info = _attrs_dict(f["mesh"]) if "mesh" in f else {}
        if "image" in f:
            im = f["image"]
            r.image = ImageResult(
                zmap=im["zmap"][()],
                mask=im["mask"][()].astype(bool),
                inclination=im["inclination"][()],
                mean_curvature=im["mean_curvature"][()],
                labels=im["labels"][()],
                resolution_px_per_mm=float(im.attrs["resolution_px_per_mm"]),
                margin_mm=float(im.attrs["margin_mm"]),
                origin_mm=tuple(float(v) for v in im.attrs["origin_mm"]),
            )
        if "regions" in f:
            r.regions = f["regions"][()]
        if "toolpath" in f:
            r.toolpath = _read_toolpath(f["toolpath"], full=True)
        r.metrics = _attrs_dict(f["metrics"]) if "metrics" in f else {}
        if "benchmarks" in f:
            for name, g in f["benchmarks"].items():
                r.benchmarks[name] = Benchmark(_read_toolpath(g, full=False), _attrs_dict(g))
        if "verify" in f and "scallop" in f["verify"]:
            r.scallop = f["verify"]["scallop"][()]
        if "verify" in f and "residual" in f["verify"]:
            r.residual = f["verify"]["residual"][()]
    return r
