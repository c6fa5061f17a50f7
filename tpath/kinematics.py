"""Machining time of a tool path (SPEC 7, paper Fig. 27): two models.

The default, ``machine.time_model = "linuxcnc"``, is LinuxCNC 2.9's planner
running tpath's G-code (:func:`estimate_time`, :func:`linuxcnc_segments`,
checked against the real planner by :mod:`tpath.linuxcnc`). The other,
``"blended"``, is the kinematic feed model below; it also gives the G93
block times that the G-code's F words carry.

The path is the polyline of the machine positions ``toolpath.machine``
(X Y Z mm, B C deg). Segment i runs from point i - 1 to point i; its move
kind is ``toolpath.move[i]``. Per segment:

- ``L``: tool-tip path length in the WCS (``toolpath.tip``), mm, i.e. the
  distance the tool travels relative to the part;
- ``dq``: the five axis deltas (mm, mm, mm, deg, deg);
- ``s = sqrt(L^2 + (rho dB)^2 + (rho dC)^2)`` with dB, dC in rad and a
  constant ``rho`` (default 1 mm/rad), so that a pure rotation has a length.

The path speed ``u = ds/dt`` (mm/s in the s metric; the tip speed on a move
without rotation) is limited on each segment by the nominal feed
(``u <= F s / L``, F = ``feed_mm_min`` on CUT and LINK moves and
``rapid_mm_min`` on RAPID moves) and by every axis velocity
(``u <= v_j s / |dq_j|``); its tangential acceleration by
``a = min_j a_j s / |dq_j|`` (mm/s^2 for X Y Z, deg/s^2 for B C). Only the
tangential acceleration is modelled: centripetal terms and velocity jumps
at gentle corners are ignored, and the tool stops instead

- at the first and the last point,
- where the move kind changes (CUT / LINK / RAPID),
- at sharp corners, where the tip direction turns by more than
  ``corner_stop_deg`` (default 90 deg). Directions skip segments on which the
  tip does not move (pure rotations, repeated points).

Knot speeds come from a forward and a backward pass with constant
acceleration per segment (:mod:`tpath.kernels.feed`). Each segment then
follows the exact bang-cruise-bang profile between its two knot speeds:
accelerate at ``a`` from ``u_k`` up to ``min(vlim, peak)``, cruise, decelerate
to ``u_{k+1}``. Where the passes left the segment acceleration-limited this
is ``2 s / (u_k + u_{k+1})``; a straight line of length L from rest to rest
at feed F takes ``L / F + F / a`` when ``L >= F^2 / a`` and ``2 sqrt(L / a)``
otherwise. Zero-length segments (s = 0) take no time.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from . import runtime
from .config import MachineConfig
from .errors import PlanningError
from .toolpath import CUT, LINK, RAPID, Toolpath

log = logging.getLogger(__name__)

#: weight of rotations in the path parameter s (mm per rad)
RHO_MM_PER_RAD = 1.0
#: the tool stops where its tip direction turns by more than this (deg)
CORNER_STOP_DEG = 90.0
#: tip moves shorter than this (mm) have no direction and no feed limit
_ZERO_MM = 1e-9
#: stands for "no limit" in the kernel (mm/s, mm/s^2), finite on purpose
_BIG = 1e30
#: LinuxCNC's TP_MIN_SEGMENT_CYCLES: a segment lasts at least this many servo periods
LINUXCNC_MIN_SEGMENT_CYCLES = 1.02


@dataclass(frozen=True)
class TimeEstimate:
    """Machining time of a tool path under the kinematic feed model.

    Attributes
    ----------
    total_s, cut_s, link_s, rapid_s : float
        Whole time and the time of CUT, LINK and RAPID segments, s.
    segment_s : (N,) float64
        Time of the move into each point, s; 0 for the first point.
    speed : (N,) float64
        Knot speed ``u = ds/dt`` at each point, mm/s in the s metric (the
        tool-tip speed where the axes do not rotate); 0 at stops.
    b_travel_deg, c_travel_deg : float
        Sum of |dB| and |dC| over the whole path, deg.
    """

    total_s: float
    cut_s: float
    link_s: float
    rapid_s: float
    segment_s: np.ndarray
    speed: np.ndarray
    b_travel_deg: float
    c_travel_deg: float

    @property
    def n_stops(self) -> int:
        """Points where the tool is at rest (the two ends included)."""
        return int(np.count_nonzero(self.speed == 0.0))


def _check(toolpath: Toolpath) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mach = np.ascontiguousarray(toolpath.machine, dtype=np.float64)
    n = mach.shape[0] if mach.ndim == 2 else -1
    if mach.ndim != 2 or mach.shape[1] != 5:
        raise PlanningError(f"toolpath.machine: expected (N, 5) X Y Z B C, got shape {mach.shape}")
    tip = np.ascontiguousarray(toolpath.tip, dtype=np.float64)
    if tip.shape != (n, 3):
        raise PlanningError(f"toolpath.tip: expected shape ({n}, 3), got {tip.shape}")
    move = np.asarray(toolpath.move)
    if move.shape != (n,):
        raise PlanningError(f"toolpath.move: expected shape ({n},), got {move.shape}")
    if n and not (np.isin(move, (CUT, LINK, RAPID)).all()):
        raise PlanningError(f"toolpath.move: expected codes 0 (cut), 1 (link), 2 (rapid), got {np.unique(move)}")
    if not (np.isfinite(mach).all() and np.isfinite(tip).all()):
        raise PlanningError("toolpath.machine/tip: expected finite values, got NaN or inf")
    return mach, tip, move.astype(np.int64)


def _row_min(x: np.ndarray) -> np.ndarray:
    """x.min(axis=1) for an (N, 5) array, as four elementwise minima (numpy's reduce along a short axis is slow)."""
    out = np.minimum(x[:, 0], x[:, 1])
    for k in range(2, x.shape[1]):
        np.minimum(out, x[:, k], out=out)
    return out


def segment_limits(
    toolpath: Toolpath, machine: MachineConfig, *, rho_mm_per_rad: float = RHO_MM_PER_RAD
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-segment length and limits of the feed model.

    Returns
    -------
    s : (N,) float64, mm
        Path parameter length of the move into each point (0 for point 0).
    vlim : (N,) float64, mm/s
        Largest path speed on the segment (feed and axis velocities);
        ``inf`` where s = 0.
    acc : (N,) float64, mm/s^2
        Largest tangential acceleration (axis accelerations); 0 where s = 0.
    tip_len : (N,) float64, mm
        Tool-tip length L of each segment in the WCS.
    """
    mach, tip, move = _check(toolpath)
    n = mach.shape[0]
    s = np.zeros(n)
    vlim = np.full(n, np.inf)
    acc = np.zeros(n)
    tip_len = np.zeros(n)
    if n < 2:
        return s, vlim, acc, tip_len
    dq = np.abs(np.diff(mach, axis=0))  # (N-1, 5) mm, deg
    length = np.linalg.norm(np.diff(tip, axis=0), axis=1)
    rot = np.radians(dq[:, 3:]) * float(rho_mm_per_rad)
    seg = np.sqrt(length**2 + rot[:, 0] ** 2 + rot[:, 1] ** 2)
    moving = seg > 0.0

    nominal = np.where(move[1:] == RAPID, machine.rapid_mm_min, machine.feed_mm_min) / 60.0  # mm/s
    v_axis = np.asarray(machine.max_velocity, dtype=np.float64) / 60.0  # mm/s, deg/s
    a_axis = np.asarray(machine.max_acceleration, dtype=np.float64)  # mm/s^2, deg/s^2
    with np.errstate(divide="ignore", invalid="ignore"):
        feed_cap = np.where(length > _ZERO_MM, nominal * seg / length, np.inf)
        ratio = np.where(dq > 0.0, seg[:, None] / dq, np.inf)  # s per unit of axis motion
    v = np.minimum(feed_cap, _row_min(v_axis * ratio))
    a = np.minimum(_row_min(a_axis * ratio), _BIG)
    s[1:] = np.where(moving, seg, 0.0)
    vlim[1:] = np.where(moving, v, np.inf)
    acc[1:] = np.where(moving, a, 0.0)
    tip_len[1:] = length
    return s, vlim, acc, tip_len


def knot_limits(
    toolpath: Toolpath, vlim: np.ndarray, tip_len: np.ndarray, *, corner_stop_deg: float = CORNER_STOP_DEG
) -> np.ndarray:
    """Speed cap at each point (N,) mm/s: 0 at the ends, kind changes and sharp corners.

    Elsewhere the smaller of the two adjacent segment limits ``vlim``.
    """
    n = toolpath.n_points
    lim = np.zeros(n)
    if n < 3:
        return lim
    lim[1:-1] = np.minimum(vlim[1:-1], vlim[2:])
    move = np.asarray(toolpath.move)
    stop = np.zeros(n, dtype=bool)
    stop[1:-1] = move[1:-1] != move[2:]

    # sharp corners: last moving tip direction up to k against the first one after k
    d = np.diff(np.asarray(toolpath.tip, dtype=np.float64), axis=0)  # d[i - 1] is segment i
    valid = tip_len[1:] > _ZERO_MM
    unit = np.zeros_like(d)
    unit[valid] = d[valid] / tip_len[1:][valid, None]
    idx = np.arange(n - 1)
    prev = np.maximum.accumulate(np.where(valid, idx, -1))  # last valid segment index <= j
    nxt = np.minimum.accumulate(np.where(valid, idx, n)[::-1])[::-1]  # first valid >= j
    k = np.arange(1, n - 1)  # knot k joins segment k (d[k-1]) and segment k + 1 (d[k])
    p, q = prev[k - 1], nxt[k]
    both = (p >= 0) & (q < n - 1)
    cos_turn = np.ones(k.shape[0])
    cos_turn[both] = np.einsum("ij,ij->i", unit[p[both]], unit[q[both]])
    # a turn of exactly corner_stop_deg does not stop (1e-12 absorbs cos(pi/2) = 6e-17)
    stop[1:-1] |= cos_turn < math.cos(math.radians(corner_stop_deg)) - 1e-12
    lim[stop] = 0.0
    return np.minimum(lim, _BIG)


def segment_times(s: np.ndarray, vlim: np.ndarray, acc: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Exact time (N,) s of each segment between its knot speeds.

    Accelerate at ``acc`` from ``speed[i-1]`` to ``min(vlim, peak)``, cruise,
    decelerate to ``speed[i]``; all arrays (N,), index 0 is no segment.
    The knot speeds must be reachable (as :func:`knot_speeds` makes them).
    """
    s = np.asarray(s, dtype=np.float64)
    out = np.zeros(s.shape[0])
    if s.shape[0] < 2:
        return out
    seg, v, a = s[1:], vlim[1:], acc[1:]
    u0, u1 = speed[:-1], speed[1:]
    m = seg > 0.0
    seg, v, a, u0, u1 = seg[m], v[m], a[m], u0[m], u1[m]
    up2 = 0.5 * (u0**2 + u1**2) + a * seg  # squared peak speed without the cap
    tri = up2 <= v**2
    peak = np.where(tri, np.sqrt(up2), v)
    # distances spent accelerating (d1) and decelerating (d2)
    d1 = np.where(tri, 0.5 * seg + (u1**2 - u0**2) / (4.0 * a), (v**2 - u0**2) / (2.0 * a))
    d1 = np.clip(d1, 0.0, seg)
    d2 = np.where(tri, seg - d1, (v**2 - u1**2) / (2.0 * a))
    d2 = np.clip(d2, 0.0, seg - d1)
    dc = seg - d1 - d2
    t = 2.0 * d1 / (peak + u0) + 2.0 * d2 / (peak + u1) + dc / peak
    out[1:][m] = t
    return out


def knot_speeds(s: np.ndarray, acc: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Forward/backward pass (Taichi kernel): knot speeds (N,) mm/s from (N,) arrays."""
    from .kernels import feed

    s = np.ascontiguousarray(s, dtype=np.float64)
    acc = np.ascontiguousarray(acc, dtype=np.float64)
    limit = np.ascontiguousarray(limit, dtype=np.float64)
    if not (s.ndim == 1 and s.shape == acc.shape == limit.shape):
        raise PlanningError(f"knot_speeds: expected three (N,) arrays, got {s.shape}, {acc.shape}, {limit.shape}")
    out = np.zeros(s.shape[0])
    if s.shape[0] == 0:
        return out
    runtime.ensure_init()
    feed.knot_speeds(s, acc, limit, out)
    return out


def _time_model(
    mach: np.ndarray, tip: np.ndarray, move: np.ndarray, machine: MachineConfig, *, rho_mm_per_rad: float,
    corner_stop_deg: float
) -> tuple[np.ndarray, ...]:
    """The Taichi kernel ``kernels.feed.time_model``: (s, vlim, acc, tip_len, knot limit, speed, segment time).

    mach : (N, 5) float64, tip : (N, 3) float64, move : (N,) int, N >= 3,
    as :func:`_check` returns them. Each output is (N,) float64, as
    :func:`segment_limits`, :func:`knot_limits`, :func:`knot_speeds` and
    :func:`segment_times` (its numpy twins) return it.
    """
    from .kernels import feed

    n = mach.shape[0]
    limits = np.concatenate((
        [machine.feed_mm_min / 60.0, machine.rapid_mm_min / 60.0],
        np.asarray(machine.max_velocity, dtype=np.float64) / 60.0,
        np.asarray(machine.max_acceleration, dtype=np.float64),
        [float(rho_mm_per_rad), math.cos(math.radians(corner_stop_deg)) - 1e-12, _ZERO_MM, _BIG],
    )).astype(np.float64)
    out = [np.empty(n) for _ in range(7)]
    runtime.ensure_init()
    feed.time_model(mach, tip, np.ascontiguousarray(move, dtype=np.int32), limits, *out, np.empty((n, 3)),
                    np.empty(n, dtype=np.int32), np.empty(n, dtype=np.int32))
    return tuple(out)


def _estimate_blended(
    toolpath: Toolpath,
    machine: MachineConfig,
    *,
    rho_mm_per_rad: float = RHO_MM_PER_RAD,
    corner_stop_deg: float = CORNER_STOP_DEG,
) -> TimeEstimate:
    """Machining time of ``toolpath`` on ``machine`` (see the module docstring for the model).

    Parameters
    ----------
    toolpath : Toolpath
        Uses ``machine`` (N, 5) mm/deg, ``tip`` (N, 3) mm and ``move`` (N,).
    machine : MachineConfig
        Feed, rapid and per-axis velocity/acceleration limits.
    rho_mm_per_rad : float, optional
        Weight of rotations in the path parameter (mm per rad), default 1.
    corner_stop_deg : float, optional
        The tool stops where the tip direction turns by more than this.
    """
    if not (math.isfinite(rho_mm_per_rad) and rho_mm_per_rad > 0):
        raise PlanningError(f"rho_mm_per_rad: expected > 0, got {rho_mm_per_rad!r}")
    if not 0.0 <= corner_stop_deg <= 180.0:
        raise PlanningError(f"corner_stop_deg: expected 0..180, got {corner_stop_deg!r}")
    if toolpath.n_points >= 3 and not runtime.is_gpu():  # the whole model in one CPU kernel launch (serial loops)
        mach, tip, move = _check(toolpath)
        _s, _vlim, _acc, _tip_len, _limit, speed, seg_t = _time_model(
            mach, tip, move, machine, rho_mm_per_rad=rho_mm_per_rad, corner_stop_deg=corner_stop_deg
        )
    else:
        s, vlim, acc, tip_len = segment_limits(toolpath, machine, rho_mm_per_rad=rho_mm_per_rad)
        limit = knot_limits(toolpath, vlim, tip_len, corner_stop_deg=corner_stop_deg)
        speed = knot_speeds(s, acc, limit)
        seg_t = segment_times(s, vlim, acc, speed)
        move = np.asarray(toolpath.move)
        mach = np.asarray(toolpath.machine, dtype=np.float64)
    if mach.shape[0] > 1:
        dbc = np.abs(np.diff(mach[:, 3:5], axis=0)).sum(axis=0)
    else:
        dbc = np.zeros(2)
    moved = np.arange(seg_t.shape[0]) > 0
    est = TimeEstimate(
        total_s=float(seg_t.sum()),
        cut_s=float(seg_t[moved & (move == CUT)].sum()),
        link_s=float(seg_t[moved & (move == LINK)].sum()),
        rapid_s=float(seg_t[moved & (move == RAPID)].sum()),
        segment_s=seg_t,
        speed=speed,
        b_travel_deg=float(dbc[0]),
        c_travel_deg=float(dbc[1]),
    )
    log.debug("estimated %.3f s over %d points (%d stops)", est.total_s, toolpath.n_points, est.n_stops)
    return est


def linuxcnc_segments(
    toolpath: Toolpath,
    machine: MachineConfig,
    block_s: np.ndarray | None,
    *,
    feed_mode: str = "inverse_time",
    decimals: int = 4,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What LinuxCNC's planner makes of each block of tpath's G-code, vectorised.

    Segment i (into point i) moves the machine axes by ``dq`` (positions
    rounded to ``decimals`` as the G-code writes them). Its planner length is
    the X Y Z distance (mm), or the B C distance (deg) for a pure rotation;
    its acceleration the largest that keeps every axis within its limit
    (emccanon's ``getStraightAcceleration``; the planner halves it next to a
    parabolic blend); its speed the least of the
    programmed feed (G93: F = 60 / ``block_s`` per minute times the length,
    F rounded as written; G94: ``feed_mm_min``; G0: the traverse rate
    ``rapid_mm_min``), every axis velocity, and the length over 1.02 servo
    periods (``TP_MIN_SEGMENT_CYCLES``).

    Returns (N,) float64 arrays: length, velocity cap, acceleration (0, inf,
    0 where nothing moves: LinuxCNC drops such blocks), a bool "moves", the
    (N, 3) unit X Y Z direction (0 for pure rotations) and a bool "turns B
    or C" (such segments are never arc-blended: ``tcRotaryMotionCheck``).
    """
    from .gcode import inverse_time_f

    mach = np.round(np.asarray(toolpath.machine, dtype=np.float64), int(decimals))
    n = mach.shape[0]
    length = np.zeros(n)
    vel = np.full(n, np.inf)
    acc = np.zeros(n)
    moves = np.zeros(n, dtype=bool)
    direction = np.zeros((n, 3))
    rotary = np.zeros(n, dtype=bool)
    if n < 2:
        return length, vel, acc, moves, direction, rotary
    dq = np.abs(np.diff(mach, axis=0))
    tiny = 0.5 * 10.0 ** (-int(decimals))
    dq[dq < tiny] = 0.0
    l_xyz = np.sqrt(dq[:, 0] ** 2 + dq[:, 1] ** 2 + dq[:, 2] ** 2)
    l_rot = np.sqrt(dq[:, 3] ** 2 + dq[:, 4] ** 2)
    linear = l_xyz > 0.0
    target = np.where(linear, l_xyz, l_rot)
    moving = target > 0.0
    rapid = np.asarray(toolpath.move)[1:] == RAPID
    if feed_mode == "inverse_time":
        if block_s is None:
            raise PlanningError("linuxcnc_segments: inverse-time feed needs the block times")
        f = np.round(inverse_time_f(np.asarray(block_s)[1:], decimals=decimals), int(decimals))
        v_req = target * f / 60.0
    else:
        v_req = np.full(n - 1, machine.feed_mm_min / 60.0)
    v_req = np.where(rapid, machine.rapid_mm_min / 60.0, v_req)
    v_axis = np.asarray(machine.max_velocity, dtype=np.float64) / 60.0
    a_axis = np.asarray(machine.max_acceleration, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(dq > 0.0, target[:, None] / dq, np.inf)
    v = np.minimum(v_req, _row_min(v_axis * ratio))
    v = np.where(linear, np.minimum(v, machine.rapid_mm_min / 60.0), v)
    v = np.minimum(v, target / (machine.servo_period_s * LINUXCNC_MIN_SEGMENT_CYCLES))
    a = _row_min(a_axis * ratio)
    length[1:] = np.where(moving, target, 0.0)
    vel[1:] = np.where(moving, v, np.inf)
    acc[1:] = np.where(moving, a, 0.0)
    moves[1:] = moving
    with np.errstate(divide="ignore", invalid="ignore"):
        direction[1:] = np.where(linear[:, None], np.diff(mach[:, :3], axis=0) / l_xyz[:, None], 0.0)
    rotary[1:] = l_rot > 0.0
    return length, vel, acc, moves, direction, rotary


def linuxcnc_corners(length: np.ndarray, acc: np.ndarray, direction: np.ndarray, rotary: np.ndarray) -> np.ndarray:
    """Speed limit (M,) of the junction after each of M consecutive moving segments; -1 for a parabolic blend.

    A junction is arc-blended (tangent, the speed carries on) when neither
    segment turns B or C and both move X Y Z; the arc's radius is the
    largest that keeps within the blend tolerance (a quarter of the shorter
    segment, G64 without P) and uses at most half of either segment, and it
    is taken at the normal share of the acceleration (sqrt(3) / 2,
    ``BLEND_ACC_RATIO_NORMAL``): ``v = sqrt(a_n R)``. ``acc`` is the
    axis-limited acceleration (before halving).
    """
    m = length.shape[0]
    out = np.full(m, -1.0)
    if m < 2:
        return out
    moving_xyz = np.abs(direction).sum(axis=1) > 0
    k = np.flatnonzero(~rotary[:-1] & ~rotary[1:] & moving_xyz[:-1] & moving_xyz[1:])  # the tangent junctions
    if k.size == 0:
        return out
    l_min = np.minimum(length[k], length[k + 1])
    cos_phi = np.clip(np.einsum("ij,ij->i", direction[k], direction[k + 1]), -1.0, 1.0)
    half = 0.5 * np.arccos(cos_phi)  # half the turn angle
    with np.errstate(divide="ignore", invalid="ignore"):
        r_geom = 0.5 * l_min / np.tan(half)
        r_tol = 0.25 * l_min / (1.0 / np.cos(half) - 1.0)
        radius = np.where(half > 1e-12, np.minimum(r_geom, r_tol), np.inf)
    a_n = math.sqrt(0.75) * np.minimum(acc[k], acc[k + 1])
    v = np.where(half < 0.5 * math.pi - 1e-9, np.sqrt(a_n * radius), 0.0)
    out[k] = np.minimum(v, _BIG)
    return out


def _linuxcnc_blocks(
    toolpath: Toolpath, machine: MachineConfig, block_s: np.ndarray | None, *, feed_mode: str, decimals: int
) -> tuple[np.ndarray, ...]:
    """The Taichi kernel ``kernels.feed.linuxcnc_blocks``: what :func:`linuxcnc_segments` and
    :func:`linuxcnc_corners` (its numpy twins) give, compacted to the M moving blocks:
    index (M,) int (the point each goes to), length, velocity, acceleration and corner speed (M,)."""
    from .gcode import inverse_time_f
    from .kernels import feed

    mach = np.ascontiguousarray(np.round(np.asarray(toolpath.machine, dtype=np.float64), int(decimals)))
    n = mach.shape[0]
    inverse = feed_mode == "inverse_time"
    if inverse:
        if block_s is None:
            raise PlanningError("linuxcnc_segments: inverse-time feed needs the block times")
        f = np.round(inverse_time_f(np.asarray(block_s, dtype=np.float64), decimals=decimals), int(decimals))
    else:
        f = np.zeros(n)
    limits = np.concatenate((
        [machine.feed_mm_min / 60.0, machine.rapid_mm_min / 60.0],
        np.asarray(machine.max_velocity, dtype=np.float64) / 60.0,
        np.asarray(machine.max_acceleration, dtype=np.float64),
        [machine.servo_period_s * LINUXCNC_MIN_SEGMENT_CYCLES, 0.5 * 10.0 ** (-int(decimals)), 1.0 if inverse else 0.0],
    )).astype(np.float64)
    out = [np.empty(n) for _ in range(3)]
    direction = np.empty((n, 3))
    rotary = np.empty(n, dtype=np.int32)
    index = np.empty(n, dtype=np.int32)
    corner = np.empty(n)
    runtime.ensure_init()
    m = int(feed.linuxcnc_blocks(mach, np.ascontiguousarray(f), np.ascontiguousarray(toolpath.move, dtype=np.int32),
                                 limits, *out, direction, rotary, index, corner))
    return index[:m].astype(np.int64), out[0][:m], out[1][:m], out[2][:m], corner[:m]


def parabolic_blend_times(
    seg_len: np.ndarray, seg_vel: np.ndarray, seg_acc: np.ndarray, corner_vel: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Taichi kernel ``kernels.feed.parabolic_blend_times`` on (M,) float64 arrays of moving segments.

    ``corner_vel`` (M,) as :func:`linuxcnc_corners` returns it (default: every
    junction a parabolic blend). Returns segment times (s), start and final speeds.
    """
    from .kernels import feed

    L = np.ascontiguousarray(seg_len, dtype=np.float64)
    V = np.ascontiguousarray(seg_vel, dtype=np.float64)
    A = np.ascontiguousarray(seg_acc, dtype=np.float64)
    C = np.full(L.shape, -1.0) if corner_vel is None else np.ascontiguousarray(corner_vel, dtype=np.float64)
    if not (L.ndim == 1 and L.shape == V.shape == A.shape == C.shape):
        raise PlanningError(
            f"parabolic_blend_times: expected four (M,) arrays, got {L.shape}, {V.shape}, {A.shape}, {C.shape}"
        )
    seg_t = np.zeros(L.shape[0])
    start = np.zeros(L.shape[0])
    end = np.zeros(L.shape[0])
    if L.shape[0]:
        runtime.ensure_init()
        feed.parabolic_blend_times(L, V, A, C, seg_t, start, end)
    return seg_t, start, end


def estimate_time(
    toolpath: Toolpath,
    machine: MachineConfig,
    *,
    model: str | None = None,
    feed_mode: str = "inverse_time",
    decimals: int = 4,
    rho_mm_per_rad: float = RHO_MM_PER_RAD,
    corner_stop_deg: float = CORNER_STOP_DEG,
) -> TimeEstimate:
    """Machining time of ``toolpath`` on ``machine``.

    Parameters
    ----------
    toolpath : Toolpath
        Uses ``machine`` (N, 5) mm/deg, ``tip`` (N, 3) mm and ``move`` (N,).
    machine : MachineConfig
        Feed, rapid, per-axis velocity/acceleration limits, servo period.
    model : str, optional
        ``"linuxcnc"`` or ``"blended"``; default ``machine.time_model``.
        "blended" is the kinematic feed model of the module docstring (the
        tool carries its speed through gentle corners). "linuxcnc" is what
        LinuxCNC 2.9's planner does with tpath's G-code (see
        :func:`linuxcnc_segments`, :func:`linuxcnc_corners` and
        ``kernels.feed.parabolic_blend_times``): a segment that moves B or C
        is never arc-blended, so it runs its own trapezoid to rest at half
        the acceleration and the next one starts under its final
        deceleration (a parabolic blend); junctions of X Y Z moves are
        arc-blended, with look-ahead, and keep their speed. The G93 F
        words are the "blended" model's block times (as :mod:`tpath.gcode`
        writes them), so that model runs first.
    feed_mode, decimals : optional
        As ``gcode.feed_mode`` and ``gcode.decimals`` (the "linuxcnc" model reads the program as written).
    rho_mm_per_rad, corner_stop_deg : float, optional
        Parameters of the "blended" model.
    """
    name = machine.time_model if model is None else model
    if name not in ("linuxcnc", "blended"):
        raise PlanningError(f"model: expected 'linuxcnc' or 'blended', got {name!r}")
    blended = _estimate_blended(toolpath, machine, rho_mm_per_rad=rho_mm_per_rad, corner_stop_deg=corner_stop_deg)
    if name == "blended":
        return blended
    block_s = blended.segment_s if feed_mode == "inverse_time" else None
    n = toolpath.n_points
    seg_t = np.zeros(n)
    speed = np.zeros(n)
    if n >= 2 and not runtime.is_gpu():  # blocks and corners in one CPU kernel launch
        idx, length, vel, acc, corner = _linuxcnc_blocks(toolpath, machine, block_s, feed_mode=feed_mode,
                                                         decimals=decimals)
    else:
        length, vel, acc, moving, direction, rotary = linuxcnc_segments(
            toolpath, machine, block_s, feed_mode=feed_mode, decimals=decimals
        )
        idx = np.flatnonzero(moving)
        length, vel, acc = length[idx], vel[idx], acc[idx]
        corner = linuxcnc_corners(length, acc, direction[idx], rotary[idx])
    if idx.size:
        t, start, _end = parabolic_blend_times(length, vel, acc, corner)
        seg_t[idx] = t
        speed[idx[:-1]] = start[1:]  # at the end of a segment: the next one's speed as it takes over
    move = np.asarray(toolpath.move)
    moved = np.arange(seg_t.shape[0]) > 0
    est = TimeEstimate(
        total_s=float(seg_t.sum()),
        cut_s=float(seg_t[moved & (move == CUT)].sum()),
        link_s=float(seg_t[moved & (move == LINK)].sum()),
        rapid_s=float(seg_t[moved & (move == RAPID)].sum()),
        segment_s=seg_t,
        speed=speed,
        b_travel_deg=blended.b_travel_deg,
        c_travel_deg=blended.c_travel_deg,
    )
    log.debug("LinuxCNC model: %.3f s over %d points", est.total_s, toolpath.n_points)
    return est
