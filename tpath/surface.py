"""The :class:`Surface`: a validated triangle surface in WCS mm, Z up, its
constructors from arrays, functions and height maps, and the open-surface
half of projectability (SPEC 2.2).

Every way in -- :func:`load` (files; see :mod:`tpath.loading`, one module per
kind of source), :meth:`Surface.from_function`, :meth:`Surface.from_parametric`,
:meth:`Surface.from_heightmap` or the constructor -- goes through the same
validation (:mod:`tpath.loading.validation`), and bad data raises
:class:`~tpath.errors.SurfaceError` with a one-line message
``"<file or name>: <reason>"``, never another exception.

flips an open surface whose area-weighted mean normal points down (one
global flip; the winding is assumed consistent, as it is for CAD exports),
and :func:`open_surface_projectability` reports whether every face then has
n_z > 1e-9 and the area fraction of those that do not. Closed solids are
judged by their top skin with the ray-cast Z-map, elsewhere.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from .errors import SurfaceError  # noqa: F401  (re-exported)
from .loading.validation import (  # noqa: F401  (re-exported)
    _CHUNK,
    DEFAULT_MAX_FACES,
    DEGENERATE_REL_TOL,
    MAX_ABS_COORD_MM,
    MAX_FILE_BYTES,
    NZ_TOL,
    _face_geometry,
    _fail,
    _finite_number,
    _merged_face_indices,
    _positive_number,
    _run_starts,
    _validate,
    _wrap,
)
from .loading.meshes import _trimesh

if TYPE_CHECKING:
    import trimesh

log = logging.getLogger(__name__)


def _grid_faces(ny: int, nx: int) -> np.ndarray:
    """(2 (ny-1)(nx-1), 3) int64 triangles of a full ny x nx vertex grid, +Z-facing
    when the grid's columns run along +X and rows along +Y (vertex id = iy*nx + ix)."""
    iy, ix = np.mgrid[0 : ny - 1, 0 : nx - 1]
    a = (iy * nx + ix).ravel()
    b, c, d = a + 1, a + nx, a + nx + 1
    return np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.int64)


def _as_count(n: Any, label: str) -> tuple[int, int]:
    """n or (nx, ny) -> (nx, ny), each >= 2 samples."""
    if np.ndim(n) == 0:
        nx = ny = n
    else:
        if len(n) != 2:
            raise _fail(label, f"n: expected an int or (nx, ny), got {n!r}")
        nx, ny = n
    try:
        nx_i, ny_i = int(nx), int(ny)
    except (TypeError, ValueError):
        raise _fail(label, f"n: expected integers, got {n!r}") from None
    if nx_i != nx or ny_i != ny or nx_i < 2 or ny_i < 2:
        raise _fail(label, f"n: expected integer sample counts >= 2 per side, got {n!r}")
    return nx_i, ny_i


