"""B-C table-tilting kinematics (SPEC section 1, paper Eq. 2).

Tool orientation in the WCS, from the contact point towards the spindle::

    T = (sin b cos c, sin b sin c, cos b),   b in [0, pi] (B axis), c (C axis)

The table rotation ``M`` maps T onto +Z: about Z by -c, then about Y by -b
(active, right-handed), ``M = Ry(-b) @ Rz(-c)``. Machine linear axes are
``M (p - pivot) + pivot`` for the tool tip p. B and C go to the machine in
degrees; C is unwrapped along the path so that it moves continuously.
"""

from __future__ import annotations

import numpy as np

from .config import MachineConfig


def tool_axis(b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """T(b, c) for angles in rad, shapes (N,) -> (N, 3) unit vectors."""
    b = np.asarray(b, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    sb = np.sin(b)
    return np.stack([sb * np.cos(c), sb * np.sin(c), np.cos(b)], axis=-1)


def inverse_kinematics(axis: np.ndarray, *, c_hint: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """B and C (rad) of unit tool axes (N, 3): b = acos(Tz) in [0, pi], c = atan2(Ty, Tx).

    Where the axis is vertical (b = 0 or pi) C is free; it takes ``c_hint``
    there when given, else 0.
    """
    a = np.asarray(axis, dtype=np.float64)
    b = np.arccos(np.clip(a[:, 2], -1.0, 1.0))
    horiz = np.hypot(a[:, 0], a[:, 1])
    c = np.arctan2(a[:, 1], a[:, 0])
    pole = horiz < 1e-12
    if np.any(pole):
        c = c.copy()
        c[pole] = 0.0 if c_hint is None else np.asarray(c_hint, dtype=np.float64)[pole]
    return b, c


def table_rotation(b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """M = Ry(-b) Rz(-c) for each point: (N,) angles in rad -> (N, 3, 3)."""
    b = np.asarray(b, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    cb, sb = np.cos(b), np.sin(b)
    cc, sc = np.cos(c), np.sin(c)
    n = b.shape[0]
    rz = np.zeros((n, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1] = cc, sc
    rz[:, 1, 0], rz[:, 1, 1] = -sc, cc
    rz[:, 2, 2] = 1.0
    ry = np.zeros((n, 3, 3))
    ry[:, 0, 0], ry[:, 0, 2] = cb, -sb
    ry[:, 1, 1] = 1.0
    ry[:, 2, 0], ry[:, 2, 2] = sb, cb
    return ry @ rz


def unwrap_continuous(c: np.ndarray) -> np.ndarray:
    """Unwrap angles (rad) along the whole sequence so that no step exceeds pi."""
    return np.unwrap(np.asarray(c, dtype=np.float64))


def machine_axes(tip: np.ndarray, b: np.ndarray, c: np.ndarray, machine: MachineConfig) -> np.ndarray:
    """Machine X Y Z (mm) and B C (deg) for tool tips (N, 3) mm and angles (N,) rad.

    Returns (N, 5) float64. C is unwrapped along the sequence first.
    """
    tip = np.asarray(tip, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c_cont = unwrap_continuous(c) if len(c) else np.asarray(c, dtype=np.float64)
    pivot = np.asarray(machine.pivot_mm, dtype=np.float64)
    # Ry(-b) Rz(-c) (tip - pivot) written out (``table_rotation`` builds the same matrices)
    vx, vy, vz = tip[:, 0] - pivot[0], tip[:, 1] - pivot[1], tip[:, 2] - pivot[2]
    cb, sb, cc, sc = np.cos(b), np.sin(b), np.cos(c_cont), np.sin(c_cont)
    u = cc * vx + sc * vy
    out = np.empty((tip.shape[0], 5))
    out[:, 0] = cb * u - sb * vz + pivot[0]
    out[:, 1] = cc * vy - sc * vx + pivot[1]
    out[:, 2] = sb * u + cb * vz + pivot[2]
    out[:, 3] = np.degrees(b)
    out[:, 4] = np.degrees(c_cont)
    return out


def limit_violations(machine_xyzbc: np.ndarray, machine: MachineConfig) -> list[str]:
    """Human-readable list of axis-limit violations of a (N, 5) machine array (empty if none)."""
    out = []
    if len(machine_xyzbc) == 0:
        return out
    for name, col, lim in (("B", 3, machine.b_limits_deg), ("C", 4, machine.c_limits_deg)):
        if lim is None:
            continue
        lo, hi = float(machine_xyzbc[:, col].min()), float(machine_xyzbc[:, col].max())
        if lo < lim[0] - 1e-9 or hi > lim[1] + 1e-9:
            n = int(np.count_nonzero((machine_xyzbc[:, col] < lim[0] - 1e-9) | (machine_xyzbc[:, col] > lim[1] + 1e-9)))
            out.append(
                f"{name} axis leaves its limits [{lim[0]:g}, {lim[1]:g}] deg at {n} points "
                f"(reaches {lo:.3f} .. {hi:.3f} deg)"
            )
    return out
