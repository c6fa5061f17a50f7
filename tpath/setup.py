"""The setup orientation: which way up the part stands on the table.

A part file stores the part in the designer's frame, which need not have the
machined skin facing +Z. ``[setup] orient`` (``--orient``) says how to turn it:

- ``"none"``: as stored;
- ``"+x"``, ``"-x"``, ``"+y"``, ``"-y"``, ``"+z"``, ``"-z"``: that part-frame
  axis is turned to +Z;
- ``"auto"``: as stored when that is projectable; otherwise candidate up
  directions are tried -- the six axis directions, the area-weighted mean
  normal, and both senses of the principal axes of the normals' area-weighted
  second moment and of the vertices' spread -- each rasterised with the
  Z-map kernel and judged by :func:`tpath.projectability.analyse`; of the
  projectable ones the one whose top skin's largest inclination is smallest
  wins, then the smallest footprint. When none is projectable the
  :class:`~tpath.errors.ProjectabilityError` names the best direction (the
  smallest overhang area fraction) and that fraction.

The rotation R (3 x 3, v_table = R . v_part) is the smallest rotation taking
the chosen up direction u (a part-frame unit vector) to +Z (Rodrigues; a
half turn about X for u = -Z). It is recorded in ``/mesh`` as
``setup_rotation`` (3 x 3, row-major) and ``setup_up_part`` (u), and named in
the G-code header.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from .errors import ProjectabilityError
from .surface import NZ_TOL, Surface, orient_open_surface

log = logging.getLogger(__name__)

AXES = {
    "+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0),
    "+z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0),
}
#: the search rasterises at most this many pixels per candidate (coarser than the plan's image if need be)
SEARCH_MAX_PIXELS = 1_000_000
#: candidates closer than this angle to one already listed are dropped (rad)
SAME_DIRECTION_RAD = 1e-6


@dataclass
class Setup:
    """A chosen setup: rotation (3, 3) float64 (v_table = R v_part), up (3,) part-frame unit vector, and how."""

    rotation: np.ndarray
    up_part: np.ndarray
    name: str
    mode: str
    n_candidates: int = 0
    max_inclination_rad: float = math.nan
    footprint_mm2: float = math.nan

    def mesh_attrs(self) -> dict:
        return {
            "setup_orient": self.mode,
            "setup_direction": self.name,
            "setup_rotation": np.asarray(self.rotation, dtype=np.float64).reshape(3, 3),
            "setup_up_part": np.asarray(self.up_part, dtype=np.float64).reshape(3),
            "setup_candidates": int(self.n_candidates),
        }


def rotation_to_up(u) -> np.ndarray:
    """(3, 3) float64 rotation R with R u = +Z: the smallest turn about an axis in the XY plane."""
    u = np.asarray(u, dtype=np.float64)
    u = u / np.linalg.norm(u)
    z = np.array([0.0, 0.0, 1.0])
    c = float(u @ z)
    if c >= 1.0 - 1e-15:
        return np.eye(3)
    if c <= -1.0 + 1e-15:
        return np.diag([1.0, -1.0, -1.0])  # half turn about X
    axis = np.cross(u, z)
    s = float(np.linalg.norm(axis))
    k = axis / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def rotated(surface: Surface, R: np.ndarray) -> Surface:
    """The surface with every vertex and normal turned by R (areas, faces and winding kept)."""
    R = np.asarray(R, dtype=np.float64)
    if np.array_equal(R, np.eye(3)):
        return surface
    return Surface._trusted(
        surface.vertices @ R.T, surface.faces, areas=surface.face_areas, normals=surface.face_normals @ R.T,
        name=surface.name, source=surface.source, kind=surface.kind, dropped=surface.dropped_degenerate_faces,
        meta=surface.meta, flipped=surface.orientation_flipped,
    )


def describe(mesh_info: dict) -> str:
    """One line for the G-code header: the up direction and R, from a part's /mesh attributes ('' if none)."""
    R = mesh_info.get("setup_rotation")
    if R is None:
        return ""
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    u = np.asarray(mesh_info.get("setup_up_part", (0.0, 0.0, 1.0)), dtype=np.float64).reshape(3)
    rows = "; ".join(" ".join(f"{x:.6g}" for x in r) for r in R)
    return (f"setup {mesh_info.get('setup_direction', '')} ({mesh_info.get('setup_orient', '')}): part direction "
            f"({u[0]:.6g} {u[1]:.6g} {u[2]:.6g}) up, v_table = R v_part, R = [{rows}]")


