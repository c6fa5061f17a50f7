"""The tool path container shared by the planner, the benchmarks, the checks and G-code.

A path is a sequence of N tool positions. ``move[i]`` says how the tool gets
to point i from point i - 1: 0 cut, 1 link at feed (plunges included),
2 rapid (G0; the first point is always a rapid). Arrays, all WCS mm or rad:

- ``cc``, ``normal``: contact point and unit surface normal, (N, 3) float64;
- ``axis``: unit tool axis T (contact -> spindle), (N, 3);
- ``center = cc + R normal`` (ball centre) and ``tip = center - R axis``;
- ``b_rad``, ``c_rad``: machine inclination and tilt, (N,);
- ``machine``: X Y Z (mm) B C (deg) after the table rotation, (N, 5);
- ``region_id``, ``curve_id``: (N,) int32, -1 on link/rapid points that belong
  to no curve (benchmarks use the pass index as curve id);
- ``n_lifted``: how many points the gouge check raised (``tpath.gouge``);
  ``n_refined``, ``chord_gouge_mm``: points inserted where a move cut in, and
  the deepest chord gouge left (``tpath.chords``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import MachineConfig
from .machine import inverse_kinematics, machine_axes

CUT, LINK, RAPID = 0, 1, 2

CURVE_DTYPE = np.dtype(
    [
        ("curve_id", "<i4"),
        ("region_id", "<i4"),
        ("start", "<i8"),
        ("count", "<i8"),
        ("level_px", "<f8"),
        ("closed", "u1"),
    ]
)


@dataclass
class Toolpath:
    cc: np.ndarray
    normal: np.ndarray
    axis: np.ndarray
    center: np.ndarray
    tip: np.ndarray
    b_rad: np.ndarray
    c_rad: np.ndarray
    machine: np.ndarray
    move: np.ndarray
    region_id: np.ndarray
    curve_id: np.ndarray
    curves: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=CURVE_DTYPE))
    n_lifted: int = 0
    #: points inserted where a move gouged, and the deepest chord gouge left (mm; ``tpath.chords``)
    n_refined: int = 0
    chord_gouge_mm: float = 0.0

    @property
    def n_points(self) -> int:
        return int(self.cc.shape[0])

    @classmethod
    def empty(cls) -> Toolpath:
        z3 = np.zeros((0, 3))
        z1 = np.zeros(0)
        zi = np.zeros(0, dtype=np.int32)
        return cls(z3, z3, z3, z3, z3, z1, z1, np.zeros((0, 5)), np.zeros(0, np.uint8), zi, zi)

    @classmethod
    def build(
        cls,
        *,
        cc: np.ndarray,
        normal: np.ndarray,
        axis: np.ndarray,
        move: np.ndarray,
        radius_mm: float,
        machine: MachineConfig,
        b_rad: np.ndarray | None = None,
        c_rad: np.ndarray | None = None,
        region_id: np.ndarray | None = None,
        curve_id: np.ndarray | None = None,
        curves: np.ndarray | None = None,
    ) -> Toolpath:
        """Complete a path from contact points, normals and axes.

        ``b_rad``/``c_rad`` default to the inverse kinematics of ``axis``;
        pass them when the planner already knows them (fixed B, smoothed C),
        so that C keeps its unwrapped, continuous values.
        """
        cc = np.ascontiguousarray(cc, dtype=np.float64).reshape(-1, 3)
        n = cc.shape[0]
        normal = np.ascontiguousarray(normal, dtype=np.float64).reshape(n, 3)
        axis = np.ascontiguousarray(axis, dtype=np.float64).reshape(n, 3)
        if b_rad is None or c_rad is None:
            b_ik, c_ik = inverse_kinematics(axis)
            b_rad = b_ik if b_rad is None else b_rad
            c_rad = c_ik if c_rad is None else c_rad
        b_rad = np.ascontiguousarray(b_rad, dtype=np.float64).reshape(n)
        c_rad = np.ascontiguousarray(c_rad, dtype=np.float64).reshape(n)
        center = cc + radius_mm * normal
        tip = center - radius_mm * axis
        mach = machine_axes(tip, b_rad, c_rad, machine) if n else np.zeros((0, 5))
        # keep C as continuous as the machine column says
        c_rad = np.radians(mach[:, 4]) if n else c_rad
        minus = np.full(n, -1, dtype=np.int32)
        return cls(
            cc=cc,
            normal=normal,
            axis=axis,
            center=center,
            tip=tip,
            b_rad=b_rad,
            c_rad=c_rad,
            machine=mach,
            move=np.ascontiguousarray(move, dtype=np.uint8).reshape(n),
            region_id=minus if region_id is None else np.asarray(region_id, dtype=np.int32).reshape(n),
            curve_id=minus.copy() if curve_id is None else np.asarray(curve_id, dtype=np.int32).reshape(n),
            curves=np.zeros(0, dtype=CURVE_DTYPE) if curves is None else np.asarray(curves, dtype=CURVE_DTYPE),
        )

    # -- lengths (mm), computed from the path itself ----------------------------
    def segment_lengths(self, points: str = "cc") -> np.ndarray:
        """Length (mm) of the move into each point, (N,), 0 for the first point."""
        p = getattr(self, points)
        out = np.zeros(self.n_points)
        if self.n_points > 1:
            out[1:] = np.linalg.norm(np.diff(p, axis=0), axis=1)
        return out

    def length_mm(self, kind: int) -> float:
        """Total length (mm) of the moves of one kind (CUT, LINK or RAPID); see :meth:`lengths_mm`."""
        return self.lengths_mm()[kind]

    def lengths_mm(self) -> dict[int, float]:
        """Total length (mm) of the moves of each kind, {CUT: ..., LINK: ..., RAPID: ...}.

        Cutting moves are measured along the contact points, links and rapids
        at the tool tip (what the machine moves there); on a cutting move of a
        fixed tool axis the two travel the same distance.
        """
        seg_cc, seg_tip = self.segment_lengths("cc"), self.segment_lengths("tip")
        return {k: float((seg_cc if k == CUT else seg_tip)[self.move == k].sum()) for k in (CUT, LINK, RAPID)}
