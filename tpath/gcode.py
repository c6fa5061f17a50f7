"""Post-processor: G-code for a B-C table-tilting machine, LinuxCNC / ISO dialect (SPEC 9).

One block per tool-path point, from ``toolpath.machine`` (X Y Z mm, B C deg;
C is continuous, never wrapped to 0..360): ``G0`` for RAPID moves, ``G1``
for CUT and LINK moves. The program::

    (comments: part, tool, scallop, generator version, ...)
    G21 G90 G17 G40 G49 G93        metric, absolute, XY plane, no compensation;
                                   G93 inverse time or G94 mm/min (gcode.feed_mode)
    T1 M6                          tool change (tool.number)
    G43 H1                         tool length offset of that tool: Z is the tip
    S12000 M3                      spindle clockwise
    M8                             coolant: M8 flood, M7 mist, none when "off"
    G0 Z<safe>                     retract first, at the current X Y B C
    G0 X Y B C                     position over the first point at safe Z
    G0 X Y Z B C ...               the path, one block per point
    G1 X Y Z B C F ...
    G0 Z<safe>                     retract
    M5 / M9 / M2                   spindle off, coolant off, program end

Feed words:

- ``"inverse_time"`` (G93, the default): every G1 block carries
  ``F = 1 / t`` (1/min) with t the block time of the "blended" kinematic
  feed model (:func:`tpath.kinematics.estimate_time` with ``model="blended"``),
  so that no block asks for more than the feed and axis limits allow. The
  header's estimated time is ``machine.time_model``'s (by default what
  LinuxCNC's planner takes for these blocks). F is clamped to
  ``[10^-decimals, MAX_INVERSE_TIME]``: a zero-length block gets the maximum.
  LinuxCNC requires F on every G1 in G93 mode; G0 ignores the feed mode, so
  the program stays in G93 throughout (M2 resets it to G94).
- ``"mm_per_min"`` (G94): F = ``machine.feed_mm_min`` on the first G1 block
  (F is modal and never changes afterwards).

Safe Z is ``clearance_mm`` above both the highest machine Z of the path and
the sphere about the pivot that holds every path point, so that the table
can turn at safe Z without the rotated path coming up to the tool.
Comments are sanitised (no nested parentheses, ASCII only, each starts with
a fixed word so that none reads as a LinuxCNC ``(MSG,`` / ``(DEBUG,``
command). Lines stay under 100 characters; no block repeats an axis word.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from .atomic import write_atomic
from .config import Config
from .errors import PlanningError
from .kinematics import estimate_time
from .machine import limit_violations
from .runtime import tpath_version
from .toolpath import CUT, LINK, RAPID, Toolpath

log = logging.getLogger(__name__)

#: the largest inverse-time F word (1/min): a block lasts at least 60 us
MAX_INVERSE_TIME = 1.0e6
#: rows formatted per chunk (bounds the memory of the one-shot % formatting)
_CHUNK = 50_000
_COMMENT_MAX = 90


def _comment(text: str, prefix: str) -> list[str]:
    """Comment blocks ``(prefix text)`` for free text: ASCII, no parentheses, short lines."""
    out = []
    for line in str(text).splitlines():
        line = f"{prefix} {line}".replace("(", "[").replace(")", "]")
        line = re.sub(r"[^\x20-\x7e]", "?", line).strip()
        while line:
            out.append(f"({line[:_COMMENT_MAX]})")
            line = line[_COMMENT_MAX:].strip()
    return out


def inverse_time_f(segment_s: np.ndarray, *, decimals: int = 4) -> np.ndarray:
    """Inverse-time F words (1/min) for block times (N,) s: ``60 / t``, clamped.

    Zero or negative times get :data:`MAX_INVERSE_TIME`; no F is below
    ``10^-decimals`` (which would print as 0).
    """
    t = np.asarray(segment_s, dtype=np.float64)
    with np.errstate(divide="ignore"):
        f = np.where(t > 0.0, 60.0 / np.where(t > 0.0, t, 1.0), MAX_INVERSE_TIME)
    return np.clip(f, 10.0 ** (-int(decimals)), MAX_INVERSE_TIME)


def safe_z_mm(toolpath: Toolpath, config: Config) -> float:
    """Retract height (machine Z, mm) at which the table may turn freely.

    ``clearance_mm`` above the larger of the path's highest machine Z and
    ``pivot_z + max |tip - pivot|`` (the highest any path point can get under
    any table rotation).
    """
    pivot = np.asarray(config.machine.pivot_mm, dtype=np.float64)
    tip = np.asarray(toolpath.tip, dtype=np.float64)
    reach = float(np.linalg.norm(tip - pivot, axis=1).max()) if len(tip) else 0.0
    top = float(np.asarray(toolpath.machine)[:, 2].max()) if len(tip) else pivot[2]
    return max(top, pivot[2] + reach) + config.planner.clearance_mm


def _number(value: float, decimals: int) -> str:
    v = float(np.round(value, decimals)) + 0.0  # + 0.0 turns -0.0 into 0.0
    return f"{v:.{decimals}f}"


def _body(mach: np.ndarray, move: np.ndarray, feed: np.ndarray, decimals: int) -> str:
    """Blocks for every point: (N, 5) positions, (N,) moves, (N,) F or NaN (no F word)."""
    num = f"%.{decimals}f"
    axes = f"X{num} Y{num} Z{num} B{num} C{num}"
    templates = np.array([f"G0 {axes}\n", f"G1 {axes}\n", f"G1 {axes} F{num}\n"], dtype=object)
    kind = np.where(move == RAPID, 0, np.where(np.isnan(feed), 1, 2))
    kind[0] = 0  # the first point is always reached by a rapid
    vals = np.empty((mach.shape[0], 6))
    vals[:, :5] = mach
    vals[:, 5] = np.where(kind == 2, feed, 0.0)
    vals = np.round(vals, decimals) + 0.0
    keep = np.ones(vals.shape, dtype=bool)
    keep[:, 5] = kind == 2
    parts = []
    for lo in range(0, mach.shape[0], _CHUNK):
        hi = min(lo + _CHUNK, mach.shape[0])
        tmpl = "".join(templates[kind[lo:hi]].tolist())
        parts.append(tmpl % tuple(vals[lo:hi][keep[lo:hi]].tolist()))
    return "".join(parts)


def gcode_text(
    toolpath: Toolpath,
    config: Config,
    *,
    part_id: str,
    header_comment: str = "",
    check_limits: bool = True,
) -> str:
    """The G-code program of a tool path (see the module docstring).

    Parameters
    ----------
    toolpath : Toolpath
        Uses ``machine`` (N, 5) X Y Z mm, B C deg and ``move`` (N,); N >= 1.
    config : Config
        ``gcode`` (feed mode, spindle, coolant, decimals), ``tool`` (number,
        radius, scallop), ``machine`` (feed and limits) and
        ``planner.clearance_mm`` (safe Z).
    part_id : str
        Named in the header comment.
    header_comment : str, optional
        Extra free text for the header (one comment block per line).
    check_limits : bool, optional
        Raise :class:`PlanningError` when B or C leaves the machine limits
        (default True).

    Returns
    -------
    str
        The program, ``\\n`` line ends, ending with a newline.
    """
    mach = np.ascontiguousarray(toolpath.machine, dtype=np.float64)
    if mach.ndim != 2 or mach.shape[1] != 5 or mach.shape[0] == 0:
        raise PlanningError(f"toolpath.machine: expected (N, 5) with N >= 1, got shape {mach.shape}")
    if not np.isfinite(mach).all():
        raise PlanningError("toolpath.machine: expected finite values, got NaN or inf")
    move = np.asarray(toolpath.move).astype(np.int64)
    if move.shape != (mach.shape[0],) or not np.isin(move, (CUT, LINK, RAPID)).all():
        raise PlanningError(f"toolpath.move: expected ({mach.shape[0]},) codes 0, 1, 2, got {move.shape}")
    if check_limits:
        bad = limit_violations(mach, config.machine)
        if bad:
            raise PlanningError(f"gcode for part {part_id!r}: {'; '.join(bad)}")

    g = config.gcode
    d = int(g.decimals)
    inverse = g.feed_mode == "inverse_time"
    feed = np.full(mach.shape[0], np.nan)
    est_line = []
    if inverse:
        blocks = estimate_time(toolpath, config.machine, model="blended")
        feed = inverse_time_f(blocks.segment_s, decimals=d)
    est = estimate_time(toolpath, config.machine, feed_mode=g.feed_mode, decimals=d)
    est_line = [f"(estimated time: {est.total_s:.1f} s, cut {est.cut_s:.1f} s, {config.machine.time_model} model)"]
    if not inverse:
        first_g1 = np.flatnonzero(move[1:] != RAPID)
        if first_g1.size:
            feed[first_g1[0] + 1] = config.machine.feed_mm_min
    feed[move == RAPID] = np.nan

    tool = config.tool
    rpm = float(g.spindle_rpm)
    spindle = str(int(rpm)) if rpm.is_integer() else _number(rpm, d)
    zsafe = _number(safe_z_mm(toolpath, config), d)
    x0, y0, _, b0, c0 = (_number(v, d) for v in mach[0])
    lines = [
        *_comment(str(part_id), "part:"),
        *_comment(f"T{tool.number} ball end R {tool.radius_mm:g} mm, scallop {tool.scallop_mm:g} mm", "tool:"),
        *_comment(f"tpath {tpath_version()}, program {g.program_number}", "generated by"),
        *_comment(
            f"{'inverse time G93' if inverse else 'G94 mm/min'}, "
            f"nominal {config.machine.feed_mm_min:g} mm/min, {mach.shape[0]} points",
            "feed:",
        ),
        *est_line,
        *_comment(header_comment, "note:"),
        f"G21 G90 G17 G40 G49 {'G93' if inverse else 'G94'}",
        f"T{int(tool.number)} M6",
        f"G43 H{int(tool.number)}",
        f"S{spindle} M3",
        *({"flood": ["M8"], "mist": ["M7"]}.get(g.coolant, [])),
        f"G0 Z{zsafe}",
        f"G0 X{x0} Y{y0} B{b0} C{c0}",
    ]
    end = [f"G0 Z{zsafe}", "M5", "M9", "M2"]
    return "\n".join(lines) + "\n" + _body(mach, move, feed, d) + "\n".join(end) + "\n"


def write_gcode(
    path: str | Path,
    toolpath: Toolpath,
    config: Config,
    *,
    part_id: str,
    header_comment: str = "",
) -> Path:
    """Write :func:`gcode_text` to ``path`` atomically (temp file + rename); return the path."""
    out = Path(path)
    text = gcode_text(toolpath, config, part_id=part_id, header_comment=header_comment)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, text)
    log.info("wrote %s (%d blocks)", out, toolpath.n_points)
    return out
