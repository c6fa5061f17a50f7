"""CAD B-rep files (.step .stp .iges .igs .brep) through gmsh's OpenCASCADE.

The file is read by OpenCASCADE (the kernel bundled in the ``gmsh`` wheel),
which converts the file's own length unit to mm (OpenCASCADE's
``xstep.cascade.unit``, MM by default: an IGES in inches comes in at 25.4 times
its numbers). Every B-rep face is then tessellated by OpenCASCADE's
``BRepMesh`` (gmsh's ``mesh.importStl``) at a chordal tolerance (the largest
distance between a triangle and the exact face, mm) and an angular limit (the
largest angle between the normals of neighbouring triangles' edges, deg): the
``[cad]`` config's ``tessellation_tolerance_mm`` and ``tessellation_angle_deg``.
The triangles' vertices lie on the exact faces; a triangle's interior lies
within the tolerance of its face, and so does a Z-map rasterised from them
(to the tolerance over the cosine of the slope).

Orientation: each face's triangles follow that face's orientation in the
file; faces whose winding disagrees with a neighbour's across a shared edge
are flipped (one walk over the faces' adjacency, the first face of each
connected piece kept), then a closed piece is turned outward (positive
volume) and an open piece so that most of its area faces +Z. Solids thus
machine their top skin as meshes do; shells and loose surfaces are open
surfaces.

gmsh holds global state and prints to the terminal, and OpenCASCADE writes
its transfer statistics straight to file descriptor 1. So gmsh is imported
on the first CAD file only (a mesh catalogue never pays its import), is
initialised once per process, cleared before and after every part, and
every call into it runs with file descriptor 1 pointed at a temporary file,
whose text goes to the debug log. Parts are loaded in the process that plans
them (batch and Dask workers get the file's bytes and write them to a
temporary file with the same suffix, as for meshes).

Bad files raise :class:`~tpath.errors.SurfaceError` with one line: not a
STEP/IGES/BREP file (by its header), truncated (no end section), unreadable
by OpenCASCADE, no surfaces (curves or points only), tessellation failed.
"""

from __future__ import annotations

import ctypes
import logging
import math
import os
import re
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .validation import DEGENERATE_REL_TOL, _face_geometry, _fail, _merged_face_indices, _run_starts

if TYPE_CHECKING:
    from ..surface import Surface

log = logging.getLogger("tpath.surface")

CAD_READ_SUFFIXES = (".step", ".stp", ".iges", ".igs", ".brep")
#: chordal tolerance of the tessellation (mm): a fifth of the 0.1 mm pixel of the default image
DEFAULT_TOLERANCE_MM = 0.005
#: angular limit of the tessellation (deg)
DEFAULT_ANGLE_DEG = 15.0

_FORMAT = {".step": "step", ".stp": "step", ".iges": "iges", ".igs": "iges", ".brep": "brep"}
_LOCK = threading.Lock()
_STATE: dict[str, Any] = {"ready": False}


# --------------------------------------------------------------------------- gmsh session


def _gmsh():
    """The gmsh module, initialised once per process (no config files, no SIGINT handler, quiet)."""
    import gmsh

    if not _STATE["ready"]:
        with _quiet_stdout():
            gmsh.initialize(["-noenv"], readConfigFiles=False, interruptible=False)
            gmsh.option.setNumber("General.Terminal", 0)
            gmsh.option.setNumber("General.Verbosity", 1)
        _STATE["ready"] = True
    return gmsh


def tessellator() -> str:
    """'gmsh <version>, OpenCASCADE <version>' of the loaded gmsh (imports it)."""
    if "tessellator" not in _STATE:
        gmsh = _gmsh()
        info = gmsh.option.getString("General.BuildInfo")
        m = re.search(r"OCC version:\s*([0-9.]+)", info)
        _STATE["tessellator"] = f"gmsh {gmsh.__version__}, OpenCASCADE {m.group(1) if m else 'unknown'}"
    return _STATE["tessellator"]


