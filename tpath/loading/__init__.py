"""Surface files in: one module per kind of source, beside the shared validation.

- :mod:`tpath.loading.meshes`: triangle meshes through trimesh (a binary STL
  through numpy);
- :mod:`tpath.loading.heightmaps`: height maps with their JSON sidecar;
- :mod:`tpath.loading.cad`: STEP, IGES and BREP B-rep files through gmsh's
  OpenCASCADE, tessellated to a chordal tolerance (gmsh is imported only for
  them);
- :mod:`tpath.loading.validation`: the checks every source goes through and
  the one-line :class:`~tpath.errors.SurfaceError` ``"<file>: <reason>"``.

:func:`load` picks the module by the file's suffix (case-insensitive) and
checks what is common to all: the file exists, is not empty and is below
``max_bytes``. Other CAD formats (Parasolid, ACIS, Rhino, native CAD files)
are refused by name, with a hint to export to STEP.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import SurfaceError
from .cad import CAD_READ_SUFFIXES
from .heightmaps import HEIGHTMAP_SUFFIXES, SIDECAR_KEYS
from .meshes import MESH_SUFFIXES
from .validation import DEFAULT_MAX_FACES, MAX_FILE_BYTES, _fail, _wrap

if TYPE_CHECKING:
    from ..surface import Surface

log = logging.getLogger("tpath.surface")

SUPPORTED_SUFFIXES = MESH_SUFFIXES + HEIGHTMAP_SUFFIXES + CAD_READ_SUFFIXES
#: B-rep suffixes: the readable ones first, then formats refused by name
CAD_SUFFIXES = CAD_READ_SUFFIXES + (".x_t", ".x_b", ".sat", ".3dm", ".ipt", ".sldprt", ".prt", ".catpart")

__all__ = ["CAD_SUFFIXES", "HEIGHTMAP_SUFFIXES", "MESH_SUFFIXES", "SIDECAR_KEYS", "SUPPORTED_SUFFIXES", "load"]


def load(
    path: str | Path,
    *,
    max_faces: int = DEFAULT_MAX_FACES,
    max_bytes: int = MAX_FILE_BYTES,
    name: str | None = None,
    tessellation_tolerance_mm: float | None = None,
    tessellation_angle_deg: float | None = None,
) -> Surface:
    """Read a mesh, height map or CAD file into a validated :class:`Surface`.

    Parameters
    ----------
    path : str or Path
        One of ``SUPPORTED_SUFFIXES`` (case-insensitive): .stl .obj .ply .off
        .glb .gltf .3mf (through trimesh; a scene is flattened into one mesh
        with its node transforms; coordinates are taken as mm as stored) or
        .npy .tif .tiff .png height maps (sidecar ``<stem>.json``, see the
        :mod:`tpath.loading.heightmaps`) or .step .stp .iges .igs .brep B-rep
        files (:mod:`tpath.loading.cad`; the file's units are converted to mm).
        3MF needs the optional ``lxml`` package.
    max_faces : int
        Face limit, default 20 million (checked from the header for STL, PLY
        and OFF before parsing).
    max_bytes : int
        File size limit, default 2 GiB.
    tessellation_tolerance_mm, tessellation_angle_deg : float, optional
        Chordal tolerance (mm) and angular limit (deg) of a CAD file's
        tessellation; default ``tpath.loading.cad.DEFAULT_TOLERANCE_MM`` and
        ``DEFAULT_ANGLE_DEG`` (the ``[cad]`` config's defaults).
    name : str, optional
        Part name; default the file stem.

    Raises
    ------
    SurfaceError
        ``"<path>: <reason>"`` for anything unusable.
    """
    p = Path(path)
    label = str(p)
    if not p.exists():
        raise _fail(label, "no such file")
    if p.is_dir():
        raise _fail(label, "is a directory, expected a surface file")
    suffix = p.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        supported = " ".join(SUPPORTED_SUFFIXES)
        if suffix in CAD_SUFFIXES:
            raise _fail(label, f"unsupported format {suffix} (a CAD B-rep file: export it to STEP, or to "
                               f"STL/OBJ/PLY); supported: {supported}")
        raise _fail(label, f"unsupported format {suffix or '(no suffix)'}; supported: {supported}")
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise _fail(label, f"cannot read: {exc.strerror or exc}") from None
    if size == 0:
        raise _fail(label, "empty file (0 bytes)")
    if size > max_bytes:
        raise _fail(label, f"file is {size / 2**30:.2f} GiB, above the limit of {max_bytes / 2**30:.2f} GiB")
    stem = name if name is not None else p.stem
    try:
        if suffix in HEIGHTMAP_SUFFIXES:
            from .heightmaps import _load_heightmap

            surf = _load_heightmap(p, suffix, label, stem, max_faces)
        elif suffix in CAD_READ_SUFFIXES:
            from .cad import load_cad

            surf = load_cad(p, suffix, label, stem, max_faces, tolerance_mm=tessellation_tolerance_mm,
                            angle_deg=tessellation_angle_deg)
        else:
            from .meshes import _load_mesh

            surf = _load_mesh(p, suffix, label, stem, max_faces, size)
    except SurfaceError:
        raise
    except MemoryError:
        raise _fail(label, "out of memory while reading") from None
    except Exception as exc:  # anything a parser throws on bad data
        raise _wrap(label, suffix[1:].upper(), exc) from None
    surf.meta.setdefault("format", suffix[1:])
    surf.meta["file_bytes"] = int(size)
    log.debug("loaded %s: %d faces, %d vertices", label, surf.n_faces, surf.n_vertices)
    return surf