def _as_limits(lim: Any, what: str, label: str) -> tuple[float, float]:
    try:
        lo, hi = (float(t) for t in lim)
    except (TypeError, ValueError):
        raise _fail(label, f"{what}: expected (min, max), got {lim!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise _fail(label, f"{what}: expected finite min < max, got {lim!r}")
    return lo, hi


# --------------------------------------------------------------------------- Surface


class Surface:
    """A validated triangle surface in WCS millimetres, Z up.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The triangles. Zero-area faces and unused vertices are removed (then
        ``mesh`` is a new Trimesh, built with ``process=False``); otherwise
        the given object is kept as is.
    name : str
        Part name (file stem for loaded files).
    source : pathlib.Path or None
        File it came from.
    kind : {"mesh", "heightmap", "function"}
    max_faces : int
        Face limit (default 20 million).
    meta : dict, optional
        Free-form provenance (format, pixel size of a height map, ...).

    Attributes
    ----------
    dropped_degenerate_faces : int
        Zero-area faces removed by validation.
    orientation_flipped : bool
        True on a surface returned flipped by :func:`orient_open_surface`.

    Raises
    ------
    SurfaceError
        For NaN/inf or absurdly large coordinates, no faces, only degenerate
        faces, bad index arrays or too many faces.
    """

    KINDS = ("mesh", "heightmap", "function")

    def __init__(
        self,
        mesh: trimesh.Trimesh,
        *,
        name: str = "surface",
        source: str | Path | None = None,
        kind: str = "mesh",
        max_faces: int = DEFAULT_MAX_FACES,
        meta: dict | None = None,
    ) -> None:
        label = str(source) if source is not None else str(name)
        if not isinstance(mesh, _trimesh().Trimesh):
            raise _fail(label, f"expected a trimesh.Trimesh, got {type(mesh).__name__}")
        if kind not in self.KINDS:
            raise _fail(label, f"kind: expected one of {self.KINDS}, got {kind!r}")
        v, f, areas, normals, n_deg, changed = _validate(mesh.vertices, mesh.faces, label, max_faces)
        self._init(v, f, None if changed else mesh, name=str(name), source=source, kind=kind, areas=areas,
                   normals=normals, dropped=n_deg, meta=meta)

    def _init(self, vertices, faces, mesh, *, name, source, kind, areas, normals, dropped, meta, flipped=False) -> None:
        self._vertices = np.asarray(vertices, dtype=np.float64).view(np.ndarray)
        self._faces = np.asarray(faces, dtype=np.int64).view(np.ndarray)
        self._mesh = mesh
        self.name = name
        self.source = Path(source) if source is not None else None
        self.kind = kind
        self.meta = dict(meta or {})
        self.dropped_degenerate_faces = int(dropped)
        self.orientation_flipped = bool(flipped)
        self._areas = areas
        self._normals = normals
        self._topo: dict[str, Any] | None = None

    @classmethod
    def _trusted(cls, vertices, faces, *, areas, normals, **kw) -> Surface:
        """Build from arrays already validated (internal fast path)."""
        obj = cls.__new__(cls)
        obj._init(vertices, faces, None, areas=areas, normals=normals, **kw)
        return obj

    @property
    def mesh(self) -> trimesh.Trimesh:
        """The triangles as a :class:`trimesh.Trimesh` (built on first use, ``process=False``)."""
        if self._mesh is None:
            self._mesh = _trimesh().Trimesh(vertices=self._vertices, faces=self._faces, process=False, validate=False)
        return self._mesh

    # ----------------------------------------------------------------- arrays

    @property
    def label(self) -> str:
        """What error messages call this surface: the file path, else the name."""
        return str(self.source) if self.source is not None else self.name

    @property
    def vertices(self) -> np.ndarray:
        """(V, 3) float64 mm."""
        return self._vertices

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) int64 vertex indices, right-handed (normal = (b-a) x (c-a))."""
        return self._faces

    @property
    def n_faces(self) -> int:
        return int(self._faces.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self._vertices.shape[0])

    @property
    def face_normals(self) -> np.ndarray:
        """(F, 3) float64 unit normals from the winding."""
        return self._normals

    @property
    def face_areas(self) -> np.ndarray:
        """(F,) float64 mm^2."""
        return self._areas

    @property
    def area_mm2(self) -> float:
        return float(self._areas.sum())

    @property
    def bounds_mm(self) -> np.ndarray:
        """(2, 3) float64: [[xmin, ymin, zmin], [xmax, ymax, zmax]] mm."""
        v = self.vertices
        return np.stack([v.min(axis=0), v.max(axis=0)])

    # ----------------------------------------------------------------- topology

    def _topology(self) -> dict[str, Any]:
        if self._topo is None:
            fm, nv = _merged_face_indices(self.vertices, self.faces)
            a = fm.ravel()
            b = fm[:, [1, 2, 0]].ravel()
            directed = np.sort(a * nv + b)
            undirected = np.sort(np.minimum(a, b) * nv + np.maximum(a, b))
            starts = _run_starts(undirected)
            counts = np.diff(np.append(starts, undirected.size))
            self._topo = {
                "watertight": bool((counts == 2).all()),
                "winding_consistent": bool(_run_starts(directed).size == directed.size),
                "n_boundary_edges": int((counts == 1).sum()),
                "n_nonmanifold_edges": int((counts > 2).sum()),
                "n_merged_vertices": nv,
            }
        return self._topo

    @property
    def watertight(self) -> bool:
        """Every edge (on exactly merged vertices) is shared by exactly two faces."""
        return self._topology()["watertight"]

    @property
    def winding_consistent(self) -> bool:
        """No directed edge is used twice (neighbouring faces agree on their winding)."""
        return self._topology()["winding_consistent"]

    @property
    def n_boundary_edges(self) -> int:
        return self._topology()["n_boundary_edges"]

    @property
    def signed_volume_mm3(self) -> float:
        """Signed enclosed volume (positive for outward normals; meaningful when watertight)."""
        v, f = self.vertices, self.faces
        total = 0.0
        for s in range(0, f.shape[0], _CHUNK):
            ff = f[s : s + _CHUNK]
            total += float(np.einsum("ij,ij->", v[ff[:, 0]], np.cross(v[ff[:, 1]], v[ff[:, 2]])))
        return total / 6.0

    def mean_normal_z(self) -> float:
        """Area-weighted mean of n_z (= projected XY area / total area with signs)."""
        return float(np.dot(self._areas, self._normals[:, 2]) / self._areas.sum())

    def info(self) -> dict[str, Any]:
        """Plain-type summary for provenance (``mesh_info``)."""
        b = self.bounds_mm
        return {
            "name": self.name,
            "source": str(self.source) if self.source is not None else None,
            "kind": self.kind,
            "n_vertices": self.n_vertices,
            "n_faces": self.n_faces,
            "watertight": self.watertight,
            "winding_consistent": self.winding_consistent,
            "n_boundary_edges": self.n_boundary_edges,
            "dropped_degenerate_faces": self.dropped_degenerate_faces,
            "orientation_flipped": self.orientation_flipped,
            "area_mm2": self.area_mm2,
            "bounds_min_mm": b[0].tolist(),
            "bounds_max_mm": b[1].tolist(),
            **{k: v for k, v in self.meta.items() if isinstance(v, (str, int, float, bool))},
        }

    def flipped(self) -> Surface:
        """The same surface with every face's winding reversed (normals negated)."""
        return Surface._trusted(
            self.vertices, self.faces[:, ::-1].copy(), areas=self._areas, normals=-self._normals,
            name=self.name, source=self.source, kind=self.kind, dropped=self.dropped_degenerate_faces,
            meta=self.meta, flipped=not self.orientation_flipped,
        )

    def __repr__(self) -> str:
        return (f"Surface(name={self.name!r}, kind={self.kind!r}, n_faces={self.n_faces}, "
                f"n_vertices={self.n_vertices}, source={self.source!r})")

    # ----------------------------------------------------------------- constructors

    @classmethod
    def from_arrays(cls, vertices: Any, faces: Any, *, name: str = "surface", source=None,
                    kind: str = "mesh", max_faces: int = DEFAULT_MAX_FACES) -> Surface:
        """From (V, 3) float vertices (mm) and (F, 3) int faces."""
        label = str(source) if source is not None else name
        if kind not in cls.KINDS:
            raise _fail(label, f"kind: expected one of {cls.KINDS}, got {kind!r}")
        v, f, areas, normals, n_deg, _ = _validate(vertices, faces, label, max_faces)
        return cls._trusted(v, f, areas=areas, normals=normals, name=name, source=source, kind=kind,
                            dropped=n_deg, meta=None)

    @classmethod
    def from_function(
        cls,
        f: Callable[[np.ndarray, np.ndarray], np.ndarray],
        xlim: tuple[float, float],
        ylim: tuple[float, float],
        n: int | tuple[int, int],
        *,
        name: str = "function",
        max_faces: int = DEFAULT_MAX_FACES,
    ) -> Surface:
        """Sample z = f(x, y) on a regular grid and triangulate it.

        Parameters
        ----------
        f : callable
            Vectorised: ``f(X, Y)`` with X, Y (ny, nx) float64 mm returns z
            (ny, nx) mm (a scalar is broadcast). Every value must be finite.
        xlim, ylim : (min, max) mm
            The rectangle; both ends are sampled.
        n : int or (nx, ny)
            Samples (vertices) per side, >= 2; the mesh has nx*ny vertices and
            2 (nx-1)(ny-1) triangles, +Z-facing. Vertex ``iy*nx + ix`` lies at
            (x_ix, y_iy, f(x_ix, y_iy)) exactly.
        """
        nx, ny = _as_count(n, name)
        x0, x1 = _as_limits(xlim, "xlim", name)
        y0, y1 = _as_limits(ylim, "ylim", name)
        if 2 * (nx - 1) * (ny - 1) > max_faces:
            raise _fail(name, f"{2 * (nx - 1) * (ny - 1)} faces is above the limit max_faces={max_faces}")
        X, Y = np.meshgrid(np.linspace(x0, x1, nx), np.linspace(y0, y1, ny))
        try:
            with np.errstate(all="ignore"):
                Z = np.asarray(f(X, Y), dtype=np.float64)
        except SurfaceError:
            raise
        except Exception as exc:  # user code: report, never crash a batch
            raise _fail(name, f"f(x, y) raised {type(exc).__name__}: {exc}") from None
        try:
            Z = np.broadcast_to(Z, X.shape)
        except ValueError:
            raise _fail(name, f"f(x, y) returned shape {Z.shape}, expected {X.shape}") from None
        bad = ~np.isfinite(Z)
        if bad.any():
            raise _fail(name, f"f(x, y) gave {int(bad.sum())} NaN or infinite heights")
        v = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
        surf = cls.from_arrays(v, _grid_faces(ny, nx), name=name, kind="function", max_faces=max_faces)
        surf.meta.update(generator="function", nx=nx, ny=ny)
        return surf

    @classmethod
    def from_parametric(
        cls,
        f: Callable[[np.ndarray, np.ndarray], Any],
        ulim: tuple[float, float],
        vlim: tuple[float, float],
        n: int | tuple[int, int],
        *,
        name: str = "parametric",
        max_faces: int = DEFAULT_MAX_FACES,
    ) -> Surface:
        """Sample a parametric patch (x, y, z) = f(u, v) on a regular (u, v) grid.

        ``f(U, V)`` with U, V (nv, nu) returns (X, Y, Z) as a tuple/array of
        shape (3, nv, nu) or an array (nv, nu, 3), mm. n is the number of
        samples per side (nu, nv). Winding follows the (u, v) grid, then every
        face is flipped if the area-weighted mean normal points down (so that
        most of the area faces +Z). Zero-area faces (e.g. at a pole) are dropped.
        """
        nu, nv = _as_count(n, name)
        u0, u1 = _as_limits(ulim, "ulim", name)
        v0, v1 = _as_limits(vlim, "vlim", name)
        if 2 * (nu - 1) * (nv - 1) > max_faces:
            raise _fail(name, f"{2 * (nu - 1) * (nv - 1)} faces is above the limit max_faces={max_faces}")
        U, V = np.meshgrid(np.linspace(u0, u1, nu), np.linspace(v0, v1, nv))
        try:
            with np.errstate(all="ignore"):
                P = np.asarray(f(U, V), dtype=np.float64)
        except Exception as exc:
            raise _fail(name, f"f(u, v) raised {type(exc).__name__}: {exc}") from None
        if P.shape == (3, nv, nu):
            P = np.moveaxis(P, 0, -1)
        if P.shape != (nv, nu, 3):
            raise _fail(name, f"f(u, v) returned shape {P.shape}, expected (3, {nv}, {nu}) or ({nv}, {nu}, 3)")
        bad = ~np.isfinite(P).all(axis=-1)
        if bad.any():
            raise _fail(name, f"f(u, v) gave {int(bad.sum())} points with NaN or infinite coordinates")
        surf = cls.from_arrays(P.reshape(-1, 3), _grid_faces(nv, nu), name=name, kind="function",
                               max_faces=max_faces)
        if surf.mean_normal_z() < 0:
            surf = surf.flipped()
            surf.orientation_flipped = False  # the winding is ours to choose, not a repair
        surf.meta.update(generator="parametric", nu=nu, nv=nv)
        return surf

    @classmethod
    def from_heightmap(
        cls,
        z: Any,
        *,
        pixel_mm: float,
        z_scale_mm: float = 1.0,
        z_offset_mm: float = 0.0,
        origin_mm: tuple[float, float] = (0.0, 0.0),
        mask: Any = None,
        name: str = "heightmap",
        source: str | Path | None = None,
        max_faces: int = DEFAULT_MAX_FACES,
    ) -> Surface:
        """Triangulate a height map.

        Parameters
        ----------
        z : (H, W) array, any real dtype
            Heights in raw units; row 0 is the lowest Y. Non-finite values are
            holes.
        pixel_mm : float
            Sample spacing (mm) along X and Y.
        z_scale_mm, z_offset_mm : float
            Height in mm = z * z_scale_mm + z_offset_mm.
        origin_mm : (x0, y0)
            Bottom-left corner of the image; sample (iy, ix) lies at
            (x0 + (ix + 0.5) pixel_mm, y0 + (iy + 0.5) pixel_mm).
        mask : (H, W) bool, optional
            True where the surface exists (and-ed with finiteness).

        Returns
        -------
        Surface with kind "heightmap": one vertex per valid sample, two
        +Z-facing triangles per 2 x 2 block of valid samples (diagonal from
        (iy, ix) to (iy+1, ix+1)), one triangle per block with three.
        """
        label = str(source) if source is not None else name
        try:
            zr = np.asarray(z)
        except Exception as exc:
            raise _fail(label, f"heights are not an array ({exc})") from None
        if zr.ndim != 2:
            raise _fail(label, f"height map: expected a 2-D (H, W) array, got shape {zr.shape}")
        if zr.dtype.kind not in "biuf":
            raise _fail(label, f"height map: expected real numbers, got dtype {zr.dtype}")
        H, W = zr.shape
        if H < 2 or W < 2:
            raise _fail(label, f"height map: needs at least 2 x 2 samples, got {H} x {W}")
        if 2 * (H - 1) * (W - 1) > max_faces:
            raise _fail(label, f"height map {H} x {W} gives up to {2 * (H - 1) * (W - 1)} faces, "
                               f"above the limit max_faces={max_faces}")
        p = _positive_number(pixel_mm, "pixel_mm", label)
        zs = _finite_number(z_scale_mm, "z_scale_mm", label)
        if zs == 0:
            raise _fail(label, "z_scale_mm: expected a non-zero number, got 0")
        zo = _finite_number(z_offset_mm, "z_offset_mm", label)
        try:
            ox, oy = (float(t) for t in origin_mm)
        except (TypeError, ValueError):
            raise _fail(label, f"origin_mm: expected (x0, y0), got {origin_mm!r}") from None
        if not (math.isfinite(ox) and math.isfinite(oy)):
            raise _fail(label, f"origin_mm: expected finite numbers, got {origin_mm!r}")

        zmm = zr.astype(np.float64) * zs + zo
        valid = np.isfinite(zmm)
        if mask is not None:
            m = np.asarray(mask)
            if m.shape != zr.shape:
                raise _fail(label, f"mask: expected shape {zr.shape}, got {m.shape}")
            valid &= m.astype(bool)
        if not valid.any():
            raise _fail(label, "no faces: the height map has no valid samples")

        ids = np.full((H, W), -1, dtype=np.int64)
        ids[valid] = np.arange(int(valid.sum()))
        iy, ix = np.nonzero(valid)
        verts = np.column_stack([ox + (ix + 0.5) * p, oy + (iy + 0.5) * p, zmm[iy, ix]])

        a, b = ids[:-1, :-1], ids[:-1, 1:]
        c, d = ids[1:, :-1], ids[1:, 1:]
        va, vb, vc, vd = a >= 0, b >= 0, c >= 0, d >= 0
        full = va & vb & vc & vd
        tris = [np.stack([a[full], b[full], d[full]], 1), np.stack([a[full], d[full], c[full]], 1)]
        three = (va.astype(np.int8) + vb + vc + vd) == 3
        for miss, (p1, p2, p3) in (
            (~va, (b, d, c)), (~vb, (a, d, c)), (~vc, (a, b, d)), (~vd, (a, b, c))
        ):
            sel = three & miss
            tris.append(np.stack([p1[sel], p2[sel], p3[sel]], 1))
        faces = np.concatenate(tris).astype(np.int64)
        if faces.shape[0] == 0:
            raise _fail(label, "no faces: no 2 x 2 block of valid samples in the height map")
        surf = cls.from_arrays(verts, faces, name=name, source=source, kind="heightmap",
                               max_faces=max_faces)
        surf.meta.update(pixel_mm=p, z_scale_mm=zs, z_offset_mm=zo, origin_x_mm=ox, origin_y_mm=oy,
                         height_px=H, width_px=W)
        return surf

