"""One part, end to end (SPEC 2): surface -> Z-map -> inclination -> regions -> CC curves
-> tool axes -> linking -> machine axes -> metrics, benchmarks and checks.

``plan(surface, config)`` raises on bad input; ``plan_part(bytes, ...)`` is the
batch entry point: it never raises for a bad part and returns a failed
``PartResult`` with a one-line reason instead.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import platform
import socket
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from . import runtime
from .runtime import utc_now
from .config import Config
from .curves import cc_curves, first_level, spacing_field, uncovered_px
from .distance import distance_field
from .errors import PlanningError, ProjectabilityError, TpathError
from .inclination import Differentials, differentials
from .linking import link_toolpath
from .machine import limit_violations
from .orientation import orient_curves
from .projectability import analyse
from .regions import ball_creases, partition, projected_step_px, smooth_theta
from .stepover import region_curvature, steps_for
from .scallop import close_scallop
from .result import Benchmark, ImageResult, PartResult
from .surface import Surface, load, orient_open_surface
from .toolpath import CUT, LINK, RAPID, Toolpath
from .verify import VerifyResult, scallop_interior
from .zmap import LANE_COLUMNS, ZMap, contiguous, cropped, image_shape, zmap

log = logging.getLogger(__name__)


#: what a CAD part's /mesh records of its tessellation (tpath.loading.cad)
_CAD_MESH_ATTRS = ("source_format", "tessellator", "tessellation_tolerance_mm", "tessellation_angle_deg", "n_cad_faces",
                   "n_cad_solids", "source_units")


class _Stages:
    """Wall time per pipeline stage, in s."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0


def _provenance(config: Config, *, arch: str, started: str, elapsed_s: float, stages: dict[str, float]) -> dict[str, Any]:
    """The /provenance attributes a planner fills in (the batch adds the source's)."""
    return {
        "config_json": config.to_json(),
        "config_sha256": config.sha256,
        "tpath_version": runtime.tpath_version(),
        "taichi_version": runtime.taichi_version(),
        "numpy_version": np.__version__,
        "python_version": platform.python_version(),
        "arch": arch,
        "host": socket.gethostname(),
        "command": " ".join(sys.argv),
        "started_utc": started,
        "finished_utc": utc_now(),
        "elapsed_s": float(elapsed_s),
        "stage_seconds_json": json.dumps({k: round(v, 6) for k, v in stages.items()}),
    }


def path_metrics(tp: Toolpath, config: Config) -> dict[str, Any]:
    """Lengths, travel, time and tool-axis deviation computed from a path itself."""
    from .kinematics import estimate_time

    cut = tp.move == CUT
    dev = 0.0
    if cut.any():
        c = np.clip(np.einsum("ij,ij->i", tp.normal[cut], tp.axis[cut]), -1.0, 1.0)
        dev = float(np.arccos(c).max())
    est = estimate_time(tp, config.machine, feed_mode=config.gcode.feed_mode, decimals=config.gcode.decimals) if tp.n_points else None
    lengths = tp.lengths_mm()
    return {
        "path_length_mm": lengths[CUT],
        "link_length_mm": lengths[LINK],
        "rapid_length_mm": lengths[RAPID],
        "n_points": tp.n_points,
        "est_time_s": float(est.total_s) if est else 0.0,
        "max_deviation_rad": dev,
        "b_travel_deg": float(np.abs(np.diff(tp.machine[:, 3])).sum()) if tp.n_points > 1 else 0.0,
        "c_travel_deg": float(np.abs(np.diff(tp.machine[:, 4])).sum()) if tp.n_points > 1 else 0.0,
    }


