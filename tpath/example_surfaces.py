"""tpath's example surfaces: the paper's four freeform examples, a face relief and a closed solid.

The paper's four examples (Xu & Li 2019, Fig. 18) on 100 x 100 mm with
5,000 triangles each (a 51 x 51 vertex grid), a face-like relief and one
closed solid. Heights are chosen so that the inclination spans more than
0.8 rad (so that epsilon = 0.4 rad gives at least 2 to 3 groups) while every
slope stays below 70 degrees (projectable). Everything is deterministic.
Each surface has a module-level builder returning a
:class:`tpath.surface.Surface`, and the open ones a height function
``*_z(x, y)`` (mm in, mm out), so tests can rebuild them without the files.
``tpath datasets DIR`` (and ``python datasets/make_datasets.py`` in a source
checkout) writes them as binary STL with :func:`write_datasets`.

=================  ==========================================================
convex.stl         (a) convex freeform: elliptic dome, tilted axes, cubic term
concave.stl        (b) concave freeform: skewed elliptic bowl with a cubic term
saddle.stl         (c) saddle freeform: hyperbolic paraboloid with a tilt
ridge.stl          (d) compound: two smooth domed patches meeting at a C0
                   ridge along x = 10 mm
face.stl           (e) face-like relief, 100 x 130 mm elliptic outline, ~20k
                   triangles (a masked height map)
dome_solid.stl     (f) closed solid: the convex top extruded to z = 0 with
                   vertical side walls and a flat bottom (watertight)
=================  ==========================================================
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .surface import Surface

HALF = 50.0  # mm: the square examples span [-50, 50] x [-50, 50]
N = 51  # samples per side: 50 x 50 cells, 5,000 triangles
FACE_PIXEL_MM = 1.0
FACE_HALF_AXES_MM = (50.0, 65.0)


# ---------------------------------------------------------------- height functions (mm)


def convex_z(x, y):
    """(a) Convex dome: z is a concave function (negative-definite Hessian) of x, y."""
    u, v = x - 8.0, y + 5.0
    return 70.0 - (u * u / 90.0 + v * v / 110.0 + x * y / 400.0) - 1e-5 * x**3


def concave_z(x, y):
    """(b) Concave bowl: z is a convex function (positive-definite Hessian) of x, y."""
    u, v = x + 6.0, y - 4.0
    return 2.0 + u * u / 100.0 + v * v / 85.0 - x * y / 500.0 + 1e-5 * y**3


def saddle_z(x, y):
    """(c) Saddle: z_xx > 0 > z_yy everywhere, saddle point near (-5, 3)."""
    return 30.0 + ((x + 5.0) ** 2) / 90.0 - ((y - 3.0) ** 2) / 100.0 + 0.002 * x * y


RIDGE_X_MM = 10.0


def ridge_z(x, y):
    """(d) Compound: two smooth domed patches meeting at a C0 ridge along x = RIDGE_X_MM.

    z = 85 - 0.25 |x - 10| - x^2/80 - y^2/70: across the ridge dz/dx jumps from 0
    (the left patch peaks there) to -0.5 mm/mm; the inclination runs from 0 near
    the ridge top to about 1.1 rad at the corners.
    """
    return 85.0 - 0.25 * np.abs(x - RIDGE_X_MM) - (x * x) / 80.0 - (y * y) / 70.0


_FACE_FEATURES = (
    # (x0, y0, height, sigma_x, sigma_y) mm: positive bumps, negative hollows
    (0.0, 38.0, 6.0, 28.0, 12.0),  # forehead
    (0.0, -2.0, 13.0, 4.5, 16.0),  # nose bridge and tip
    (0.0, -18.0, 4.0, 7.0, 4.0),  # nose tip bulb
    (-22.0, -10.0, 5.0, 11.0, 10.0),  # left cheek
    (22.0, -10.0, 5.0, 11.0, 10.0),  # right cheek
    (0.0, -50.0, 5.0, 13.0, 8.0),  # chin
    (-18.0, 14.0, -7.0, 8.0, 5.0),  # left eye socket
    (18.0, 14.0, -7.0, 8.0, 5.0),  # right eye socket
    (0.0, -33.0, -2.5, 11.0, 2.0),  # mouth groove
    (0.0, 22.0, -1.5, 5.0, 4.0),  # between the brows
)


def face_z(x, y):
    """(e) Face-like relief over the ellipse (x/50)^2 + (y/65)^2 <= 1 (mm)."""
    a, b = FACE_HALF_AXES_MM
    r2 = (x / a) ** 2 + (y / b) ** 2
    z = 25.0 * (1.0 - r2)
    for x0, y0, h, sx, sy in _FACE_FEATURES:
        z = z + h * np.exp(-0.5 * (((x - x0) / sx) ** 2 + ((y - y0) / sy) ** 2))
    return z + 5.0


# ---------------------------------------------------------------- builders


def _square(fn, name: str) -> Surface:
    return Surface.from_function(fn, (-HALF, HALF), (-HALF, HALF), N, name=name)


def convex_surface() -> Surface:
    """(a) 51 x 51 grid over [-50, 50]^2 mm, 5,000 triangles."""
    return _square(convex_z, "convex")


def concave_surface() -> Surface:
    """(b) 51 x 51 grid over [-50, 50]^2 mm, 5,000 triangles."""
    return _square(concave_z, "concave")


def saddle_surface() -> Surface:
    """(c) 51 x 51 grid over [-50, 50]^2 mm, 5,000 triangles."""
    return _square(saddle_z, "saddle")


def ridge_surface() -> Surface:
    """(d) 5,000 triangles; the grid has a column of vertices on the ridge x = 10 mm,
    so the crease is an edge chain of the mesh (a sharp C0 edge, not smeared)."""
    return _square(ridge_z, "ridge")


def face_relief() -> Surface:
    """(e) Masked height map, 1 mm pixels, 100 x 130 mm elliptic outline."""
    a, b = FACE_HALF_AXES_MM
    p = FACE_PIXEL_MM
    w, h = int(round(2 * a / p)) + 1, int(round(2 * b / p)) + 1
    ox, oy = -a - 0.5 * p, -b - 0.5 * p  # sample centres on a grid through (0, 0)
    x = ox + (np.arange(w) + 0.5) * p
    y = oy + (np.arange(h) + 0.5) * p
    X, Y = np.meshgrid(x, y)
    mask = (X / a) ** 2 + (Y / b) ** 2 <= 1.0
    return Surface.from_heightmap(face_z(X, Y), pixel_mm=p, origin_mm=(ox, oy), mask=mask, name="face")


def dome_solid() -> Surface:
    """(f) Watertight solid: the convex top (5,000 triangles) over [-50, 50]^2, vertical
    side walls down to z = 0 (2 triangles per boundary edge) and a flat bottom fanned
    from its centre; outward normals, 5,600 triangles in all."""
    top = convex_surface()
    v, f = top.vertices, top.faces
    n = N
    # boundary ring of the top grid, counter-clockwise seen from +Z (vertex id = iy*n + ix)
    ring = np.concatenate([
        np.arange(0, n - 1),  # bottom row, +X
        (np.arange(0, n - 1) * n + (n - 1)),  # right column, +Y
        (n - 1) * n + np.arange(n - 1, 0, -1),  # top row, -X
        np.arange(n - 1, 0, -1) * n,  # left column, -Y
    ])
    m = ring.size
    base = v[ring].copy()
    base[:, 2] = 0.0
    b0 = v.shape[0]  # bottom ring vertices b0 .. b0+m-1, centre b0+m
    centre = np.array([[0.0, 0.0, 0.0]])
    verts = np.concatenate([v, base, centre])
    i = np.arange(m)
    j = (i + 1) % m
    t0, t1 = ring[i], ring[j]
    u0, u1 = b0 + i, b0 + j
    # wall quad (t0, t1 on top; u0, u1 below), outward for a CCW ring
    walls = np.concatenate([np.stack([u0, u1, t1], 1), np.stack([u0, t1, t0], 1)])
    bottom = np.stack([np.full(m, b0 + m), u1, u0], 1)  # facing -Z
    faces = np.concatenate([f, walls, bottom]).astype(np.int64)
    return Surface.from_arrays(verts, faces, name="dome_solid")


DATASETS = {
    "convex": convex_surface,
    "concave": concave_surface,
    "saddle": saddle_surface,
    "ridge": ridge_surface,
    "face": face_relief,
    "dome_solid": dome_solid,
}


def describe(path: Path, s: Surface) -> str:
    """One line on a written dataset: triangles, file size, bounds (mm), watertightness and
    the up-facing inclination range (rad)."""
    n = s.face_normals
    theta = np.arccos(np.clip(n[:, 2], -1.0, 1.0))
    up = n[:, 2] > 1e-9
    lo, hi = s.bounds_mm
    return (
        f"{path.name}: {s.n_faces} triangles, {path.stat().st_size / 1e3:.0f} kB, "
        f"bounds ({lo[0]:.1f}, {lo[1]:.1f}, {lo[2]:.1f}) -> ({hi[0]:.1f}, {hi[1]:.1f}, {hi[2]:.1f}) mm, "
        f"watertight {s.watertight}, up-facing inclination {theta[up].min():.2f}..{theta[up].max():.2f} rad"
    )


def write_datasets(out_dir: Path) -> list[tuple[Path, str]]:
    """Write every dataset as ``<name>.stl`` (binary) into ``out_dir`` (made if missing);
    returns (path, :func:`describe` line) per file, in :data:`DATASETS` order."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, build in DATASETS.items():
        s = build()
        path = out_dir / f"{name}.stl"
        s.mesh.export(path, file_type="stl")
        written.append((path, describe(path, s)))
    return written
