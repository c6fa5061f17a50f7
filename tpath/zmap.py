"""Z-map image of a surface (SPEC 1 and 2.3): the height of the surface on the ray through each pixel centre.

With the surface's XY bounds [xmin, xmax] x [ymin, ymax], resolution sigma
(px/mm) and margin Delta (mm): x0 = xmin - Delta, y0 = ymin - Delta,
W = ceil((xmax - xmin + 2 Delta) sigma), H = ceil((ymax - ymin + 2 Delta) sigma).
Arrays are indexed [iy, ix]; the centre of pixel (iy, ix) is
(x0 + (ix + 0.5)/sigma, y0 + (iy + 0.5)/sigma); row 0 is the lowest Y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import runtime
from .errors import ConfigError, SurfaceError


@dataclass
class ZMap:
    """A Z-map image.

    z : (H, W) float32, mm; NaN where the ray misses the surface.
    mask : (H, W) bool; True where the ray hits the surface.
    origin_mm : (x0, y0), mm, the lower-left corner of pixel (0, 0).
    resolution : px/mm.
    """

    z: np.ndarray
    mask: np.ndarray
    origin_mm: tuple[float, float]
    resolution: float
    margin_mm: float = 0.0

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.z.shape)  # type: ignore[return-value]

    @property
    def pixel_area_mm2(self) -> float:
        return 1.0 / self.resolution**2

    def xy_of(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """WCS x, y (mm) of (fractional) pixel coordinates; integer values are pixel centres."""
        x = self.origin_mm[0] + (np.asarray(cols, dtype=np.float64) + 0.5) / self.resolution
        y = self.origin_mm[1] + (np.asarray(rows, dtype=np.float64) + 0.5) / self.resolution
        return x, y

    def pixel_of(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fractional (row, col) of WCS points (mm); the inverse of :meth:`xy_of`."""
        col = (np.asarray(x, dtype=np.float64) - self.origin_mm[0]) * self.resolution - 0.5
        row = (np.asarray(y, dtype=np.float64) - self.origin_mm[1]) * self.resolution - 0.5
        return row, col

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """WCS x (W,) and y (H,) of the pixel centres."""
        h, w = self.shape
        x = self.origin_mm[0] + (np.arange(w) + 0.5) / self.resolution
        y = self.origin_mm[1] + (np.arange(h) + 0.5) / self.resolution
        return x, y


def kept(zm: ZMap, name: str, build, key=None):
    """What ``build()`` makes from a Z-map, made once and kept on the ZMap object under ``name`` (with ``key``
    for results that also depend on settings): tied to its ``z`` and ``mask`` arrays, so a new array makes
    it again. For the derived grids and tables that several stages of one plan read."""
    table = getattr(zm, "_kept", None)
    if table is None or table[0] is not zm.z or table[1] is not zm.mask:
        table = (zm.z, zm.mask, {})
        zm._kept = table  # type: ignore[attr-defined]
    k = (name, key)
    if k not in table[2]:
        table[2][k] = build()
    return table[2][k]


def image_geometry(
    bounds_xy: tuple[float, float, float, float], resolution: float, margin: float, *, max_pixels: int | None = None
) -> tuple[float, float, int, int]:
    """(x0, y0, W, H) of the image for XY bounds (xmin, ymin, xmax, ymax) in mm."""
    if not (resolution > 0 and math.isfinite(resolution)):
        raise ConfigError(f"image.resolution_px_per_mm: expected > 0, got {resolution!r}")
    if not (margin >= 0 and math.isfinite(margin)):
        raise ConfigError(f"image.margin_mm: expected >= 0, got {margin!r}")
    xmin, ymin, xmax, ymax = (float(v) for v in bounds_xy)
    x0, y0 = xmin - margin, ymin - margin
    w = max(1, int(math.ceil((xmax - xmin + 2 * margin) * resolution)))
    h = max(1, int(math.ceil((ymax - ymin + 2 * margin) * resolution)))
    if max_pixels is not None and w * h > max_pixels:
        raise ConfigError(
            f"image: {w} x {h} = {w * h} pixels exceeds image.max_pixels = {max_pixels} "
            f"(part {xmax - xmin:.1f} x {ymax - ymin:.1f} mm at {resolution:g} px/mm); lower the resolution"
        )
    return x0, y0, w, h


#: rows per band of the binned rasteriser (see tpath.kernels.raster)
BAND_ROWS = 16
_DUMMY_U8 = np.zeros((1, 1), dtype=np.uint8)
_DUMMY_I32 = np.zeros(1, dtype=np.int32)