def _verify(zm: ZMap, diffs: Differentials, tp: Toolpath, config: Config,
            reference: np.ndarray | None = None,
            swept: VerifyResult | None = None) -> tuple[dict[str, float], np.ndarray | None]:
    """Ball-sweep check of a path; the interior is the mask one flat step ds away from the border; the
    scallop is measured against ``reference`` (the reachable surface) when given.

    ``swept``: a check of this same path made on a grid that ``zm`` is the first columns of (the scallop
    loop's last one, on the widened planning Z-map); with the exact sweep its machined image, cut to
    ``zm``'s width, is assessed instead of sweeping the path again (the same pixels, the same numbers).
    """
    from .verify import assess, check

    if swept is not None and config.evaluation.sweep_method == "capsules":
        v = assess(zm, np.ascontiguousarray(swept.machined[:, : zm.shape[1]]), scallop_mm=config.tool.scallop_mm,
                   step_mm=config.tool.step_mm, gradient_xy=(diffs.gx, diffs.gy), n_balls=swept.n_balls,
                   n_segments=swept.n_segments, reference=reference)
        return {"max_scallop_mm": float(v.max_scallop_mm), "max_gouge_mm": float(v.max_gouge_mm)}, v.scallop
    v = check(
        zm,
        tp,
        radius_mm=config.tool.radius_mm,
        scallop_mm=config.tool.scallop_mm,
        step_mm=config.tool.step_mm,
        spacing_px=config.evaluation.sweep_spacing_px,
        gradient_xy=(diffs.gx, diffs.gy),
        reference=reference,
        method=config.evaluation.sweep_method,
    )
    return {"max_scallop_mm": float(v.max_scallop_mm), "max_gouge_mm": float(v.max_gouge_mm)}, v.scallop