@contextmanager
def _quiet_stdout():
    """File descriptor 1 points at a temporary file inside the block; its text goes to the debug log.

    OpenCASCADE prints with C++ streams straight to descriptor 1, past
    ``sys.stdout``; the C stdio buffers are flushed before the descriptor is
    given back so that nothing written inside arrives later on the terminal.
    """
    try:
        sys.stdout.flush()
    except (AttributeError, ValueError, OSError):
        pass
    saved = os.dup(1)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 1)
        try:
            yield
        finally:
            try:
                ctypes.CDLL(None).fflush(None)
            except (OSError, AttributeError):
                pass
            os.dup2(saved, 1)
            os.close(saved)
            sink.seek(0)
            text = sink.read(1 << 16).decode("utf-8", "replace")
            if text.strip():
                log.debug("OpenCASCADE/gmsh output: %s", " | ".join(t.strip() for t in text.splitlines() if t.strip()))


# --------------------------------------------------------------------------- header checks


def _check_header(p: Path, fmt: str, label: str) -> None:
    """Refuse a file that is not the format its suffix says, or that is cut short, before OpenCASCADE sees it."""
    size = p.stat().st_size
    with p.open("rb") as fh:
        head = fh.read(4096)
        fh.seek(max(0, size - 4096))
        tail = fh.read()
    if b"\x00" in head:
        raise _fail(label, f"not a {fmt.upper()} file (binary data)")
    if fmt == "step":
        if not head.lstrip().upper().startswith(b"ISO-10303-21"):
            raise _fail(label, "not a STEP file (no ISO-10303-21 header)")
        if b"END-ISO-10303-21" not in tail.upper():
            raise _fail(label, "truncated STEP file (no END-ISO-10303-21 at its end)")
    elif fmt == "iges":
        lines = [ln for ln in head.decode("latin-1").splitlines() if ln.strip()]
        if not lines or len(lines[0]) < 73 or lines[0][72] not in "SG":
            raise _fail(label, "not an IGES file (no 80-column start section)")
        last = [ln for ln in tail.decode("latin-1").splitlines() if ln.strip()]
        if not last or len(last[-1]) < 73 or last[-1][72] != "T":
            raise _fail(label, "truncated IGES file (no terminate section at its end)")
    elif fmt == "brep":
        text = head.lstrip()
        if not (text.startswith(b"DBRep_DrawableShape") or text.startswith(b"CASCADE Topology")):
            raise _fail(label, "not a BREP file (no CASCADE Topology header)")


def _file_units(p: Path, fmt: str) -> str:
    """The length unit the file declares (best effort, for provenance): 'mm', 'inch', 'm', ... or ''."""
    with p.open("rb") as fh:
        head = fh.read(1 << 20).decode("latin-1")
    if fmt == "iges":
        g = "".join(ln[:72] for ln in head.splitlines() if len(ln) >= 73 and ln[72] == "G")
        m = re.search(r"\d+H(INCH|IN|MM|M|FT|MI|KM|MIL|UM|CM|UIN)\s*,", g, re.IGNORECASE)
        return m.group(1).lower() if m else ""
    if fmt == "step":
        up = head.upper()
        m = re.search(r"CONVERSION_BASED_UNIT\s*\(\s*'([A-Z]+)'", up)
        if m and "LENGTH_UNIT" in up[max(0, m.start() - 200) : m.end() + 200]:
            return m.group(1).lower()
        m = re.search(r"LENGTH_UNIT\s*\(\s*\)\s*NAMED_UNIT\s*\(\s*\*\s*\)\s*SI_UNIT\s*\(\s*(\.[A-Z]+\.|\$)\s*,\s*\.METRE\.", up)
        if m:
            return {".MILLI.": "mm", ".CENTI.": "cm", ".MICRO.": "um", "$": "m"}.get(m.group(1), m.group(1).strip(".").lower() + "m")
    return ""


# --------------------------------------------------------------------------- loading