def _bins(verts: np.ndarray, faces: np.ndarray, x0: float, y0: float, res: float, h: int, w: int, band_rows: int):
    """Faces listed per band of ``band_rows`` image rows, in face order.

    Returns band_start (B + 1,) int64, band_tris (band_start[-1],) int32 (at
    least one element), tri_r0, tri_r1 (F,) int32: the face's centre rows.
    """
    from .kernels import raster

    n = faces.shape[0]
    n_bands = max(1, -(-h // band_rows))
    start = np.zeros(n_bands + 1, dtype=np.int64)
    tri_r0 = np.empty(max(n, 1), dtype=np.int32)
    tri_r1 = np.empty(max(n, 1), dtype=np.int32)
    if n == 0:
        return start, np.zeros(1, dtype=np.int32), tri_r0, tri_r1
    # chunks of faces, each counted and sorted by one task (no atomics, face order kept)
    n_chunks = max(1, min(n // 256, 4 * (runtime.threads() or 1)))
    count = np.zeros((n_chunks, n_bands), dtype=np.int32)
    raster.bin_count(verts, faces, x0, y0, res, h, w, band_rows, count, tri_r0, tri_r1, runtime.loop_rep())
    per_band = count.sum(axis=0, dtype=np.int64)
    np.cumsum(per_band, out=start[1:])
    tris = np.empty(max(int(start[-1]), 1), dtype=np.int32)
    if start[-1]:
        offset = np.cumsum(count, axis=0, dtype=np.int64)
        offset -= count
        offset += start[:-1]
        raster.bin_fill(tri_r0, tri_r1, band_rows, offset, tris, runtime.loop_rep())
    return start, tris, tri_r0, tri_r1


def _slots(n_bands: int) -> int:
    """Parallel slots of the band loop: every band (the CPU threads take them one task at a time)."""
    return max(1, n_bands)


def _centres(o: float, res: float, n: int) -> np.ndarray:
    """Pixel-centre coordinates o + (i + 0.5)/res, (n,) float64 mm."""
    return o + (np.arange(n, dtype=np.float64) + 0.5) / res


def _as_arrays(surface) -> tuple[np.ndarray, np.ndarray]:
    verts = np.ascontiguousarray(surface.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(surface.faces, dtype=np.int32)
    if verts.ndim != 2 or verts.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise SurfaceError(
            f"{getattr(surface, 'name', 'surface')}: expected vertices (V, 3) and faces (F, 3), "
            f"got {verts.shape} and {faces.shape}"
        )
    return verts, faces


def rasterise(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    origin_mm: tuple[float, float],
    shape: tuple[int, int],
    resolution: float,
    bins: tuple | None = None,
    covers: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Z-map of a triangle soup on a given pixel grid.

    vertices : (V, 3) float64 mm; faces : (F, 3) int32; bins : the faces
    listed per band of rows (:func:`_bins` of the same mesh and grid), when
    the caller already has them; covers : (F,) int32 zeros, optional: gets
    the pixel centres each face covers. Returns z (H, W) float32 (NaN
    outside) and mask (H, W) bool.
    """
    from .kernels import raster

    runtime.ensure_init()
    verts = np.ascontiguousarray(vertices, dtype=np.float64)
    tris = np.ascontiguousarray(faces, dtype=np.int32)
    h, w = int(shape[0]), int(shape[1])
    x0, y0 = float(origin_mm[0]), float(origin_mm[1])
    res = float(resolution)
    band_rows = BAND_ROWS
    start, band_tris, tri_r0, tri_r1 = bins if bins is not None else _bins(verts, tris, x0, y0, res, h, w, band_rows)
    z = np.empty((h, w), dtype=np.float32)
    raster.scan_bands(
        verts, tris, _centres(x0, res, w), _centres(y0, res, h), start, band_tris, tri_r0, tri_r1, band_rows, x0, res,
        0 if covers is None else 2, 0.0, z, _DUMMY_U8, _DUMMY_I32 if covers is None else covers, _DUMMY_I32,
        _slots(start.shape[0] - 1), runtime.loop_rep(),
    )
    mask = np.equal(z, z)  # False exactly on NaN: no face covers the centre
    return z, mask


#: the planner's working images are widened to a multiple of this many columns (see :func:`widened`)
LANE_COLUMNS = 16


def cropped(zm: ZMap, width: int) -> ZMap:
    """The first ``width`` columns of a Z-map, as views (no copy)."""
    if width == zm.shape[1]:
        return zm
    return ZMap(z=zm.z[:, :width], mask=zm.mask[:, :width], origin_mm=zm.origin_mm, resolution=zm.resolution,
                margin_mm=zm.margin_mm)


def contiguous(zm: ZMap) -> ZMap:
    """The Z-map with C-contiguous arrays (copies where they are views)."""
    if zm.z.flags.c_contiguous and zm.mask.flags.c_contiguous:
        return zm
    return ZMap(z=np.ascontiguousarray(zm.z), mask=np.ascontiguousarray(zm.mask), origin_mm=zm.origin_mm,
                resolution=zm.resolution, margin_mm=zm.margin_mm)


def widened(zm: ZMap, multiple: int = LANE_COLUMNS) -> ZMap:
    """The same Z-map with background columns added on the right up to a width that is a multiple of ``multiple``.

    The planner works on this image so that every row is a whole number of
    SIMD blocks and starts on a 16-byte boundary (``tpath.inclination.lane_count``
    and the other ``*_lanes`` kernels). The added columns are off the
    surface (NaN, mask False) and lie beyond the margin, where every stage
    already treats the image's edge as background, so the region path on
    them is the same as on the SPEC-sized image; results are cut back to
    W columns. Returns ``zm`` itself when W is a multiple already.
    """
    h, w = zm.shape
    wp = -(-w // multiple) * multiple
    if wp == w:
        return zm
    z = np.full((h, wp), np.nan, dtype=np.float32)
    z[:, :w] = zm.z
    mask = np.zeros((h, wp), dtype=bool)
    mask[:, :w] = zm.mask
    return ZMap(z=z, mask=mask, origin_mm=zm.origin_mm, resolution=zm.resolution, margin_mm=zm.margin_mm)


def _xy_bounds(verts: np.ndarray) -> tuple[float, float, float, float]:
    return (float(verts[:, 0].min()), float(verts[:, 1].min()), float(verts[:, 0].max()), float(verts[:, 1].max()))


def image_shape(surface, resolution: float, margin: float, *, max_pixels: int | None = None) -> tuple[int, int]:
    """(H, W) of the Z-map :func:`zmap` makes of ``surface`` (SPEC size, before any widening)."""
    verts, _faces = _as_arrays(surface)
    _x0, _y0, w, h = image_geometry(_xy_bounds(verts), resolution, margin, max_pixels=max_pixels)
    return h, w


def zmap(surface, resolution: float = 10.0, margin: float = 1.0, *, max_pixels: int | None = None,
         columns_multiple: int = 1) -> ZMap:
    """Rasterise a :class:`tpath.Surface` into a :class:`ZMap` (Taichi kernel).

    The pixel height is the highest surface point on the vertical ray through
    the pixel centre (the first hit of a ray cast along -Z), equal to exact
    ray casting up to float32 rounding. ``columns_multiple``: raster that many
    more columns as needed for a width that is a multiple of it, the image
    :func:`widened` would make of the W-wide one (the added pixel centres lie
    beyond the margin, where no face is); its first W columns are the
    W-wide image (see :func:`cropped`).
    """
    verts, faces = _as_arrays(surface)
    x0, y0, w, h = image_geometry(_xy_bounds(verts), resolution, margin, max_pixels=max_pixels)
    m = max(1, int(columns_multiple))
    w = -(-w // m) * m
    runtime.ensure_init()
    bins = _bins(verts, faces, x0, y0, float(resolution), h, w, BAND_ROWS)
    covers = np.zeros(faces.shape[0], dtype=np.int32)
    z, mask = rasterise(verts, faces, origin_mm=(x0, y0), shape=(h, w), resolution=resolution, bins=bins,
                        covers=covers)
    zm = ZMap(z=z, mask=mask, origin_mm=(x0, y0), resolution=float(resolution), margin_mm=float(margin))
    zm._bins_cache = (surface, bins)  # type: ignore[attr-defined]  # hidden_faces bins the same mesh again
    # (face, centre) pairs of the raster, for the projectability check (tpath.projectability.single_cover)
    zm._cover_count = (surface, z, mask, int(covers.sum(dtype=np.int64)))  # type: ignore[attr-defined]
    return zm


def occlusion_tolerance(vertices: np.ndarray) -> float:
    """:func:`hidden_faces`' default tolerance (mm): 1e-5 of the mesh's largest extent, at least 1e-6."""
    v = np.asarray(vertices, dtype=np.float64)
    span = float(np.ptp(v, axis=0).max()) if v.size else 1.0
    return max(1e-6, 1e-5 * span)


def hidden_faces(surface, zm: ZMap, *, tol_mm: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """For each face: pixel centres it covers and those where the Z-map lies above it.

    Only upward faces (n_z > 0 in the file's winding) are counted. An upward
    face hidden under another face is an overhang (SPEC 2.2).

    Returns covered (F,) int32 and hidden (F,) int32.
    """
    from .kernels import raster

    runtime.ensure_init()
    verts, faces = _as_arrays(surface)
    h, w = zm.shape
    covered = np.zeros(faces.shape[0], dtype=np.int32)
    hidden = np.zeros(faces.shape[0], dtype=np.int32)
    if tol_mm is None:
        tol_mm = occlusion_tolerance(verts)
    x0, y0, res = float(zm.origin_mm[0]), float(zm.origin_mm[1]), float(zm.resolution)
    cached = getattr(zm, "_bins_cache", None)
    if cached is not None and cached[0] is surface:
        start, band_tris, tri_r0, tri_r1 = cached[1]
    else:
        start, band_tris, tri_r0, tri_r1 = _bins(verts, faces, x0, y0, res, h, w, BAND_ROWS)
    if faces.shape[0] and start[-1]:
        z = np.ascontiguousarray(zm.z, dtype=np.float32)
        m = np.ascontiguousarray(zm.mask, dtype=np.bool_).view(np.uint8)
        raster.scan_bands(
            verts, faces, _centres(x0, res, w), _centres(y0, res, h), start, band_tris, tri_r0, tri_r1,
            BAND_ROWS, x0, res, 1, float(tol_mm), z, m, covered, hidden, _slots(start.shape[0] - 1), runtime.loop_rep(),
        )
    return covered, hidden