def plan(surface: Surface, config: Config | None = None, *, part_id: str | None = None) -> PartResult:
    """Plan one part: the whole of SPEC section 2 for a :class:`Surface`.

    Raises :class:`~tpath.errors.ProjectabilityError` for a non-projectable
    surface (unless ``config.planner.allow_overhang``) and other
    :class:`~tpath.errors.TpathError` for unusable input.
    """
    config = config or Config()
    arch = runtime.ensure_init()
    stages = _Stages()
    started = utc_now()
    t_start = time.perf_counter()
    label = str(surface.source) if getattr(surface, "source", None) else surface.name
    pid = part_id or surface.name
    warnings: list[str] = []

    surface = _in_mm(surface, config, label, warnings)
    if "tessellation_s" in surface.meta:  # a CAD part's B-rep tessellation (tpath.loading.cad), done by load()
        stages.seconds["tessellation"] = float(surface.meta["tessellation_s"])
    with stages("setup"):
        from .setup import choose, rotated

        setup = choose(surface, config.setup.orient, resolution=config.image.resolution_px_per_mm,
                       margin=config.image.margin_mm, allow_overhang=config.planner.allow_overhang,
                       cad_layer_mm=config.tool.scallop_mm)
        surface = rotated(surface, setup.rotation)
    with stages("zmap"):
        if not surface.watertight:
            surface = orient_open_surface(surface)
        # the region path works on whole SIMD blocks per row: the raster is widened to a multiple of
        # LANE_COLUMNS columns (tpath.zmap.zmap), and the results are cut back to the SPEC width W
        w_spec = image_shape(surface, config.image.resolution_px_per_mm, config.image.margin_mm,
                             max_pixels=config.image.max_pixels)[1]
        zm = zmap(
            surface,
            config.image.resolution_px_per_mm,
            config.image.margin_mm,
            max_pixels=config.image.max_pixels,
            columns_multiple=LANE_COLUMNS,
        )
        if not zm.mask.any():
            raise PlanningError(f"{label}: the surface covers no pixel centre at {zm.resolution:g} px/mm")
    with stages("projectability"):
        pj = analyse(surface, zm, cad_layer_mm=config.tool.scallop_mm)
        if not pj.projectable:
            if not config.planner.allow_overhang:
                raise ProjectabilityError(pj.reason(label), overhang_area_fraction=pj.overhang_area_fraction)
            warnings.append(f"not projectable (overhang area fraction {pj.overhang_area_fraction:.4f}); machining the visible top skin")
    from .holes import bridge_holes

    with stages("holes"):  # gaps in scanned data smaller than the ball are bridged from their rim
        zm, bridged = bridge_holes(zm, radius_mm=config.tool.radius_mm)
    b = surface.bounds_mm
    mesh_info = {
        "n_faces": int(surface.n_faces),
        "n_vertices": int(surface.n_vertices),
        "watertight": bool(surface.watertight),
        "bounds_mm": np.asarray(b, dtype=np.float64),
        "projectable": bool(pj.projectable),
        "overhang_area_fraction": float(pj.overhang_area_fraction),
        **setup.mesh_attrs(),
        **{k: surface.meta[k] for k in _CAD_MESH_ATTRS if k in surface.meta},
        "bridged_area_mm2": float(bridged.area_mm2),
        "n_holes_bridged": int(bridged.n_bridged),
        "n_holes_kept": int(bridged.n_kept),
    }
    with stages("inclination"):  # the creases come from the same pass over the neighbourhoods
        zm_spec = cropped(zm, w_spec)  # views
        diffs = differentials(zm.z, zm.mask, resolution=zm.resolution, crease_angle_rad=config.planner.crease_angle_rad)
    with stages("reach"):  # the surface the ball can reach: every path is planned on it and measured against it
        from .reach import planning_surface, reachable_zmap

        rc = reachable_zmap(zm, (diffs.gx, diffs.gy), radius_mm=config.tool.radius_mm)
        zp = planning_surface(zm, rc) if config.tool_scale else zm  # the paper's spacing plans on z itself
    if zp is not zm:  # material out of the ball's reach: the differentials of the surface the ball rides on
        with stages("inclination"):
            diffs = differentials(zp.z, zp.mask, resolution=zp.resolution, crease_angle_rad=config.planner.crease_angle_rad)
    with stages("regions"):
        # the creases and the inclination the ball sees (tool-scale defaults; pixel scale for the paper's spacing)
        diffs.crease = crease = ball_creases(diffs.crease, zm.mask, min_flank_px=config.crease_min_flank_mm * zm.resolution)
        theta_w = smooth_theta(
            diffs.theta, zm.mask, sigma_px=config.smooth_theta_mm * zm.resolution, barrier=crease,
            image_width=zm_spec.shape[1],
        )
        labels, regions = partition(
            theta_w,
            zm.mask,
            epsilon=config.planner.epsilon_rad,
            resolution=zm.resolution,
            min_region_area_mm2=config.min_region_area_mm2,
            step_mm=config.tool.step_mm,
            crease=crease,
            nan_outside=True,  # smooth_theta's image
        )
        if config.tool.step_formula == "curvature" and len(regions):
            reach = config.tool.radius_mm * zm.resolution  # (a pixel more for the float32 distances' rounding)
            near_crease = (distance_field(crease, within=reach + 1.0) <= reach) if crease.any() else crease
            kmax = region_curvature(labels, diffs.gx, diffs.gy, zm.mask, len(regions), resolution=zm.resolution,
                                    scale_mm=config.tool.radius_mm, exclude=near_crease)
            steps = steps_for(kmax, radius_mm=config.tool.radius_mm, scallop_mm=config.tool.scallop_mm)
            regions["step_mm"] = steps
            regions["step_px"] = projected_step_px(steps, regions["theta_max_rad"], zm.resolution)
    with stages("distance"):
        field, regions["step_px"] = spacing_field(zp, diffs, labels, regions["step_px"], spacing=config.planner.spacing,
                                                  radius_mm=config.tool.radius_mm, scallop_mm=config.tool.scallop_mm)
    with stages("contours"):
        loop_on = config.planner.spacing == "iso-scallop" and config.planner.scallop_rounds > 0
        curves = cc_curves(
            zp,
            diffs,
            labels,
            regions["step_px"],
            chordal_tolerance_mm=config.planner.chordal_tolerance_mm,
            field=field,
            first_level=first_level(config.planner.spacing),
            smooth=config.planner.spacing == "iso-scallop",
            # the closed loop measures the scallop the coverage rule stands for, except in the band along the
            # surface's edge that its check leaves out: coverage contours there only
            coverage_where=~scallop_interior(zp, config.tool.step_mm) if loop_on else None,
        )
        if len(regions):
            regions["n_curves"] = np.bincount(curves.region, minlength=len(regions))[: len(regions)]
    with stages("orientation"):
        beta_pt = np.repeat(regions["beta_rad"][curves.region], curves.count)
        gamma = orient_curves(
            curves.normal, beta_pt, curves.start, curves.count, curves.closed, pole_tolerance=config.planner.pole_tolerance
        )
    with stages("linking"):
        tp = link_toolpath(curves, gamma, regions["beta_rad"], regions["step_px"], zp, diffs, labels, config)
    with stages("scallop"):
        loop = close_scallop(curves, tp, field, regions, zp, diffs, labels, config)
        curves, tp = loop.curves, loop.toolpath
        if loop.supplementary_curves:
            regions["n_curves"] = np.bincount(curves.region, minlength=len(regions))[: len(regions)]
        if loop_on:
            curves.uncovered_px = uncovered_px(curves, labels, field, regions["step_px"])
        if loop.max_scallop_mm > config.tool.scallop_mm:
            warnings.append(f"a scallop of {loop.max_scallop_mm:.3f} mm above h = {config.tool.scallop_mm:g} mm remains "
                            f"after {loop.rounds} rounds of supplementary curves")
    if not np.any(tp.move == CUT):
        b = surface.bounds_mm
        raise PlanningError(
            f"{label}: no cutter-contact curve fits: the surface is {b[1, 0] - b[0, 0]:.3g} x {b[1, 1] - b[0, 1]:.3g} mm, "
            f"its regions are narrower than the {config.tool.step_mm:.3g} mm step of the R {config.tool.radius_mm:g} mm "
            f"ball (coordinates are read as mm: is the file in metres or inches?)"
        )
    extent = float(np.max(b[1, :2] - b[0, :2]))
    if extent < 4.0 * config.tool.radius_mm:
        warnings.append(
            f"the surface is only {extent:.3g} mm across, under 4 tool radii (coordinates are read as mm)"
        )
    with stages("metrics"):
        metrics = path_metrics(tp, config)
        metrics.update(
            n_gouge_lifted=tp.n_lifted,
            n_chord_points=tp.n_refined,
            n_regions=int(len(regions)),
            n_curves=int(curves.n_curves),
            uncovered_area_mm2=float(curves.uncovered_px) / zm.resolution**2,
            max_scallop_mm=math.nan,
            max_gouge_mm=math.nan,
            spacing=config.planner.spacing,
            scallop_rounds=int(loop.rounds),
            supplementary_curves=int(loop.supplementary_curves),
        )
        warnings.extend(limit_violations(tp.machine, config.machine))
    benchmarks: dict[str, Benchmark] = {}
    scallop = None
    residual = None
    reach_surface = None
    if (config.evaluation.verify and tp.n_points) or config.evaluation.benchmarks:
        # the checks and the iso-planar benchmarks run on the SPEC-sized image
        zm_spec = contiguous(zm_spec)
        zp_spec = zm_spec if zp is zm else contiguous(cropped(zp, w_spec))
        diffs_spec = diffs if zm is zm_spec else Differentials(
            *(np.ascontiguousarray(a[:, :w_spec]) for a in (diffs.gx, diffs.gy, diffs.theta, diffs.mean_curvature)),
            crease=None if diffs.crease is None else np.ascontiguousarray(diffs.crease[:, :w_spec]))
    if config.evaluation.verify and tp.n_points:
        # the region path and both benchmarks are measured against the reachable surface
        reach_surface, residual = (np.ascontiguousarray(a[:, :w_spec]) for a in (rc.surface, rc.residual))
        metrics.update(residual_area_mm2=rc.residual_area_mm2, max_residual_mm=rc.max_residual_mm)
        with stages("verify"):
            vm, scallop = _verify(zm_spec, diffs_spec, tp, config, reach_surface, swept=loop.check)
            metrics.update(vm)
    if config.evaluation.benchmarks:
        from .isoplanar import isoplanar

        for direction in ("x", "y"):
            with stages(f"isoplanar_{direction}"):
                btp = isoplanar(zp_spec, diffs_spec, config, direction=direction)
                bm = path_metrics(btp, config)
                bm["n_curves"] = int(len(np.unique(btp.curve_id[btp.curve_id >= 0])))
                bm["n_regions"] = 1
                bm["uncovered_area_mm2"] = math.nan
                bm["max_scallop_mm"] = math.nan
                bm["max_gouge_mm"] = math.nan
                if config.evaluation.verify and btp.n_points:
                    bm.update(_verify(zm_spec, diffs_spec, btp, config, reach_surface)[0])
                benchmarks[f"isoplanar_{direction}"] = Benchmark(btp, bm)
    _check_gouge(label, tp, metrics, config)
    for w in warnings:
        log.warning("%s: %s", label, w)
    elapsed = time.perf_counter() - t_start
    provenance = _provenance(config, arch=arch, started=started, elapsed_s=elapsed, stages=stages.seconds)
    image = ImageResult(
        zmap=zm_spec.z,
        mask=zm_spec.mask,
        inclination=diffs.theta[:, :w_spec],
        mean_curvature=diffs.mean_curvature[:, :w_spec],
        labels=labels[:, :w_spec],
        resolution_px_per_mm=zm.resolution,
        margin_mm=zm.margin_mm,
        origin_mm=zm.origin_mm,
    )
    return PartResult(
        part_id=pid,
        status="ok",
        provenance=provenance,
        mesh_info=mesh_info,
        image=image,
        regions=regions,
        toolpath=tp,
        metrics=metrics,
        benchmarks=benchmarks,
        scallop=scallop,
        residual=residual,
        warnings=warnings,
    )


