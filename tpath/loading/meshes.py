"""Meshes through trimesh (.stl .obj .ply .off .glb .gltf .3mf), with the checks
made before a parser sees the bytes.

- missing, empty (0 bytes), unreadable or unparsable files;
- a binary STL whose header claims more triangles than the file holds (the
  80-byte header and uint32 count are checked against the file size before
  anything is allocated), an ASCII STL without facets;
- more than ``max_faces`` faces, checked from the header where the format has
  one (STL, PLY, OFF).

A binary STL is read by numpy (no trimesh import). Otherwise the mesh is kept
as given (trimesh's ``process=False``): vertices are not merged and faces are
not reordered; a scene is flattened into one mesh with its node transforms.
Coordinates are taken as mm as stored.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .validation import _fail

log = logging.getLogger("tpath.surface")

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf", ".3mf")

def _trimesh():
    """trimesh, imported on first use: a binary STL never needs it (its import takes ~0.5 s)."""
    import trimesh

    return trimesh

_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])


def _check_stl(p: Path, label: str, size: int, max_faces: int) -> tuple[str, int]:
    """Decide binary vs ASCII STL from the header and the file size.

    Returns ("binary", n_triangles) or ("ascii", -1); raises for truncated or
    facet-less files and for counts above max_faces, before any allocation.
    """
    with p.open("rb") as fh:
        head = fh.read(84)
    starts_solid = head.lstrip()[:5].lower() == b"solid"
    if len(head) == 84:
        count = int(np.frombuffer(head, dtype="<u4", count=1, offset=80)[0])
        need = 84 + 50 * count
        if size == need:
            if count == 0:
                raise _fail(label, "no faces (binary STL with 0 triangles)")
            if count > max_faces:
                raise _fail(label, f"binary STL holds {count} triangles, above the limit max_faces={max_faces}")
            return "binary", count
    else:
        count, need = -1, -1
    if starts_solid:
        if not _file_contains(p, b"facet"):
            raise _fail(label, "ASCII STL has no facets (no triangles)")
        return "ascii", -1
    if count < 0:
        raise _fail(label, f"truncated STL: {size} bytes, shorter than the 84-byte binary header")
    if size > need and count > 0:
        if count > max_faces:
            raise _fail(label, f"binary STL holds {count} triangles, above the limit max_faces={max_faces}")
        log.warning("%s: %d bytes after the %d triangles the header counts; ignored", label, size - need, count)
        return "binary", count
    raise _fail(label, f"truncated or corrupt binary STL: the header claims {count} triangles "
                       f"({need} bytes) but the file holds {size} bytes")


def _file_contains(p: Path, token: bytes, chunk: int = 1 << 20) -> bool:
    tail = b""
    with p.open("rb") as fh:
        while True:
            block = fh.read(chunk)
            if not block:
                return False
            if token in tail + block:
                return True
            tail = block[-len(token) :]


def _check_text(p: Path, label: str, what: str, nbytes: int = 65536) -> None:
    """Refuse binary or non-UTF-8 data in a text format before a parser guesses at it."""
    import codecs

    with p.open("rb") as fh:
        head = fh.read(nbytes)
    try:
        text = codecs.getincrementaldecoder("utf-8")().decode(head, final=len(head) < nbytes)
    except UnicodeDecodeError:
        raise _fail(label, f"not a {what} text file (binary or non-UTF-8 data)") from None
    if "\x00" in text:
        raise _fail(label, f"not a {what} text file (binary data)")
    if what == ".gltf" and not text.lstrip().startswith("{"):
        raise _fail(label, "not a .gltf file (expected a JSON object)")


def _header_face_count(p: Path, suffix: str) -> int | None:
    """Face count claimed by a PLY or OFF header, or None if not found."""
    with p.open("rb") as fh:
        head = fh.read(65536)
    if suffix == ".ply":
        end = head.find(b"end_header")
        text = head[: end if end >= 0 else len(head)].decode("latin-1")
        for line in text.splitlines():
            parts = line.split()
            if len(parts) == 3 and parts[0] == "element" and parts[1] == "face":
                try:
                    return int(parts[2])
                except ValueError:
                    return None
        return None
    if suffix == ".off":
        lines = [ln.split("#")[0].strip() for ln in head.decode("latin-1").splitlines()]
        lines = [ln for ln in lines if ln]
        if not lines:
            return None
        first = lines[0].split()
        if first and first[0].upper().endswith("OFF"):
            nums = first[1:] if len(first) > 1 else (lines[1].split() if len(lines) > 1 else [])
        else:
            return None
        try:
            return int(nums[1])
        except (IndexError, ValueError):
            return None
    return None


def _load_mesh(p: Path, suffix: str, label: str, stem: str, max_faces: int, size: int) -> "Surface":
    meta: dict[str, Any] = {}
    if suffix == ".stl":
        kind, count = _check_stl(p, label, size, max_faces)
        if kind == "binary":
            rec = np.fromfile(p, dtype=_STL_RECORD, count=count, offset=84)
            if rec.shape[0] != count:  # file changed under us
                raise _fail(label, f"truncated binary STL: read {rec.shape[0]} of {count} triangles")
            verts = rec["vertices"].reshape(-1, 3).astype(np.float64)
            faces = np.arange(3 * count, dtype=np.int64).reshape(-1, 3)
            meta["stl"] = "binary"
            return _surface_from_arrays(verts, faces, label, stem, p, max_faces, meta)
        _check_text(p, label, "ASCII .stl")
        meta["stl"] = "ascii"
    elif suffix in (".ply", ".off"):
        if suffix == ".off":
            _check_text(p, label, suffix)
        claimed = _header_face_count(p, suffix)
        if claimed is not None and claimed > max_faces:
            raise _fail(label, f"header claims {claimed} faces, above the limit max_faces={max_faces}")
    elif suffix in (".obj", ".gltf"):
        _check_text(p, label, suffix)
    elif suffix == ".3mf" and "3mf" not in _trimesh().available_formats():
        raise _fail(label, "reading 3MF needs the optional lxml package (pip install lxml), "
                           "or export the part to STL/OBJ/PLY")

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with np.errstate(all="ignore"):
            loaded = _trimesh().load(str(p), file_type=suffix[1:], process=False)
    verts, faces = _flatten(loaded, label)
    return _surface_from_arrays(verts, faces, label, stem, p, max_faces, meta)


def _flatten(loaded: Any, label: str) -> tuple[np.ndarray, np.ndarray]:
    """A Trimesh or a Scene (node transforms applied) -> one vertex/face array pair."""
    trimesh = _trimesh()
    if isinstance(loaded, trimesh.Trimesh):
        return np.asarray(loaded.vertices, dtype=np.float64), np.asarray(loaded.faces)
    if isinstance(loaded, trimesh.Scene):
        vs, fs, offset = [], [], 0
        skipped: set[str] = set()
        for node in loaded.graph.nodes_geometry:
            transform, gname = loaded.graph[node]
            geom = loaded.geometry.get(gname)
            if not isinstance(geom, trimesh.Trimesh):
                skipped.add(type(geom).__name__)
                continue
            if len(geom.faces) == 0:
                continue
            T = np.asarray(transform, dtype=np.float64)
            v = np.asarray(geom.vertices, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]
            f = np.asarray(geom.faces, dtype=np.int64)
            if np.linalg.det(T[:3, :3]) < 0:
                f = f[:, ::-1]
            vs.append(v)
            fs.append(f + offset)
            offset += v.shape[0]
        if skipped:
            log.info("%s: ignored non-mesh geometry: %s", label, ", ".join(sorted(skipped)))
        if not fs:
            what = f" (only {', '.join(sorted(skipped))})" if skipped else ""
            raise _fail(label, f"no faces: the file holds no triangle mesh{what}")
        return np.concatenate(vs), np.concatenate(fs)
    raise _fail(label, f"no faces: the file holds no triangle mesh (got {type(loaded).__name__})")


def _surface_from_arrays(verts, faces, label, stem, p, max_faces, meta) -> "Surface":
    from ..surface import Surface

    s = Surface.from_arrays(verts, faces, name=stem, source=p, kind="mesh", max_faces=max_faces)
    s.meta.update(meta)
    return s


