"""Shared validation of every surface source (SPEC 2.1): the one-line errors,
the checks and clean-up of a triangle mesh, and its exact-coordinate topology.

Bad data raises :class:`~tpath.errors.SurfaceError` with a one-line message
``"<file or name>: <reason>"``, never another exception:

- NaN or infinite coordinates, coordinates beyond ``MAX_ABS_COORD_MM``
  (1e6 mm), no faces, only zero-area faces;
- more than ``max_faces`` faces (default ``DEFAULT_MAX_FACES`` = 20 million).

Zero-area faces among good ones are dropped (their count is kept in
``Surface.dropped_degenerate_faces``); a face is degenerate when twice its
area is at most 1e-12 times its longest edge squared (scale-free, so it is
zero to float64 rounding). Vertices no face uses are removed. Topology
(``watertight``, ``winding_consistent``, ``n_boundary_edges``) is computed on
vertices merged by exact coordinates, so an STL's triangle soup is judged
like an indexed mesh.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from ..errors import SurfaceError

log = logging.getLogger("tpath.surface")

DEFAULT_MAX_FACES = 20_000_000
MAX_FILE_BYTES = 2 * 1024**3
MAX_ABS_COORD_MM = 1e6
NZ_TOL = 1e-9
DEGENERATE_REL_TOL = 1e-12

_CHUNK = 1 << 20

def _fail(label: object, reason: str) -> SurfaceError:
    """A SurfaceError with the one-line message ``"<label>: <reason>"``."""
    text = " ".join(str(reason).split())
    if len(text) > 300:
        text = text[:297] + "..."
    return SurfaceError(f"{label}: {text}")


def _wrap(label: object, what: str, exc: BaseException) -> SurfaceError:
    msg = str(exc) or "no details"
    return _fail(label, f"cannot read as {what}: {type(exc).__name__}: {msg}")


# --------------------------------------------------------------------------- geometry


def _face_geometry(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cross products and longest squared edge per face.

    v : (V, 3) float64; f : (F, 3) int64. Returns cross (F, 3) float64
    (= 2 area * unit normal, right-handed winding) and emax2 (F,) float64.
    Chunked so that big meshes never hold more than a few (2**20, 3) temporaries.
    """
    n = f.shape[0]
    cross = np.empty((n, 3), dtype=np.float64)
    emax2 = np.empty(n, dtype=np.float64)
    for s in range(0, n, _CHUNK):
        ff = f[s : s + _CHUNK]
        a, b, c = v[ff[:, 0]], v[ff[:, 1]], v[ff[:, 2]]
        e1, e2, e3 = b - a, c - a, c - b
        out = cross[s : s + _CHUNK]
        out[:, 0] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
        out[:, 1] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
        out[:, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        emax2[s : s + _CHUNK] = np.maximum(
            np.maximum(np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e2, e2)),
            np.einsum("ij,ij->i", e3, e3),
        )
    return cross, emax2