#: mm per unit, for the units a file may state (``Surface.meta["units"]``)
UNIT_MM = {"mm": 1.0, "millimeter": 1.0, "millimetre": 1.0, "cm": 10.0, "m": 1000.0, "meter": 1000.0,
           "metre": 1000.0, "in": 25.4, "inch": 25.4, "inches": 25.4, "ft": 304.8, "um": 0.001}


def _in_mm(surface: Surface, config: Config, label: str, warnings: list[str]) -> Surface:
    """The surface in mm: scaled by ``[image] units_scale`` when given, else by the unit its file states;
    a surface under two tool radii across is failed with a units hint (PlanningError)."""
    scale = config.image.units_scale
    stated = str((getattr(surface, "meta", None) or {}).get("units", "") or "").strip().lower()
    if scale is None and stated:
        if stated not in UNIT_MM:
            raise PlanningError(f"{label}: the file states its unit as {stated!r}, which tpath does not know; "
                                f"set [image] units_scale (mm per file unit)")
        scale = UNIT_MM[stated]
    if scale is not None and scale != 1.0:
        scaled = Surface.from_arrays(surface.vertices * float(scale), surface.faces, name=surface.name,
                                     source=surface.source, kind=surface.kind)
        scaled.meta.update(getattr(surface, "meta", None) or {}, units_scale=float(scale))
        warnings.append(f"coordinates scaled by {float(scale):g} to mm" + (f" (the file states {stated!r})" if stated else ""))
        surface = scaled
    b = surface.bounds_mm
    extent = float(np.max(b[1, :2] - b[0, :2]))
    R = config.tool.radius_mm
    if extent < 2.0 * R:
        raise PlanningError(
            f"{label}: the surface is only {extent:.3g} mm across, under 2 radii of the R {R:g} mm ball: coordinates "
            f"are read as mm; is the file in metres or inches? Set [image] units_scale (mm per file unit, e.g. 1000 "
            f"or 25.4)"
        )
    return surface


