"""PartResult: everything planned for one part, as the part file stores it (SPEC 6)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .regions import REGION_DTYPE
from .toolpath import Toolpath

SCHEMA_VERSION = 1

#: /metrics attributes, in the order `tpath inspect` prints them
METRIC_NAMES = (
    "path_length_mm",
    "link_length_mm",
    "rapid_length_mm",
    "n_regions",
    "n_curves",
    "n_points",
    "est_time_s",
    "max_deviation_rad",
    "uncovered_area_mm2",
    "max_scallop_mm",
    "max_gouge_mm",
    "b_travel_deg",
    "c_travel_deg",
)


@dataclass
class ImageResult:
    """The /image group: (H, W) images and their geometry."""

    zmap: np.ndarray  # float32 mm, NaN outside
    mask: np.ndarray  # bool
    inclination: np.ndarray  # float32 rad, NaN outside
    mean_curvature: np.ndarray  # float32 1/mm, NaN outside
    labels: np.ndarray  # int32 region id, -1 outside
    resolution_px_per_mm: float
    margin_mm: float
    origin_mm: tuple[float, float]


@dataclass
class Benchmark:
    """One iso-planar benchmark path with its metrics."""

    toolpath: Toolpath
    metrics: dict[str, Any] = field(default_factory=dict)


@dataclass
class PartResult:
    part_id: str
    status: str = "ok"  # "ok" | "failed"
    error: str = ""
    provenance: dict[str, Any] = field(default_factory=dict)
    mesh_info: dict[str, Any] = field(default_factory=dict)
    image: ImageResult | None = None
    regions: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=REGION_DTYPE))
    toolpath: Toolpath | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    benchmarks: dict[str, Benchmark] = field(default_factory=dict)
    #: /verify: scallop map (float32 mm, NaN where not evaluated) and notes
    scallop: np.ndarray | None = None
    #: /verify/residual: material out of the ball's reach (float32 mm, NaN off the mask; ``tpath.reach``)
    residual: np.ndarray | None = None
    #: problems that do not fail the part (axis-limit violations...)
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status == "ok"