def load_cad(
    p: Path,
    suffix: str,
    label: str,
    stem: str,
    max_faces: int,
    *,
    tolerance_mm: float | None = None,
    angle_deg: float | None = None,
) -> Surface:
    """Read and tessellate a B-rep file into a :class:`~tpath.surface.Surface` (kind "mesh"), mm.

    tolerance_mm : chordal tolerance (mm, > 0); angle_deg : angular limit
    (deg, in (0, 90]). ``Surface.meta`` gets ``source_format``,
    ``tessellator``, ``tessellation_tolerance_mm``,
    ``tessellation_angle_deg``, ``n_cad_faces`` (B-rep faces tessellated),
    ``n_cad_solids``, ``source_units`` (as the file declares them, '' when
    not found), ``n_faces_flipped_for_consistency`` and ``tessellation_s``
    (wall time of reading and tessellating, s).
    """
    from ..surface import Surface

    tol = DEFAULT_TOLERANCE_MM if tolerance_mm is None else float(tolerance_mm)
    ang = DEFAULT_ANGLE_DEG if angle_deg is None else float(angle_deg)
    if not (tol > 0 and math.isfinite(tol)):
        raise _fail(label, f"tessellation tolerance: expected > 0 mm, got {tolerance_mm!r}")
    if not 0 < ang <= 90:
        raise _fail(label, f"tessellation angle: expected in (0, 90] deg, got {angle_deg!r}")
    fmt = _FORMAT[suffix]
    _check_header(p, fmt, label)
    units = _file_units(p, fmt)
    t0 = time.perf_counter()
    with _LOCK:
        gmsh = _gmsh()
        try:
            verts, faces, face_of, n_cad, n_solids = _tessellate(gmsh, p, label, fmt, tol, ang, max_faces)
        finally:
            with _quiet_stdout():
                gmsh.clear()
    seconds = time.perf_counter() - t0
    verts, faces, face_of, n_split = _conformed(verts, faces, face_of, tol)
    cross, emax2 = _face_geometry(verts, faces)
    good = np.sqrt(np.einsum("ij,ij->i", cross, cross)) > DEGENERATE_REL_TOL * emax2  # as validation drops them
    faces, face_of = faces[good], face_of[good]
    faces, n_flipped = _orient(verts, faces, face_of, n_cad)
    faces, face_of, n_folded, n_turned = _unfolded(verts, faces, face_of)
    if n_folded or n_turned:
        log.info("%s: dropped %d folded sliver triangles along open B-rep boundaries, turned %d inverted ones",
                 label, n_folded, n_turned)
    surf = Surface.from_arrays(verts, faces, name=stem, source=p, kind="mesh", max_faces=max_faces)
    surf.meta.update(
        format=suffix[1:],
        source_format=fmt,
        tessellator=tessellator(),
        tessellation_tolerance_mm=tol,
        tessellation_angle_deg=ang,
        n_cad_faces=int(n_cad),
        n_cad_solids=int(n_solids),
        source_units=units,
        n_faces_flipped_for_consistency=int(n_flipped),
        n_edges_conformed=int(n_split),
        n_folded_dropped=int(n_folded),
        n_inverted_turned=int(n_turned),
        tessellation_s=float(seconds),
    )
    log.info("%s: %s, %d B-rep faces tessellated into %d triangles at %g mm / %g deg in %.2f s",
             label, fmt.upper(), n_cad, surf.n_faces, tol, ang, seconds)
    return surf


