"""Planner configuration: frozen, keyword-only dataclasses with checks.

Defaults are the paper's experiment (ball-end R = 2 mm, scallop h = 0.25 mm,
epsilon = 0.4 rad, feed 1000 mm/min, 10 px/mm, margin 1 mm). A config loads
from TOML (sections ``[tool]``, ``[image]``, ``[planner]``, ``[machine]``,
``[gcode]``, ``[evaluation]``, ``[cad]``, ``[setup]``), is stored as canonical JSON with every result
and hashed (``config_sha256``) so that a batch rerun knows what changed.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .errors import ConfigError


def _positive(name: str, value: float, *, allow_zero: bool = False) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ConfigError(f"{name}: expected a finite number, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(f"{name}: expected {'>= 0' if allow_zero else '> 0'}, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class ToolConfig:
    """Ball-end cutter and the scallop height it may leave (mm)."""

    radius_mm: float = 2.0
    scallop_mm: float = 0.25
    #: "curvature": the exact step for h across the largest convex curvature of
    #: each region (tpath.stepover); "exact": ds = 2 sqrt(h (2R - h)), exact on a
    #: plane; "paper": ds = sqrt(8 h R), Eq. 7, its small-h limit (leaves
    #: 0.268 mm on a plane at the paper's R = 2, h = 0.25).
    step_formula: str = "curvature"
    number: int = 1

    def __post_init__(self) -> None:
        _positive("tool.radius_mm", self.radius_mm)
        _positive("tool.scallop_mm", self.scallop_mm)
        if self.scallop_mm >= self.radius_mm:
            raise ConfigError(
                f"tool.scallop_mm: expected below tool.radius_mm = {self.radius_mm}, got {self.scallop_mm}"
            )
        if self.step_formula not in ("curvature", "exact", "paper"):
            raise ConfigError(
                f"tool.step_formula: expected 'curvature', 'exact' or 'paper', got {self.step_formula!r}"
            )

    @property
    def step_mm(self) -> float:
        """Side step ds (mm) between adjacent CC curves for scallop h on a plane."""
        r, h = self.radius_mm, self.scallop_mm
        if self.step_formula == "paper":
            return math.sqrt(8.0 * h * r)
        return 2.0 * math.sqrt(h * (2.0 * r - h))


@dataclass(frozen=True, kw_only=True)
class ImageConfig:
    """Image (ICS) sampling: resolution sigma (px/mm) and margin Delta (mm)."""

    resolution_px_per_mm: float = 10.0
    margin_mm: float = 1.0
    #: refuse images larger than this many pixels (W x H)
    max_pixels: int = 64_000_000
    #: mm per unit of the file's coordinates (1000 for metres, 25.4 for inches); None = mm, or the unit
    #: the file states
    units_scale: float | None = None

    def __post_init__(self) -> None:
        _positive("image.resolution_px_per_mm", self.resolution_px_per_mm)
        if self.units_scale is not None:
            _positive("image.units_scale", self.units_scale)
        _positive("image.margin_mm", self.margin_mm, allow_zero=True)
        _positive("image.max_pixels", self.max_pixels)


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    """Partitioning, CC curve and linking settings."""

    epsilon_rad: float = 0.4
    #: islands smaller than this merge into a neighbour (mm^2); None = the tool's scale: pi (3R)^2, a region
    #: about three side steps across (spacing "paper": the tool footprint pi R^2)
    min_region_area_mm2: float | None = None
    chordal_tolerance_mm: float = 0.005
    #: a thinned point's tool axis stays this close (rad) to the axis the controller interpolates (B, C linear)
    axis_tolerance_rad: float = 0.01
    #: feed links at most this long (mm) that stay inside the region; None = 2 ds
    max_link_mm: float | None = None
    #: retract height above the highest surface point (mm)
    clearance_mm: float = 5.0
    #: rapids end this far straight above the next start (+Z); the rest is a feed plunge (mm)
    approach_mm: float = 2.0
    #: machine the visible top skin of a non-projectable surface
    allow_overhang: bool = False
    #: cutting direction of closed curves seen from +Z: "ccw" or "cw"
    direction: str = "ccw"
    #: Gaussian sigma (mm) of the inclination used to draw the regions' windows;
    #: the facets of a mesh make theta piecewise constant, and its jagged
    #: iso-lines would make jagged regions (0 = the raw Sobel inclination); None = the ball's radius R, the
    #: scale the ball sees (spacing "paper": 0.5 mm)
    smooth_theta_mm: float | None = None
    #: a slope-angle jump between neighbouring pixels above this is a C0 crease (rad, 15 deg)
    crease_angle_rad: float = 0.2618
    #: a crease counts only between two flanks at least this wide (mm; 0 = every crease); None = the ball's
    #: radius R, so that the facet edges of rough terrain are not creases (spacing "paper": 0)
    crease_min_flank_mm: float | None = None
    #: below this horizontal normal component the C angle is held (pole)
    pole_tolerance: float = 1e-6
    #: a move whose swept ball enters the Z-map deeper than this gets points inserted (mm); a path that
    #: still gouges deeper fails its part
    gouge_tolerance_mm: float = 0.005
    #: side step between CC curves: "paper" (Eq. 8, each region's steepest inclination) or
    #: "iso-scallop" (level sets of the surface eikonal field of the local scallop-limited step)
    spacing: str = "iso-scallop"
    #: rounds of supplementary curves where the ball sweep finds a scallop above h (iso-scallop; 0 = off)
    scallop_rounds: int = 3

    def __post_init__(self) -> None:
        _positive("planner.epsilon_rad", self.epsilon_rad)
        _positive("planner.gouge_tolerance_mm", self.gouge_tolerance_mm)
        if self.epsilon_rad > math.pi / 2:
            raise ConfigError(f"planner.epsilon_rad: expected at most pi/2, got {self.epsilon_rad}")
        if self.min_region_area_mm2 is not None:
            _positive("planner.min_region_area_mm2", self.min_region_area_mm2, allow_zero=True)
        _positive("planner.chordal_tolerance_mm", self.chordal_tolerance_mm)
        _positive("planner.axis_tolerance_rad", self.axis_tolerance_rad)
        if self.axis_tolerance_rad >= math.pi:
            raise ConfigError(f"planner.axis_tolerance_rad: expected below pi, got {self.axis_tolerance_rad}")
        if self.max_link_mm is not None:
            _positive("planner.max_link_mm", self.max_link_mm, allow_zero=True)
        _positive("planner.clearance_mm", self.clearance_mm)
        _positive("planner.approach_mm", self.approach_mm)
        if self.direction not in ("ccw", "cw"):
            raise ConfigError(f"planner.direction: expected 'ccw' or 'cw', got {self.direction!r}")
        _positive("planner.pole_tolerance", self.pole_tolerance, allow_zero=True)
        _positive("planner.crease_angle_rad", self.crease_angle_rad)
        if self.crease_angle_rad >= math.pi / 2:
            raise ConfigError(f"planner.crease_angle_rad: expected below pi/2, got {self.crease_angle_rad}")
        if self.smooth_theta_mm is not None:
            _positive("planner.smooth_theta_mm", self.smooth_theta_mm, allow_zero=True)
        if self.crease_min_flank_mm is not None:
            _positive("planner.crease_min_flank_mm", self.crease_min_flank_mm, allow_zero=True)
        if self.spacing not in ("paper", "iso-scallop"):
            raise ConfigError(f"planner.spacing: expected 'paper' or 'iso-scallop', got {self.spacing!r}")
        if isinstance(self.scallop_rounds, bool) or not isinstance(self.scallop_rounds, int) or self.scallop_rounds < 0:
            raise ConfigError(f"planner.scallop_rounds: expected an integer >= 0, got {self.scallop_rounds!r}")


@dataclass(frozen=True, kw_only=True)
class MachineConfig:
    """B-C table-tilting machine: pivot, axis limits, kinematic limits.

    Defaults describe a small trunnion table whose B (tilt) axis is the slow
    one: linear axes 10 m/min and 2 m/s^2, B 30 deg/s and 60 deg/s^2,
    C 90 deg/s and 360 deg/s^2.
    """

    pivot_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    b_limits_deg: tuple[float, float] = (-5.0, 120.0)
    c_limits_deg: tuple[float, float] | None = None  # None: continuous C
    feed_mm_min: float = 1000.0
    rapid_mm_min: float = 10000.0
    #: max velocity per axis X, Y, Z (mm/min) and B, C (deg/min)
    max_velocity: tuple[float, float, float, float, float] = (10000.0, 10000.0, 10000.0, 1800.0, 5400.0)
    #: max acceleration per axis X, Y, Z (mm/s^2) and B, C (deg/s^2)
    max_acceleration: tuple[float, float, float, float, float] = (2000.0, 2000.0, 2000.0, 60.0, 360.0)
    #: machining-time model: "linuxcnc" (LinuxCNC 2.9's planner: no blending through rotary moves)
    #: or "blended" (speed carried through gentle corners; stops only at sharp ones)
    time_model: str = "linuxcnc"
    #: controller servo (trajectory) period, s; the "linuxcnc" model's time step
    servo_period_s: float = 0.001

    def __post_init__(self) -> None:
        object.__setattr__(self, "pivot_mm", tuple(float(v) for v in self.pivot_mm))
        object.__setattr__(self, "b_limits_deg", tuple(float(v) for v in self.b_limits_deg))
        if self.c_limits_deg is not None:
            object.__setattr__(self, "c_limits_deg", tuple(float(v) for v in self.c_limits_deg))
        object.__setattr__(self, "max_velocity", tuple(float(v) for v in self.max_velocity))
        object.__setattr__(self, "max_acceleration", tuple(float(v) for v in self.max_acceleration))
        if len(self.pivot_mm) != 3:
            raise ConfigError(f"machine.pivot_mm: expected 3 numbers, got {self.pivot_mm!r}")
        for name in ("b_limits_deg", "c_limits_deg"):
            lim = getattr(self, name)
            if lim is not None and (len(lim) != 2 or not lim[0] < lim[1]):
                raise ConfigError(f"machine.{name}: expected [low, high] with low < high, got {lim!r}")
        _positive("machine.feed_mm_min", self.feed_mm_min)
        _positive("machine.rapid_mm_min", self.rapid_mm_min)
        for name in ("max_velocity", "max_acceleration"):
            vals = getattr(self, name)
            if len(vals) != 5:
                raise ConfigError(f"machine.{name}: expected 5 numbers (X Y Z B C), got {vals!r}")
            for axis, v in zip("XYZBC", vals):
                _positive(f"machine.{name}[{axis}]", v)
        if self.time_model not in ("linuxcnc", "blended"):
            raise ConfigError(f"machine.time_model: expected 'linuxcnc' or 'blended', got {self.time_model!r}")
        _positive("machine.servo_period_s", self.servo_period_s)


@dataclass(frozen=True, kw_only=True)
class GcodeConfig:
    """Post-processor settings (LinuxCNC / ISO dialect)."""

    #: "inverse_time" (G93, F = 1/min per block) or "mm_per_min" (G94)
    feed_mode: str = "inverse_time"
    spindle_rpm: float = 12000.0
    coolant: str = "flood"  # "flood" (M8), "mist" (M7) or "off"
    decimals: int = 4
    program_number: int = 1000

    def __post_init__(self) -> None:
        if self.feed_mode not in ("inverse_time", "mm_per_min"):
            raise ConfigError(f"gcode.feed_mode: expected 'inverse_time' or 'mm_per_min', got {self.feed_mode!r}")
        _positive("gcode.spindle_rpm", self.spindle_rpm)
        if self.coolant not in ("flood", "mist", "off"):
            raise ConfigError(f"gcode.coolant: expected 'flood', 'mist' or 'off', got {self.coolant!r}")
        if not 1 <= int(self.decimals) <= 6:
            raise ConfigError(f"gcode.decimals: expected 1..6, got {self.decimals!r}")


@dataclass(frozen=True, kw_only=True)
class EvaluationConfig:
    """The paper's checks: iso-planar benchmarks and scallop/gouge verification."""

    benchmarks: bool = True
    verify: bool = True
    #: constant lead angle of the iso-planar benchmarks along the feed (deg);
    #: 10 deg keeps the ball's dead centre (zero cutting speed) off the surface
    lead_angle_deg: float = 10.0
    #: ball positions are sampled along each move at most this far apart (px; sweep_method "balls")
    sweep_spacing_px: float = 0.5
    #: "capsules": the exact sweep of the ball along every move; "balls": balls sampled sweep_spacing_px apart
    sweep_method: str = "capsules"

    def __post_init__(self) -> None:
        if not -60.0 <= self.lead_angle_deg <= 60.0:
            raise ConfigError(f"evaluation.lead_angle_deg: expected -60..60, got {self.lead_angle_deg}")
        _positive("evaluation.sweep_spacing_px", self.sweep_spacing_px)
        if self.sweep_method not in ("capsules", "balls"):
            raise ConfigError(f"evaluation.sweep_method: expected 'capsules' or 'balls', got {self.sweep_method!r}")