def candidates(surface: Surface) -> list[tuple[str, np.ndarray]]:
    """Candidate up directions (name, (3,) unit vector), duplicates dropped, the six axes first."""
    out: list[tuple[str, np.ndarray]] = [(k, np.array(v)) for k, v in AXES.items()]
    a, n = surface.face_areas, surface.face_normals
    mean = (a[:, None] * n).sum(axis=0)
    if np.linalg.norm(mean) > 1e-12 * a.sum():
        out.append(("mean normal", mean / np.linalg.norm(mean)))
        out.append(("-mean normal", -mean / np.linalg.norm(mean)))
    _w, vecs = np.linalg.eigh((a[:, None, None] * (n[:, :, None] * n[:, None, :])).sum(axis=0))
    for i in range(3):
        out += [(f"normal axis {i}", vecs[:, i]), (f"-normal axis {i}", -vecs[:, i])]
    v = surface.vertices - surface.vertices.mean(axis=0)
    _w, vecs = np.linalg.eigh(v.T @ v)
    for i in range(3):
        out += [(f"principal axis {i}", vecs[:, i]), (f"-principal axis {i}", -vecs[:, i])]
    kept: list[tuple[str, np.ndarray]] = []
    for name, d in out:  # a few dozen at most
        d = d / np.linalg.norm(d)
        if all(float(d @ e) < math.cos(SAME_DIRECTION_RAD) for _n, e in kept):
            kept.append((name, d))
    return kept


@dataclass
class _Trial:
    name: str
    up: np.ndarray
    projectable: bool
    overhang: float
    max_inclination: float
    footprint: float


def _judge(surface: Surface, name: str, up: np.ndarray, resolution: float, margin: float, cad_layer_mm: float) -> _Trial:
    """Rasterise the part turned so that ``up`` points to +Z and judge its projectability."""
    from .projectability import analyse, within_tessellation_tolerance
    from .zmap import hidden_faces, image_shape, zmap

    s = rotated(surface, rotation_to_up(up))
    if not s.watertight:
        s = orient_open_surface(s)
    h, w = image_shape(s, resolution, margin)
    res = resolution * min(1.0, math.sqrt(SEARCH_MAX_PIXELS / max(1, h * w)))
    zm = zmap(s, res, margin)
    if not zm.mask.any():
        return _Trial(name, up, False, 1.0, math.pi, math.inf)
    pj = analyse(s, zm, cad_layer_mm=cad_layer_mm)
    covered, hidden = hidden_faces(s, zm)
    top = (covered > hidden) & (s.face_normals[:, 2] > NZ_TOL)
    exempt = within_tessellation_tolerance(s)
    if exempt is not None:
        top &= ~exempt
    incl = float(np.arccos(np.clip(s.face_normals[top, 2], -1.0, 1.0)).max()) if top.any() else math.pi
    return _Trial(name, up, pj.projectable, pj.overhang_area_fraction, incl, float(zm.mask.sum()) / res**2)


def choose(surface: Surface, mode: str, *, resolution: float, margin: float, allow_overhang: bool = False,
           cad_layer_mm: float = 0.0) -> Setup:
    """The setup for ``mode`` ("none", "auto" or an axis name).

    With "auto" and no projectable direction: the one with the smallest
    overhang when ``allow_overhang``, else a ProjectabilityError naming it.
    """
    if mode == "none":
        return Setup(np.eye(3), np.array([0.0, 0.0, 1.0]), "+z", mode)
    if mode in AXES:
        up = np.array(AXES[mode])
        return Setup(rotation_to_up(up), up, mode, mode)
    if mode != "auto":
        raise ValueError(f"setup orient: expected none, auto or one of {', '.join(AXES)}, got {mode!r}")
    stored = _judge(surface, "+z", np.array([0.0, 0.0, 1.0]), resolution, margin, cad_layer_mm)
    if stored.projectable:
        return Setup(np.eye(3), stored.up, "+z", mode, 1, stored.max_inclination, stored.footprint)
    trials = [stored] + [_judge(surface, n, d, resolution, margin, cad_layer_mm) for n, d in candidates(surface) if n != "+z"]
    good = [t for t in trials if t.projectable]
    if not good:
        best = min(trials, key=lambda t: t.overhang)
        u = best.up
        if allow_overhang:
            return Setup(rotation_to_up(u), u, best.name, mode, len(trials), best.max_inclination, best.footprint)
        raise ProjectabilityError(
            f"{surface.label}: not projectable in any of {len(trials)} setups tried (--orient auto); the best, "
            f"part direction {best.name} ({u[0]:.4g} {u[1]:.4g} {u[2]:.4g}) up, leaves overhang area fraction "
            f"{best.overhang:.4f}",
            overhang_area_fraction=best.overhang,
        )
    best = min(good, key=lambda t: (round(t.max_inclination, 9), t.footprint))
    log.info("%s: setup %s up (of %d tried, %d projectable): largest inclination %.1f deg, footprint %.1f mm^2",
             surface.label, best.name, len(trials), len(good), math.degrees(best.max_inclination), best.footprint)
    return Setup(rotation_to_up(best.up), best.up, best.name, mode, len(trials), best.max_inclination, best.footprint)
