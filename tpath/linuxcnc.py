"""LinuxCNC as a timing backend: its own trajectory planner run headless in the simulator.

:func:`machine_ini` writes a LinuxCNC INI (and :func:`machine_hal` the HAL
file beside it) for the B-C table of a :class:`~tpath.config.MachineConfig`:
identity kinematics (``trivkins``, axes X Y Z B C = joints 0..4, the way
tpath's G-code addresses the machine), every axis' velocity and acceleration
from ``machine.max_velocity`` / ``max_acceleration``, the traverse rate from
``machine.rapid_mm_min``, a 1 ms servo period and LinuxCNC's default arc
blending. Travel limits are wide (continuous C winds far past 360 deg); the
simulated joints follow their commands exactly.

:func:`run_program` runs a G-code program through that machine in the
LinuxCNC simulator (Debian ``linuxcnc-uspace``) and returns the time its
planner needs for a span of program lines. The simulator runs in real time,
so the machine is run ``k`` times faster (:data:`DEFAULT_SPEEDUP`): every
velocity times k, every acceleration times k^2, every F word times k (in
inverse time G93 as in G94), the servo period divided by k and
``ARC_BLEND_RAMP_FREQ`` times k. A trajectory of the scaled machine is the
unscaled one run k times faster, cycle for cycle, so the time counted in HAL
times k is the unscaled machine's. Motion time is counted in HAL, not on the
wall clock: an ``integ`` integrates 1 while the program line
(``motion.program-line``) lies in the span and the machine is moving
(``motion.in-position`` false), per servo cycle.

Running it as root: ``rtapi_app`` refuses unless ``RTAPI_UID`` names an
unprivileged user (65534) and ``RTAPI_FIFO_PATH`` (the master's socket)
lies in a folder that user owns. The ``[DISPLAY]`` program is a small script for the system
Python's ``linuxcnc`` module (:data:`SYSTEM_PYTHON`): e-stop reset,
machine on, home, auto, open, run, wait until idle, read the HAL counter,
exit. LinuxCNC finds its own processes by name when it shuts down, so a run
never starts while ``/tmp/linuxcnc.lock`` exists (another instance is up).
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import re
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from .config import MachineConfig
from .errors import TpathError

log = logging.getLogger(__name__)

#: the interpreter whose ``linuxcnc`` module drives the simulator
SYSTEM_PYTHON = "/usr/bin/python3"
#: LinuxCNC's lock file; present while an instance runs
LOCK_FILE = Path("/tmp/linuxcnc.lock")
#: tpath's own advisory lock: runs from several tpath processes take turns
RUN_GUARD = Path(tempfile.gettempdir()) / "tpath-linuxcnc.guard"
#: how much faster than real time the simulator runs by default
DEFAULT_SPEEDUP = 20.0
#: servo period of the modelled machine (s), LinuxCNC's usual 1 ms
SERVO_PERIOD_S = 0.001
#: LinuxCNC's default [TRAJ] ARC_BLEND_RAMP_FREQ (Hz)
ARC_BLEND_RAMP_FREQ_HZ = 100.0
#: unprivileged user that runs rtapi_app when tpath runs as root
RTAPI_UID = 65534
#: travel limits written to every axis and joint (mm, deg): wide enough for any path
_WIDE = 1.0e7
_AXES = "XYZBC"


class LinuxCNCError(TpathError):
    """LinuxCNC is missing, busy, or its run failed."""


@dataclass(frozen=True)
class LinuxCNCTime:
    """Result of :func:`run_program`.

    Attributes
    ----------
    motion_s : float
        Time the planner moves on program lines ``first_line..last_line``, s
        (the unscaled machine's).
    lines : tuple[int, int]
        The counted span of program lines (1-based, inclusive).
    speedup : float
        The time scale k the simulator ran at.
    wall_s : float
        Wall-clock seconds of the whole run (start-up and shutdown included).
    """

    motion_s: float
    lines: tuple[int, int]
    speedup: float
    wall_s: float


def unavailable_reason() -> str | None:
    """Why the LinuxCNC backend cannot run here (one line), or None when it can."""
    if shutil.which("linuxcnc") is None:
        return "LinuxCNC is not installed (no `linuxcnc` on PATH; Debian package linuxcnc-uspace)"
    if not Path(SYSTEM_PYTHON).is_file():
        return f"LinuxCNC's Python ({SYSTEM_PYTHON}) is missing"
    probe = subprocess.run([SYSTEM_PYTHON, "-c", "import linuxcnc"], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"{SYSTEM_PYTHON} cannot import LinuxCNC's `linuxcnc` module"
    return None


def available() -> bool:
    """True when :func:`run_program` can run (LinuxCNC and its Python module are installed)."""
    return unavailable_reason() is None


def _g(v: float) -> str:
    return f"{float(v):.12g}"


def machine_ini(
    machine: MachineConfig,
    *,
    speedup: float = 1.0,
    display: str = "axis",
    hal_file: str = "tpath_machine.hal",
    tool_table: str = "tpath_machine.tbl",
    program: str | None = None,
) -> str:
    """LinuxCNC INI text for ``machine`` (see the module docstring).

    Parameters
    ----------
    machine : MachineConfig
        Velocities (mm/min, deg/min) and accelerations (mm/s^2, deg/s^2) of X Y Z B C.
    speedup : float, optional
        Time scale k: velocities x k, accelerations x k^2, servo period / k,
        ARC_BLEND_RAMP_FREQ x k. 1 (the default) is the real machine.
    display : str, optional
        The ``[DISPLAY] DISPLAY`` program (``axis`` for a real machine).
    hal_file, tool_table : str, optional
        Names of the HAL file (:func:`machine_hal`) and tool table beside the INI.
    program : str, optional
        ``[DISPLAY] OPEN_FILE``.
    """
    k = float(speedup)
    if not k > 0:
        raise LinuxCNCError(f"speedup: expected > 0, got {speedup!r}")
    vel = [v / 60.0 * k for v in machine.max_velocity]  # mm/s, deg/s
    acc = [a * k * k for a in machine.max_acceleration]
    v_lin = max(vel[:3])
    a_lin = max(acc[:3])
    lines = [
        "# LinuxCNC machine for tpath's G-code: B-C table, identity kinematics (joints = X Y Z B C)",
        f"# written by tpath; time scale k = {k:g} (1 = the real machine)",
        "[EMC]", "VERSION = 1.1", "MACHINE = tpath-xyzbc-trt", "DEBUG = 0", "",
        "[DISPLAY]", f"DISPLAY = {display}", "GEOMETRY = XYZBC", "POSITION_OFFSET = RELATIVE",
        "POSITION_FEEDBACK = ACTUAL", "MAX_FEED_OVERRIDE = 1.0",
        f"MAX_LINEAR_VELOCITY = {_g(v_lin)}", f"MAX_ANGULAR_VELOCITY = {_g(max(vel[3:]))}",
        *([f"OPEN_FILE = {program}"] if program else []), "",
        "[KINS]", "KINEMATICS = trivkins coordinates=XYZBC", "JOINTS = 5", "",
        "[RS274NGC]", "PARAMETER_FILE = tpath_machine.var", "",
        "[EMCMOT]", "EMCMOT = motmod", "COMM_TIMEOUT = 1.0", f"SERVO_PERIOD = {int(round(SERVO_PERIOD_S * 1e9 / k))}", "",
        "[TASK]", "TASK = milltask", "CYCLE_TIME = 0.001", "",
        "[HAL]", f"HALFILE = {hal_file}", "",
        "[EMCIO]", "EMCIO = io", "CYCLE_TIME = 0.100", f"TOOL_TABLE = {tool_table}", "",
        "[TRAJ]", "COORDINATES = X Y Z B C", "LINEAR_UNITS = mm", "ANGULAR_UNITS = degree",
        f"DEFAULT_LINEAR_VELOCITY = {_g(machine.feed_mm_min / 60.0 * k)}",
        f"MAX_LINEAR_VELOCITY = {_g(machine.rapid_mm_min / 60.0 * k)}",
        f"DEFAULT_LINEAR_ACCELERATION = {_g(a_lin)}", f"MAX_LINEAR_ACCELERATION = {_g(a_lin)}",
        f"MAX_ANGULAR_VELOCITY = {_g(max(vel[3:]))}", f"DEFAULT_ANGULAR_VELOCITY = {_g(max(vel[3:]))}",
        "ARC_BLEND_ENABLE = 1", "ARC_BLEND_FALLBACK_ENABLE = 0", "ARC_BLEND_OPTIMIZATION_DEPTH = 50",
        "ARC_BLEND_GAP_CYCLES = 4", f"ARC_BLEND_RAMP_FREQ = {_g(ARC_BLEND_RAMP_FREQ_HZ * k)}",
        "POSITION_FILE = tpath_machine.position", "NO_FORCE_HOMING = 1", "",
    ]
    for j, name in enumerate(_AXES):
        kind = "LINEAR" if j < 3 else "ANGULAR"
        common = [f"MIN_LIMIT = {_g(-_WIDE)}", f"MAX_LIMIT = {_g(_WIDE)}",
                  f"MAX_VELOCITY = {_g(vel[j])}", f"MAX_ACCELERATION = {_g(acc[j])}"]
        lines += [f"[AXIS_{name}]", *common, ""]
        lines += [f"[JOINT_{j}]", f"TYPE = {kind}", "HOME = 0", "HOME_SEARCH_VEL = 0", "HOME_SEQUENCE = 0",
                  "FERROR = 1e9", "MIN_FERROR = 1e9", *common, ""]
    return "\n".join(lines)


def machine_hal(*, count_lines: tuple[int, int] | None = None) -> str:
    """HAL file for :func:`machine_ini`: simulated joints that follow their commands exactly.

    With ``count_lines = (first, last)`` it also counts motion time: ``integ.0.out``
    (s of the scaled machine) integrates while ``motion.program-line`` is in
    ``first..last`` and ``motion.in-position`` is false.
    """
    lines = [
        "# simulated B-C table for tpath's G-code (written by tpath)",
        "loadrt [KINS]KINEMATICS",
        "loadrt [EMCMOT]EMCMOT servo_period_nsec=[EMCMOT]SERVO_PERIOD num_joints=[KINS]JOINTS",
        "addf motion-command-handler servo-thread",
        "addf motion-controller servo-thread",
    ]
    for j in range(len(_AXES)):
        lines.append(f"net j{j}-pos joint.{j}.motor-pos-cmd => joint.{j}.motor-pos-fb")
    lines += [
        "net estop-loop iocontrol.0.user-enable-out => iocontrol.0.emc-enable-in",
        "net tool-prep-loop iocontrol.0.tool-prepare => iocontrol.0.tool-prepared",
        "net tool-change-loop iocontrol.0.tool-change => iocontrol.0.tool-changed",
    ]
    if count_lines is not None:
        first, last = count_lines
        lines += [
            "loadrt conv_s32_float count=1",
            "loadrt wcomp count=1",
            "loadrt not count=1",
            "loadrt and2 count=1",
            "loadrt conv_bit_float count=1",
            "loadrt integ count=1",
            "addf conv-s32-float.0 servo-thread",
            "addf wcomp.0 servo-thread",
            "addf not.0 servo-thread",
            "addf and2.0 servo-thread",
            "addf conv-bit-float.0 servo-thread",
            "addf integ.0 servo-thread",
            "net tp-line motion.program-line => conv-s32-float.0.in",
            "net tp-line-f conv-s32-float.0.out => wcomp.0.in",
            f"setp wcomp.0.min {first - 0.5}",
            f"setp wcomp.0.max {last + 0.5}",
            "net tp-inpos motion.in-position => not.0.in",
            "net tp-in-span wcomp.0.out => and2.0.in0",
            "net tp-moving not.0.out => and2.0.in1",
            "net tp-count and2.0.out => conv-bit-float.0.in",
            "net tp-count-f conv-bit-float.0.out => integ.0.in",
        ]
    return "\n".join(lines) + "\n"


#: the [DISPLAY] program: drives the run through the system Python's linuxcnc module
_DRIVER = r'''#!/usr/bin/python3
"""Run one program on the LinuxCNC simulator and write the HAL motion counter as JSON."""
import json, os, subprocess, sys, time
import linuxcnc

out = os.environ["TPATH_LCNC_RESULT"]
prog = os.environ["TPATH_LCNC_PROGRAM"]
limit = float(os.environ.get("TPATH_LCNC_TIMEOUT", "600"))
res = {"ok": False, "errors": []}
try:
    s = linuxcnc.stat(); c = linuxcnc.command(); e = linuxcnc.error_channel()
    def poll():
        for _ in range(100):  # the status buffer can be briefly invalid under load
            try:
                s.poll()
                return
            except linuxcnc.error:
                time.sleep(0.02)
        s.poll()
    def wait(pred, what, t=30.0):
        t0 = time.time()
        while time.time() - t0 < t:
            poll()
            if pred():
                return
            time.sleep(0.01)
        raise RuntimeError("timed out waiting for " + what)
    wait(lambda: True, "status")
    c.state(linuxcnc.STATE_ESTOP_RESET); c.wait_complete()
    c.state(linuxcnc.STATE_ON); c.wait_complete()
    wait(lambda: s.task_state == linuxcnc.STATE_ON, "machine on")
    c.mode(linuxcnc.MODE_MANUAL); c.wait_complete()
    c.teleop_enable(0); c.wait_complete()
    c.home(-1); c.wait_complete()
    wait(lambda: all(s.homed[:5]), "homing")
    c.mode(linuxcnc.MODE_AUTO); c.wait_complete()
    c.program_open(prog); c.wait_complete()
    c.auto(linuxcnc.AUTO_RUN, 0)
    wait(lambda: s.interp_state != linuxcnc.INTERP_IDLE, "program start", 10.0)
    t0 = time.time()
    while True:
        poll()
        err = e.poll()
        if err:
            res["errors"].append(str(err[1]))
            if err[0] in (linuxcnc.NML_ERROR, linuxcnc.OPERATOR_ERROR):
                break
        if s.interp_state == linuxcnc.INTERP_IDLE and s.queue == 0 and s.inpos:
            break
        if time.time() - t0 > limit:
            res["errors"].append("program did not finish in %g s" % limit)
            break
        time.sleep(0.02)
    time.sleep(0.05)
    val = subprocess.run(["halcmd", "-s", "getp", "integ.0.out"], capture_output=True, text=True).stdout
    res["integ_s"] = float(val.strip())
    res["ok"] = not any("rror" in m for m in res["errors"])
except Exception as exc:  # report, never hang the run
    res["errors"].append("%s: %s" % (type(exc).__name__, exc))
with open(out, "w") as f:
    json.dump(res, f)
'''

_F_WORD = re.compile(r"F([-+]?[0-9]*\.?[0-9]+)")


def scale_feeds(gcode: str, speedup: float) -> str:
    """``gcode`` with every F word multiplied by ``speedup`` (G93 and G94 alike)."""
    k = float(speedup)
    return _F_WORD.sub(lambda m: f"F{float(m.group(1)) * k:.10g}", gcode)


def body_lines(gcode: str) -> tuple[int, int]:
    """1-based program lines of the first and last tool-path point blocks of tpath's G-code.

    The path's blocks are the ``G0``/``G1`` blocks that carry all five axis
    words; the block before the path (``G0 X Y B C``) has no Z.
    """
    rows = [i + 1 for i, ln in enumerate(gcode.splitlines())
            if re.match(r"^G[01] X\S+ Y\S+ Z\S+ B\S+ C\S+", ln)]
    if not rows:
        raise LinuxCNCError("G-code has no tool-path blocks (G0/G1 with X Y Z B C)")
    return rows[0], rows[-1]


def run_program(
    gcode: str,
    machine: MachineConfig,
    *,
    lines: tuple[int, int] | None = None,
    speedup: float = DEFAULT_SPEEDUP,
    timeout_s: float = 900.0,
    workdir: str | Path | None = None,
    lock_wait_s: float = 900.0,
) -> LinuxCNCTime:
    """Time ``gcode`` on LinuxCNC's planner for ``machine`` (see the module docstring).

    Parameters
    ----------
    gcode : str
        The program (tpath's G-code; any LinuxCNC program ending in M2 works).
    machine : MachineConfig
        Axis limits of the simulated machine.
    lines : (int, int), optional
        1-based program lines whose motion is counted; default the tool-path
        blocks from point 1 to the last point (:func:`body_lines`), the span
        :func:`tpath.kinematics.estimate_time` covers.
    speedup : float, optional
        Time scale k (default :data:`DEFAULT_SPEEDUP`).
    timeout_s : float, optional
        Wall-clock limit of the whole run.
    workdir : path, optional
        Folder for the generated config (default a temporary one, removed).
    lock_wait_s : float, optional
        How long to wait for another instance to finish (its lock file to go).
    """
    why = unavailable_reason()
    if why:
        raise LinuxCNCError(why)
    t_lock = time.monotonic()
    guard = open(RUN_GUARD, "a")  # tpath's own runs queue on this lock: no two start together
    try:
        while True:
            try:
                fcntl.flock(guard, fcntl.LOCK_EX | fcntl.LOCK_NB)
                if not LOCK_FILE.exists():
                    break
                fcntl.flock(guard, fcntl.LOCK_UN)
            except BlockingIOError:
                pass
            if time.monotonic() - t_lock >= lock_wait_s:
                raise LinuxCNCError(
                    f"another LinuxCNC instance is running ({LOCK_FILE} exists); not starting a second one"
                )
            time.sleep(0.2)
        return _run_locked(gcode, machine, lines=lines, speedup=speedup, timeout_s=timeout_s, workdir=workdir)
    finally:
        guard.close()  # releases the lock


def _run_locked(gcode, machine, *, lines, speedup, timeout_s, workdir) -> LinuxCNCTime:
    """:func:`run_program` once no other instance runs (the caller holds the run guard)."""
    if lines is None:
        first, last = body_lines(gcode)
        lines = (first + 1, last)
    k = float(speedup)
    own = workdir is None
    root = Path(tempfile.mkdtemp(prefix="tpath-lcnc-")) if own else Path(workdir)
    root.mkdir(parents=True, exist_ok=True)
    t_wall = time.monotonic()
    try:
        ngc = root / "program.ngc"
        ngc.write_text(scale_feeds(gcode, k))
        driver = root / "tpath_driver.py"
        driver.write_text(_DRIVER)
        driver.chmod(0o755)
        (root / "tpath_machine.ini").write_text(machine_ini(machine, speedup=k, display=str(driver)))
        (root / "tpath_machine.hal").write_text(machine_hal(count_lines=lines))
        (root / "tpath_machine.tbl").write_text("T1 P1 Z0 D6 ;tpath ball end\n")
        result = root / "result.json"
        env = dict(os.environ)
        env.pop("DISPLAY", None)
        env.update(TPATH_LCNC_RESULT=str(result), TPATH_LCNC_PROGRAM=str(ngc), TPATH_LCNC_TIMEOUT=str(timeout_s))
        if os.geteuid() == 0:
            fifo = root / "rtapi_fifo"
            fifo.mkdir(exist_ok=True)
            os.chown(fifo, RTAPI_UID, RTAPI_UID)
            os.chmod(root, 0o755)
            env.update(RTAPI_UID=str(RTAPI_UID), RTAPI_FIFO_PATH=str(fifo / "rtapi_fifo"))  # the socket's path
        log_path = root / "linuxcnc.log"
        with open(log_path, "w") as logf:
            proc = subprocess.Popen(["linuxcnc", str(root / "tpath_machine.ini")], cwd=root, env=env,
                                    stdin=subprocess.DEVNULL, stdout=logf, stderr=subprocess.STDOUT,
                                    start_new_session=True)
            try:
                proc.wait(timeout=timeout_s + 60.0)
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGTERM)  # the script's trap shuts LinuxCNC down
                try:
                    proc.wait(timeout=60.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                raise LinuxCNCError(f"LinuxCNC run did not finish in {timeout_s:g} s")
        if not result.is_file():
            tail = log_path.read_text(errors="replace")[-600:].strip().replace("\n", " | ")
            raise LinuxCNCError(f"LinuxCNC run gave no result (exit {proc.returncode}): {tail}")
        res = json.loads(result.read_text())
        if not res.get("ok") or "integ_s" not in res:
            raise LinuxCNCError(f"LinuxCNC run failed: {'; '.join(res.get('errors', [])) or 'no motion counted'}")
        out = LinuxCNCTime(motion_s=float(res["integ_s"]) * k, lines=tuple(lines), speedup=k,
                           wall_s=time.monotonic() - t_wall)
        log.info("LinuxCNC: %.3f s of motion on lines %d..%d (k = %g, %.1f s wall)", out.motion_s, *lines, k,
                 out.wall_s)
        return out
    finally:
        if own:
            shutil.rmtree(root, ignore_errors=True)