def _check_gouge(label: str, tp: Toolpath, metrics: dict[str, Any], config: Config) -> None:
    """Fail the part when its path gouges deeper than ``planner.gouge_tolerance_mm``: the ball sweep's figure
    when the path was verified, else the chord refinement's (``tpath.chords``)."""
    tol = config.planner.gouge_tolerance_mm
    g = metrics.get("max_gouge_mm", math.nan)
    g = float(tp.chord_gouge_mm) if not g == g else float(g)
    if g > tol:
        raise PlanningError(
            f"{label}: the tool path gouges the surface by {g:.4f} mm, more than planner.gouge_tolerance_mm "
            f"{tol:g} mm (chord refinement left {tp.chord_gouge_mm:.4f} mm after {tp.n_refined} inserted points)"
        )


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def failed_result(part_id: str, error: str, *, config: Config, started: str, t0: float) -> PartResult:
    """A failed part with its one-line reason and the provenance it has."""
    return PartResult(
        part_id=part_id,
        status="failed",
        error=error.splitlines()[0] if error else "failed",
        provenance=_provenance(
            config, arch=runtime.arch() or "", started=started, elapsed_s=time.perf_counter() - t0, stages={}
        ),
    )


def plan_part(
    source_bytes: bytes,
    *,
    suffix: str,
    name: str,
    config: Config,
    source_path: str,
    sidecar_bytes: bytes | None = None,
    part_id: str | None = None,
) -> PartResult:
    """Plan one part from its file's bytes; never raises for a bad part.

    The bytes are written to a private temporary folder under their own
    name (and the height-map sidecar ``<name>.json`` beside them), loaded and
    planned. A failure of any kind becomes a failed result whose ``error``
    is one line naming ``source_path`` and the reason.
    """
    started = utc_now()
    t0 = time.perf_counter()
    pid = part_id or name
    provenance_src = {
        "source_path": source_path,
        "source_sha256": sha256_bytes(source_bytes),
        "source_bytes": int(len(source_bytes)),
    }
    try:
        with tempfile.TemporaryDirectory(prefix="tpath-part-") as tmp:
            stem = Path(source_path).stem or "part"
            p = Path(tmp) / f"{stem}{suffix}"
            p.write_bytes(source_bytes)
            if sidecar_bytes is not None:
                (Path(tmp) / f"{stem}.json").write_bytes(sidecar_bytes)
            surface = load(p, name=stem, tessellation_tolerance_mm=config.cad.tessellation_tolerance_mm,
                           tessellation_angle_deg=config.cad.tessellation_angle_deg)
            surface.source = Path(source_path)
            result = plan(surface, config, part_id=pid)
    except TpathError as exc:
        msg = str(exc).replace(str(p), source_path) if "p" in locals() else str(exc)
        result = failed_result(pid, msg, config=config, started=started, t0=t0)
    except MemoryError:
        result = failed_result(pid, f"{source_path}: out of memory", config=config, started=started, t0=t0)
    except Exception as exc:  # a bug must not stop a batch: record it with its type
        log.exception("%s: unexpected error", source_path)
        result = failed_result(pid, f"{source_path}: internal error {type(exc).__name__}: {exc}", config=config, started=started, t0=t0)
    result.provenance.update(provenance_src)
    return result


def plan_file(path: str | Path, config: Config | None = None, *, root: str | Path | None = None) -> PartResult:
    """Plan a file on disk (via :func:`plan_part`, so errors become a failed result)."""
    config = config or Config()
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        return failed_result(p.stem, f"{p}: cannot read ({exc.strerror or exc})", config=config, started=utc_now(), t0=time.perf_counter())
    sidecar = p.with_suffix(".json")
    side = sidecar.read_bytes() if sidecar.is_file() and p.suffix.lower() in (".npy", ".png", ".tif", ".tiff") else None
    rel = p.resolve().relative_to(Path(root).resolve()).as_posix() if root is not None else p.as_posix()
    return plan_part(data, suffix=p.suffix.lower(), name=p.stem, config=config, source_path=rel, sidecar_bytes=side)
