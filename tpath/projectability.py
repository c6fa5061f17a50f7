"""Projectability onto the +Z image plane (SPEC 2.2, paper Eq. 1: n_I . n_p > 0 everywhere).

- An open surface is first oriented so that most of its area faces +Z; its
  faces with n_z <= 0 then make it non-projectable.
- For a closed solid the machining surface is its top skin, the faces first
  hit by rays from +Z; downward faces are its underside and do not count.
- For both, an upward face that lies under another face at some pixel
  centre (Z-map more than a tolerance above it) is an overhang.

The offending area fraction is (area of downward faces of an open surface +
hidden area of upward faces) / (area of the surface that faces up, or all of
it for an open surface); a face's hidden area is its area times the share of
its covered pixel centres that are hidden.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .surface import NZ_TOL, Surface
from .zmap import ZMap, hidden_faces, occlusion_tolerance


@dataclass
class Projectability:
    projectable: bool
    overhang_area_fraction: float
    down_area_fraction: float
    hidden_area_fraction: float

    def reason(self, label: str) -> str:
        parts = []
        if self.down_area_fraction > 0:
            parts.append(f"{100 * self.down_area_fraction:.2f} % of its area faces sideways or down")
        if self.hidden_area_fraction > 0:
            parts.append(f"{100 * self.hidden_area_fraction:.2f} % of its upward area lies under other faces")
        detail = " and ".join(parts) or "overhang"
        return (
            f"{label}: not projectable onto +Z (paper Eq. 1): {detail}; overhang area fraction "
            f"{self.overhang_area_fraction:.4f} (allow_overhang machines the visible top skin only)"
        )


def single_cover(surface: Surface, zm: ZMap) -> bool:
    """True when the Z-map's raster of this surface covered every pixel centre once: no face lies under another.

    The raster counts its (face, centre) pairs (``tpath.zmap.zmap``); when
    they are as many as the covered centres, each centre has one face, whose
    own height the Z-map holds (to float32 rounding). No face can then be
    hidden by more than :func:`tpath.zmap.hidden_faces`'s tolerance, so its
    second pass over the faces would find nothing, provided that tolerance is
    at least the float32 rounding of the highest |z| (checked here).
    """
    rec = getattr(zm, "_cover_count", None)
    if rec is None or rec[0] is not surface or rec[1] is not zm.z or rec[2] is not zm.mask:
        return False
    v = surface.vertices
    if v.size == 0:
        return False
    tol = occlusion_tolerance(v)
    zabs = float(np.abs(v[:, 2]).max())
    if zabs > 0 and tol < float(np.spacing(np.float32(zabs))):
        return False
    return rec[3] == int(np.count_nonzero(zm.mask))


#: a CAD part's face is hidden when the Z-map lies more than this many chordal tolerances above it (the error
#: of each of two overlapping tessellated faces), or more than the layer depth the caller allows
CAD_LAYER_TOLERANCE = 2.0


def within_tessellation_tolerance(surface: Surface) -> np.ndarray | None:
    """(F,) bool for a tessellated CAD part: faces whose view from +Z is below its chordal tolerance, else None.

    A triangle whose outline seen from +Z lies within twice the tolerance t
    of a line (2 x projected area / longest projected edge <= 2 t) is, within
    the tessellation's accuracy, a vertical face or an edge: the staggered
    triangles of a vertical wall (tilted by their chords' sag) and the
    slivers along a trimmed boundary. Its orientation is rounding, not the
    part's, so for projectability it is neither up nor down, and it hides
    nothing (a pixel centre on a wall's foot would otherwise see the wall's
    slanted triangle above the face it stands on). Meshes (no
    ``tessellation_tolerance_mm`` in ``meta``) get None: every face counts.
    """
    tol = surface.meta.get("tessellation_tolerance_mm")
    if not tol:
        return None
    v, f = surface.vertices, surface.faces
    p = [v[f[:, k], :2] for k in range(3)]
    e = np.stack([p[1] - p[0], p[2] - p[1], p[0] - p[2]], axis=1)
    lmax = np.sqrt(np.einsum("fkj,fkj->fk", e, e).max(axis=1))
    twice = np.abs(e[:, 0, 0] * e[:, 1, 1] - e[:, 0, 1] * e[:, 1, 0])
    return twice <= 2.0 * tol * lmax


def _hidden_without(surface: Surface, zm: ZMap, keep: np.ndarray, tol_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """hidden_faces of the faces ``keep``, against a Z-map of those faces alone on zm's grid; (F,) int32 each."""
    from .zmap import rasterise

    sub = Surface._trusted(surface.vertices, surface.faces[keep], areas=surface.face_areas[keep],
                           normals=surface.face_normals[keep], name=surface.name, source=surface.source,
                           kind=surface.kind, dropped=0, meta=None)
    z, mask = rasterise(sub.vertices, sub.faces, origin_mm=zm.origin_mm, shape=zm.shape, resolution=zm.resolution)
    c, h = hidden_faces(sub, ZMap(z=z, mask=mask, origin_mm=zm.origin_mm, resolution=zm.resolution,
                                  margin_mm=zm.margin_mm), tol_mm=tol_mm)
    covered = np.zeros(surface.n_faces, dtype=np.int32)
    hidden = np.zeros(surface.n_faces, dtype=np.int32)
    covered[keep], hidden[keep] = c, h
    return covered, hidden


def analyse(surface: Surface, zm: ZMap, *, cad_layer_mm: float = 0.0) -> Projectability:
    """Projectability of an (already oriented) surface against its own Z-map.

    cad_layer_mm : for a tessellated CAD part only (``tessellation_tolerance_mm``
    in ``meta``), a face hidden by at most this depth (mm) is not an overhang.
    Trim curves in real files lie off their surfaces, and OpenCASCADE's
    triangles along them overlap the face's own by up to a tenth of a mm (an
    automotive IGES panel, PRO20359); the planner passes the scallop height
    h, the material the finished part may keep anyway. Meshes ignore it.
    """
    areas = surface.face_areas
    nz = surface.face_normals[:, 2]
    up = nz > NZ_TOL
    exempt = within_tessellation_tolerance(surface)
    if exempt is not None:
        up &= ~exempt
    if single_cover(surface, zm):  # one face per covered centre: nothing hidden, no second pass
        hidden_area = 0.0
    else:
        if exempt is not None and exempt.any():  # a CAD part: its near-vertical slivers neither hide nor count
            tol = max(occlusion_tolerance(surface.vertices),
                      CAD_LAYER_TOLERANCE * float(surface.meta["tessellation_tolerance_mm"]), float(cad_layer_mm))
            covered, hidden = _hidden_without(surface, zm, ~exempt, tol)
        else:
            covered, hidden = hidden_faces(surface, zm)
        share = np.divide(hidden, covered, out=np.zeros(hidden.shape[0]), where=covered > 0)
        hidden_area = float((areas * share)[up].sum())
    if surface.watertight:
        total = float(areas[up].sum())
        down = 0.0
    else:
        total = float(areas.sum())
        down = float(areas[~up if exempt is None else ~up & ~exempt].sum())
    total = max(total, 1e-300)
    frac = (down + hidden_area) / total
    return Projectability(
        projectable=bool(frac == 0.0),
        overhang_area_fraction=float(frac),
        down_area_fraction=down / total,
        hidden_area_fraction=hidden_area / total,
    )