# --------------------------------------------------------------------------- projectability


def orient_open_surface(surface: Surface) -> Surface:
    """Orient a surface so that most of its area faces +Z.

    Open surface: if the area-weighted mean n_z is negative, every face is
    flipped (one global flip; the winding is assumed consistent, see
    ``Surface.winding_consistent``). Closed (watertight) solid: flipped if its
    signed volume is negative, so that normals point outwards. Returns the
    input object when nothing changes, else a new Surface with
    ``orientation_flipped`` set.
    """
    if surface.watertight:
        flip = surface.signed_volume_mm3 < 0
    else:
        flip = surface.mean_normal_z() < 0
    if flip:
        log.info("%s: flipped all %d faces (inverted orientation)", surface.label, surface.n_faces)
        return surface.flipped()
    return surface


def open_surface_projectability(surface: Surface) -> tuple[bool, float]:
    """Paper Eq. 1 for an open surface: does every face point up after orientation?

    The surface is oriented first (:func:`orient_open_surface`); faces with
    n_z <= 1e-9 (vertical or downward) make it non-projectable.

    Returns
    -------
    projectable : bool
        True when no face has n_z <= 1e-9.
    bad_area_fraction : float
        Area of those faces / total area (vertical faces included, so it can
        exceed 0.5 on a nearly balanced surface such as an open head scan).

    A watertight solid always has downward faces, so this answers False for
    it; judge a closed solid by its top skin instead (ray-cast Z-map).
    """
    s = orient_open_surface(surface) if not surface.watertight else surface
    bad = s.face_normals[:, 2] <= NZ_TOL
    frac = float(s.face_areas[bad].sum() / s.face_areas.sum())
    return (not bool(bad.any())), frac


# --------------------------------------------------------------------------- loading (tpath.loading)

from .loading import (  # noqa: E402,F401  (the file loaders, re-exported: tpath.surface.load stays)
    CAD_SUFFIXES,
    HEIGHTMAP_SUFFIXES,
    MESH_SUFFIXES,
    SIDECAR_KEYS,
    SUPPORTED_SUFFIXES,
    load,
)