@dataclass(frozen=True, kw_only=True)
class CadConfig:
    """Tessellation of STEP/IGES/BREP files (tpath.loading.cad)."""

    #: largest distance between a triangle and its exact B-rep face (mm); well
    #: below the 0.1 mm pixel and the scallop, so that the Z-map is within
    #: this of the exact surface (over the cosine of the slope)
    tessellation_tolerance_mm: float = 0.005
    #: largest angle between neighbouring triangles' normals on a curved face (deg)
    tessellation_angle_deg: float = 15.0

    def __post_init__(self) -> None:
        _positive("cad.tessellation_tolerance_mm", self.tessellation_tolerance_mm)
        _positive("cad.tessellation_angle_deg", self.tessellation_angle_deg)
        if self.tessellation_angle_deg > 90:
            raise ConfigError(f"cad.tessellation_angle_deg: expected at most 90, got {self.tessellation_angle_deg}")


#: the setup orientations: as stored, searched, or the part-frame axis that points up
ORIENTS = ("none", "auto", "+x", "-x", "+y", "-y", "+z", "-z")


@dataclass(frozen=True, kw_only=True)
class SetupConfig:
    """How the part stands on the table (tpath.setup)."""

    #: "none": as stored (+Z up); "+x" ... "-z": that part axis turned to +Z;
    #: "auto": when the part is not projectable as stored, the best up direction found
    orient: str = "none"

    def __post_init__(self) -> None:
        if self.orient not in ORIENTS:
            raise ConfigError(f"setup.orient: expected one of {', '.join(ORIENTS)}, got {self.orient!r}")