def _validate(
    vertices: Any, faces: Any, label: object, max_faces: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, bool]:
    """Check and clean a triangle mesh.

    Returns (vertices (V,3) float64, faces (F,3) int64, face_areas (F,) mm^2,
    face_normals (F,3) unit, dropped_degenerate_faces, changed).
    """
    try:
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces)
    except (TypeError, ValueError) as exc:
        raise _fail(label, f"vertices/faces are not numeric arrays ({exc})") from None
    if v.ndim != 2 or v.shape[1] != 3:
        raise _fail(label, f"vertices: expected shape (V, 3), got {v.shape}")
    if f.size == 0:
        raise _fail(label, "no faces (the file holds no triangles)")
    if f.ndim != 2 or f.shape[1] != 3:
        raise _fail(label, f"faces: expected shape (F, 3) triangles, got {f.shape}")
    if f.dtype.kind not in "iu":
        raise _fail(label, f"faces: expected integer vertex indices, got {f.dtype}")
    f = f.astype(np.int64, copy=False)
    if f.shape[0] > max_faces:
        raise _fail(label, f"{f.shape[0]} faces is above the limit max_faces={max_faces}")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise _fail(label, f"face vertex index out of range [0, {v.shape[0]})")

    used = np.zeros(v.shape[0], dtype=bool)
    used[f.ravel()] = True
    vu = v[used]
    bad = ~np.isfinite(vu).all(axis=1)
    if bad.any():
        raise _fail(label, f"{int(bad.sum())} vertices have NaN or infinite coordinates")
    big = float(np.abs(vu).max())
    if big > MAX_ABS_COORD_MM:
        raise _fail(label, f"coordinates up to {big:.3g} mm exceed the limit of {MAX_ABS_COORD_MM:.0e} mm "
                           "(wrong units?)")

    cross, emax2 = _face_geometry(v, f)
    twice_area = np.sqrt(np.einsum("ij,ij->i", cross, cross))
    degenerate = twice_area <= DEGENERATE_REL_TOL * emax2
    n_deg = int(degenerate.sum())
    if n_deg == f.shape[0]:
        raise _fail(label, f"all {n_deg} faces are degenerate (zero area)")
    changed = False
    if n_deg:
        keep = ~degenerate
        f, cross, twice_area = f[keep], cross[keep], twice_area[keep]
        used[:] = False
        used[f.ravel()] = True
        log.info("%s: dropped %d degenerate (zero-area) faces of %d", label, n_deg, n_deg + f.shape[0])
        changed = True
    if not used.all():
        remap = np.cumsum(used) - 1
        f = remap[f]
        v = v[used]
        changed = True
    normals = cross / twice_area[:, None]
    return v, f, 0.5 * twice_area, normals, n_deg, changed


def _run_starts(sorted_keys: np.ndarray) -> np.ndarray:
    """Start indices of the runs of equal values in a sorted 1-D array."""
    flag = np.empty(sorted_keys.size, dtype=bool)
    flag[:1] = True
    np.not_equal(sorted_keys[1:], sorted_keys[:-1], out=flag[1:])
    return np.flatnonzero(flag)


def _merged_face_indices(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, int]:
    """Faces re-indexed onto vertices merged by exact coordinates (-0.0 == 0.0).

    Rows are grouped by a 64-bit hash of their bits (one sort), then every row
    is compared with its group's first row; a hash collision (never seen in
    practice) falls back to an exact row-wise unique.
    """
    vv = np.ascontiguousarray(v + 0.0)
    bits = vv.view(np.uint64)
    h = bits[:, 0] * np.uint64(0x9E3779B97F4A7C15)
    h ^= (bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F)) >> np.uint64(7)
    h ^= bits[:, 1] * np.uint64(0x165667B19E3779F9)
    h ^= (bits[:, 2] * np.uint64(0x27D4EB2F165667C5)) >> np.uint64(13)
    h ^= bits[:, 2] * np.uint64(0x85EBCA77C2B2AE63)
    order = np.argsort(h)
    starts = _run_starts(h[order])
    gid_sorted = np.zeros(order.size, dtype=np.int64)
    gid_sorted[starts[1:]] = 1
    np.cumsum(gid_sorted, out=gid_sorted)
    inv = np.empty(order.size, dtype=np.int64)
    inv[order] = gid_sorted
    rep = order[starts][inv]  # first row of each vertex's group
    if not (vv[rep] == vv).all():
        keys = vv.view(np.dtype((np.void, vv.dtype.itemsize * 3))).ravel()
        _, inv = np.unique(keys, return_inverse=True)
        inv = inv.reshape(-1)
        return inv[f], int(inv.max()) + 1
    return inv[f], int(starts.size)



def _finite_number(x: Any, what: str, label: object) -> float:
    if isinstance(x, bool):
        raise _fail(label, f"{what}: expected a number, got {x!r}")
    try:
        val = float(x)
    except (TypeError, ValueError):
        raise _fail(label, f"{what}: expected a number, got {x!r}") from None
    if not math.isfinite(val):
        raise _fail(label, f"{what}: expected a finite number, got {x!r}")
    return val


def _positive_number(x: Any, what: str, label: object) -> float:
    val = _finite_number(x, what, label)
    if val <= 0:
        raise _fail(label, f"{what}: expected a positive number, got {x!r}")
    return val