def _tessellate(gmsh, p: Path, label: str, fmt: str, tol: float, ang: float, max_faces: int):
    """Import and tessellate in gmsh; (V, 3) float64 mm, (F, 3) int64, (F,) int64 B-rep face index, counts."""
    with _quiet_stdout():
        gmsh.clear()
        gmsh.model.add("tpath")
        try:
            gmsh.model.occ.importShapes(str(p), highestDimOnly=False)
            gmsh.model.occ.synchronize()
        except Exception as exc:  # gmsh raises Exception with OpenCASCADE's last error
            reason = str(exc).strip() or "no details"
            raise _fail(label, f"OpenCASCADE cannot read the {fmt.upper()} file ({reason})") from None
        surfaces = [t for _d, t in gmsh.model.getEntities(2)]
        n_solids = len(gmsh.model.getEntities(3))
        if not surfaces:
            n_curves = len(gmsh.model.getEntities(1))
            n_points = len(gmsh.model.getEntities(0))
            raise _fail(label, f"no surfaces: the {fmt.upper()} file holds {n_curves} curves and {n_points} "
                               "points but no faces to machine")
        gmsh.option.setNumber("Mesh.StlLinearDeflectionRelative", 0)
        gmsh.option.setNumber("Mesh.StlLinearDeflection", tol)
        gmsh.option.setNumber("Mesh.StlAngularDeflection", math.radians(ang))
        try:
            gmsh.model.mesh.importStl()
            tags, coords, _ = gmsh.model.mesh.getNodes()
            tris, owner = [], []
            for k, s in enumerate(surfaces):
                types, _etags, ntags = gmsh.model.mesh.getElements(2, s)
                for typ, nt in zip(types, ntags):
                    if typ == 2 and len(nt):
                        tris.append(np.asarray(nt, dtype=np.int64).reshape(-1, 3))
                        owner.append(np.full(len(nt) // 3, k, dtype=np.int64))
        except Exception as exc:
            reason = str(exc).strip() or "no details"
            raise _fail(label, f"tessellation failed ({reason})") from None
    if not tris:
        raise _fail(label, f"tessellation failed: OpenCASCADE made no triangles of its {len(surfaces)} faces")
    tri = np.concatenate(tris)
    if tri.shape[0] > max_faces:
        raise _fail(label, f"the tessellation has {tri.shape[0]} triangles, above the limit max_faces={max_faces} "
                           "(raise [cad] tessellation_tolerance_mm)")
    tags = np.asarray(tags, dtype=np.int64)
    order = np.argsort(tags, kind="stable")
    pos = np.searchsorted(tags[order], tri)
    if (pos >= tags.size).any() or (tags[order][np.minimum(pos, tags.size - 1)] != tri).any():
        raise _fail(label, "tessellation failed: triangles refer to missing nodes")
    verts = _welded(np.asarray(coords, dtype=np.float64).reshape(-1, 3))
    n_meshed = len({int(o[0]) for o in owner})
    return verts, order[pos], np.concatenate(owner), n_meshed, n_solids


#: B-rep faces' tessellations meet on their shared edges at the same points to about this share of the part's size
WELD_REL_TOL = 1e-7


def _welded(verts: np.ndarray) -> np.ndarray:
    """(V, 3) float64 with the points closer than ``WELD_REL_TOL`` x the part's extent set to one of them.

    Each B-rep face's triangulation has its own nodes; those on a shared edge
    are the same points up to rounding of each face's parametrisation. Welding
    them (k-d tree pairs, connected groups) makes a closed solid watertight
    on exact coordinates, as :class:`~tpath.surface.Surface` judges it.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    if verts.shape[0] < 2:
        return verts
    span = float(np.ptp(verts, axis=0).max())
    r = max(WELD_REL_TOL * span, 1e-12)
    pairs = cKDTree(verts).query_pairs(r, output_type="ndarray")
    if pairs.shape[0] == 0:
        return verts
    n = verts.shape[0]
    g = coo_matrix((np.ones(pairs.shape[0], dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _n, group = connected_components(g, directed=False)
    first = np.full(_n, n, dtype=np.int64)
    np.minimum.at(first, group, np.arange(n))
    return verts[first[group]]


def _conformed(verts: np.ndarray, faces: np.ndarray, face_of: np.ndarray, tol: float, passes: int = 6):
    """Split triangles at the T-junctions between B-rep faces, so that the triangles meet edge to edge.

    OpenCASCADE tessellates each B-rep face on its own, so the two faces along
    a shared B-rep edge may place different points on it: a triangle edge
    (a, b) of one face has, between a and b, points of the other face lying
    within the chordal tolerance of the segment. Each such edge's triangle
    (a, b, c) becomes the fan (a, m1, c), (m1, m2, c), ..., (mk, b, c) through
    those points (ordered along a -> b; one edge per triangle per pass, the
    fans keep the winding). Without this the slivers between a chord and the
    other face's points (up to the tolerance wide) let Z-map rays through to
    the underside. Works on exactly merged vertices.

    Returns verts (V', 3) float64, faces (F', 3) int64, face_of (F',) and the
    number of triangle edges split.
    """
    from scipy.spatial import cKDTree

    fm, nv = _merged_face_indices(verts, faces)
    v = np.empty((nv, 3), dtype=np.float64)
    v[fm.ravel()] = verts[faces.ravel()]
    f, owner = fm, face_of
    span = float(np.ptp(v, axis=0).max()) if nv else 1.0
    dmax = 2.0 * tol + 1e-7 * span
    n_split = 0
    for _ in range(passes):
        a = f.ravel()
        b = f[:, [1, 2, 0]].ravel()
        key = np.minimum(a, b) * nv + np.maximum(a, b)
        order = np.argsort(key, kind="stable")
        starts = _run_starts(key[order])
        counts = np.diff(np.append(starts, key.size))
        bnd = order[starts[counts == 1]]  # directed edge ids (3 t + k) used once
        if bnd.size == 0:
            break
        ea, eb = a[bnd], b[bnd]
        bv = np.unique(np.concatenate([ea, eb]))
        pa, pb = v[ea], v[eb]
        mid, half = 0.5 * (pa + pb), 0.5 * np.linalg.norm(pb - pa, axis=1)
        near = cKDTree(mid).sparse_distance_matrix(cKDTree(v[bv]), float(half.max()) + dmax, output_type="ndarray")
        ei, pj = near["i"].astype(np.int64), bv[near["j"]]
        d = pb[ei] - pa[ei]
        s_ = np.einsum("ij,ij->i", v[pj] - pa[ei], d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
        off = np.linalg.norm(v[pj] - (pa[ei] + s_[:, None] * d), axis=1)
        keep = (s_ > 1e-9) & (s_ < 1 - 1e-9) & (off <= dmax) & (pj != ea[ei]) & (pj != eb[ei])
        ei, pj, s_ = ei[keep], pj[keep], s_[keep]
        if ei.size == 0:
            break
        tri = bnd[ei] // 3
        # one edge per triangle per pass: the first edge (in edge order) of each triangle with points on it
        edge_first = np.unique(ei)
        tri_e = bnd[edge_first] // 3
        _u, first = np.unique(tri_e, return_index=True)
        chosen = np.zeros(bnd.size, dtype=bool)
        chosen[edge_first[first]] = True
        sel = chosen[ei]
        ei, pj, s_, tri = ei[sel], pj[sel], s_[sel], tri[sel]
        o = np.lexsort((s_, ei))
        ei, pj, tri = ei[o], pj[o], tri[o]
        new_edge = np.ones(ei.size, dtype=bool)
        new_edge[1:] = ei[1:] != ei[:-1]
        k = bnd[ei] % 3
        c = f[tri, (k + 2) % 3]
        prev = np.where(new_edge, ea[ei], np.roll(pj, 1))
        last = np.ones(ei.size, dtype=bool)
        last[:-1] = ei[1:] != ei[:-1]
        fan = np.concatenate([np.stack([prev, pj, c], 1), np.stack([pj[last], eb[ei[last]], c[last]], 1)])
        fan_owner = np.concatenate([owner[tri], owner[tri[last]]])
        drop = np.zeros(f.shape[0], dtype=bool)
        drop[tri] = True
        f = np.concatenate([f[~drop], fan])
        owner = np.concatenate([owner[~drop], fan_owner])
        n_split += int(last.sum())
    return v, f, owner, n_split


def _unfolded(verts: np.ndarray, faces: np.ndarray, face_of: np.ndarray, passes: int = 8):
    """Drop the folded slivers OpenCASCADE leaves along some trimmed open boundaries.

    A triangle that has an open (boundary) edge and whose normal points
    against that of a neighbour in the same B-rep face (dot < 0 across the
    shared edge) is a fold of the tessellation, not of the face: it is
    removed (the boundary then runs along its other edges, within its
    height -- a fraction of a mm -- of the trim curve), pass after pass. A
    triangle inside a face that points against two or three of its
    neighbours is inverted: its winding is turned (no smooth face bends by
    more than 90 degrees between neighbouring triangles at a 15 degree
    angular limit). Returns faces, face_of, the number of triangles dropped
    and the number turned.
    """
    fm, nv = _merged_face_indices(verts, faces)
    faces = faces.copy()
    dropped = turned = 0
    for _ in range(passes):
        v0, v1, v2 = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
        n = np.cross(v1 - v0, v2 - v0)
        n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
        a = fm.ravel()
        b = fm[:, [1, 2, 0]].ravel()
        key = np.minimum(a, b) * nv + np.maximum(a, b)
        order = np.argsort(key, kind="stable")
        starts = _run_starts(key[order])
        counts = np.diff(np.append(starts, key.size))
        on_boundary = np.zeros(faces.shape[0], dtype=bool)
        on_boundary[order[starts[counts == 1]] // 3] = True
        two = starts[counts == 2]
        t1, t2 = order[two] // 3, order[two + 1] // 3
        fold = (np.einsum("ij,ij->i", n[t1], n[t2]) < 0) & (face_of[t1] == face_of[t2])
        bad = np.zeros(faces.shape[0], dtype=bool)
        bad[t1[fold & on_boundary[t1]]] = True
        bad[t2[fold & on_boundary[t2]]] = True
        folds = np.bincount(np.concatenate([t1[fold], t2[fold]]), minlength=faces.shape[0])
        turn = ~on_boundary & (folds >= 2)  # inverted inside the face: against two or three neighbours
        if not bad.any() and not turn.any():
            break
        dropped += int(bad.sum())
        turned += int(turn.sum())
        faces[turn] = faces[turn][:, ::-1]
        fm[turn] = fm[turn][:, ::-1]
        faces, fm, face_of = faces[~bad], fm[~bad], face_of[~bad]
    return faces, face_of, dropped, turned


def _orient(verts: np.ndarray, faces: np.ndarray, face_of: np.ndarray, n_cad: int) -> tuple[np.ndarray, int]:
    """Make the winding consistent across B-rep faces, then closed pieces outward and open ones +Z-up.

    verts (V, 3) float64; faces (F, 3) int64; face_of (F,) B-rep face index of
    each triangle. Returns the faces (F, 3) int64 and the number of B-rep
    faces flipped. The triangles of one B-rep face share its orientation, so
    the walk runs over B-rep faces (a few hundred), not triangles.
    """
    fm, nv = _merged_face_indices(verts, faces)
    ids = np.unique(face_of)
    remap = np.full(int(ids.max()) + 1, -1, dtype=np.int64)
    remap[ids] = np.arange(ids.size)
    owner = remap[face_of]
    k = ids.size
    a = fm.ravel()
    b = fm[:, [1, 2, 0]].ravel()
    tri_owner = np.repeat(owner, 3)
    key = np.minimum(a, b) * nv + np.maximum(a, b)
    forward = a < b
    order = np.argsort(key, kind="stable")
    ks = key[order]
    starts = _run_starts(ks)
    counts = np.diff(np.append(starts, ks.size))
    two = starts[counts == 2]
    o1, o2 = tri_owner[order[two]], tri_owner[order[two + 1]]
    cross = o1 != o2
    same = forward[order[two]] == forward[order[two + 1]]  # same direction: windings disagree
    pairs = np.unique(np.stack([o1[cross], o2[cross], same[cross].astype(np.int64)], 1), axis=0)
    adj: list[list[tuple[int, int]]] = [[] for _ in range(k)]
    for i, j, s in pairs.tolist():  # over pairs of B-rep faces
        adj[i].append((j, s))
        adj[j].append((i, s))
    flip = np.zeros(k, dtype=bool)
    piece = np.full(k, -1, dtype=np.int64)
    n_pieces = 0
    for root in range(k):  # a walk over the B-rep faces' adjacency
        if piece[root] >= 0:
            continue
        piece[root] = n_pieces
        stack = [root]
        while stack:
            i = stack.pop()
            for j, s in adj[i]:
                if piece[j] < 0:
                    piece[j] = n_pieces
                    flip[j] = flip[i] ^ bool(s)
                    stack.append(j)
        n_pieces += 1
    out = faces.copy()
    sel = flip[owner]
    out[sel] = out[sel][:, ::-1]
    # closed pieces outward, open pieces facing +Z (per piece of B-rep faces)
    tri_piece = piece[owner]
    v0, v1, v2 = verts[out[:, 0]], verts[out[:, 1]], verts[out[:, 2]]
    cross_v = np.cross(v1 - v0, v2 - v0)
    vol = np.bincount(tri_piece, weights=np.einsum("ij,ij->i", v0, np.cross(v1, v2)), minlength=n_pieces)
    nz = np.bincount(tri_piece, weights=cross_v[:, 2], minlength=n_pieces)
    edge_piece = np.repeat(tri_piece, 3)[order]
    open_edge = np.zeros(n_pieces, dtype=bool)
    single = starts[counts == 1]
    open_edge[edge_piece[single]] = True
    turn = np.where(open_edge, nz < 0, vol < 0)
    sel2 = turn[tri_piece]
    out[sel2] = out[sel2][:, ::-1]
    flipped_faces = flip ^ turn[piece]
    return out, int(flipped_faces.sum())