_SECTIONS = {
    "tool": ToolConfig,
    "image": ImageConfig,
    "planner": PlannerConfig,
    "machine": MachineConfig,
    "gcode": GcodeConfig,
    "evaluation": EvaluationConfig,
    "cad": CadConfig,
    "setup": SetupConfig,
}


@dataclass(frozen=True, kw_only=True)
class Config:
    """Everything the planner needs; defaults are the paper's experiment."""

    tool: ToolConfig = field(default_factory=ToolConfig)
    image: ImageConfig = field(default_factory=ImageConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    machine: MachineConfig = field(default_factory=MachineConfig)
    gcode: GcodeConfig = field(default_factory=GcodeConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    cad: CadConfig = field(default_factory=CadConfig)
    setup: SetupConfig = field(default_factory=SetupConfig)

    # -- derived values ---------------------------------------------------
    @property
    def tool_scale(self) -> bool:
        """Whether the plan works at the tool's scale (``planner.spacing = "iso-scallop"``): its regions are judged
        at the ball's scale and its paths planned on the surface the ball can reach. The paper's spacing keeps
        the pixel-scale islands and plans on the Z-map itself, for reproducing the paper."""
        return self.planner.spacing != "paper"

    def _scaled(self, setting: float | None, tool: float, paper: float) -> float:
        """A planner setting, else its tool-scale default, else (spacing "paper") the paper's."""
        if setting is not None:
            return float(setting)
        return tool if self.tool_scale else paper

    @property
    def min_region_area_mm2(self) -> float:
        """Effective smallest region (mm^2): the setting, else pi (3R)^2 (spacing "paper": pi R^2)."""
        r = self.tool.radius_mm
        return self._scaled(self.planner.min_region_area_mm2, math.pi * (3.0 * r) ** 2, math.pi * r**2)

    @property
    def smooth_theta_mm(self) -> float:
        """Effective Gaussian sigma of the regions' inclination (mm): the setting, else R (spacing "paper": 0.5)."""
        return self._scaled(self.planner.smooth_theta_mm, self.tool.radius_mm, 0.5)

    @property
    def crease_min_flank_mm(self) -> float:
        """Effective narrowest flank of a crease (mm): the setting, else R (spacing "paper": 0, every crease)."""
        return self._scaled(self.planner.crease_min_flank_mm, self.tool.radius_mm, 0.0)

    # -- (de)serialisation --------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        """Canonical JSON (sorted keys), the form stored in every result (made once per frozen Config)."""
        return self._json

    @functools.cached_property
    def _json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @functools.cached_property
    def sha256(self) -> str:
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "config") -> Config:
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: expected a table of sections, got {type(data).__name__}")
        unknown = set(data) - set(_SECTIONS)
        if unknown:
            raise ConfigError(
                f"{source}: unknown section(s) {sorted(unknown)}; expected {sorted(_SECTIONS)}"
            )
        kwargs = {}
        for name, klass in _SECTIONS.items():
            sec = data.get(name, {})
            if not isinstance(sec, dict):
                raise ConfigError(f"{source}: [{name}] must be a table, got {sec!r}")
            known = {f.name for f in fields(klass)}
            bad = set(sec) - known
            if bad:
                raise ConfigError(f"{source}: unknown key(s) {sorted(bad)} in [{name}]; expected {sorted(known)}")
            try:
                kwargs[name] = klass(**sec)
            except TypeError as exc:
                raise ConfigError(f"{source}: [{name}] {exc}") from None
        return cls(**kwargs)

    @classmethod
    def from_json(cls, text: str) -> Config:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"config JSON: {exc}") from None
        return cls.from_dict(data, source="config JSON")

    @classmethod
    def from_toml(cls, path: str | Path) -> Config:
        """Read a TOML file; missing keys keep their defaults."""
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(f"{p}: config file not found") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{p}: not valid TOML ({exc})") from None
        try:
            return cls.from_dict(data, source=str(p))
        except ConfigError as exc:  # a value check names its key; say which file it came from
            msg = str(exc)
            raise ConfigError(msg if msg.startswith(f"{p}:") else f"{p}: {msg}") from None

    def replace(self, **overrides: Any) -> Config:
        """A copy with dotted-key overrides, e.g. ``replace(**{"tool.radius_mm": 3})``."""
        data = self.to_dict()
        for key, value in overrides.items():
            section, _, name = key.partition(".")
            if section not in _SECTIONS or not name:
                raise ConfigError(f"override {key!r}: expected 'section.key' with section in {sorted(_SECTIONS)}")
            data[section][name] = value
        return Config.from_dict(data, source="overrides")
