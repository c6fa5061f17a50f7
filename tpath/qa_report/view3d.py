"""The part page's interactive 3D view: the tool path's CC curves (coloured by region or by
the B angle), its links, and the Z-map as a light surface, as plotly traces.

The traces are written as a small script (``view3d.js``, ``window.TPATH_VIEW3D = {...}``)
beside the page and drawn by the plotly bundle the report folder holds once
(``assets/plotly.min.js``): both load from ``file://`` by ``<script src>``, so the view
works offline, and a page costs nothing for the 3D view until it is opened.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .figures import REGION_COLOURS

#: most path points drawn (the path is subsampled evenly along its points beyond this)
MAX_POINTS = 6000
#: most Z-map samples a side in the surface trace
MAX_SURFACE = 72


def _keep_index(n: int, limit: int) -> np.ndarray:
    if n <= limit:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, limit).round().astype(np.int64))


def _with_breaks(idx: np.ndarray, brk: np.ndarray, *cols: np.ndarray) -> list[list]:
    """Columns at ``idx`` with ``None`` inserted before positions ``brk`` (plotly line gaps), rounded."""
    out = []
    for c in cols:
        v = np.round(c[idx].astype(np.float64), 2).tolist()
        for b in brk[::-1]:
            v.insert(int(b), None)
        out.append(v)
    return out


def path_traces(cc: np.ndarray, move: np.ndarray, curve_id: np.ndarray, region_id: np.ndarray,
                b_deg: np.ndarray) -> list[dict]:
    """Plotly traces of a path: cuts by region (visible), cuts by B (hidden), links.

    The B trace carries ``"xyz_from": -1`` instead of its own x, y, z: the page takes them
    from the trace before it (the same points), which halves ``view3d.js``.

    cc (N, 3) mm, move (N,) 0 cut / 1 link / 2 rapid, curve_id and region_id (N,) int,
    b_deg (N,) deg. Cut points are subsampled to at most MAX_POINTS; a line breaks where
    the kept points skip a non-cut move or change curve.
    """
    traces: list[dict] = []
    cut = np.flatnonzero(move == 0)
    if cut.size:
        keep = cut[_keep_index(cut.size, MAX_POINTS)]
        noncut = np.concatenate([[0], np.cumsum(move != 0)])  # noncut[i + 1]: non-cut moves in 0..i
        gap = (noncut[keep[1:] + 1] - noncut[keep[:-1] + 1] > 0) | (curve_id[keep[1:]] != curve_id[keep[:-1]])
        brk = np.flatnonzero(gap) + 1
        x, y, z, reg, b = _with_breaks(keep, brk, cc[:, 0], cc[:, 1], cc[:, 2], region_id.astype(np.float64), b_deg)
        # a stepped colour scale: colour value r % k shows REGION_COLOURS[r % k], as the 2D pictures
        k = len(REGION_COLOURS)
        rc = [None if v is None else float(int(v) % k) for v in reg]
        steps = []
        for i, c in enumerate(REGION_COLOURS):
            steps += [[i / k, c], [(i + 1) / k, c]]
        traces.append({
            "type": "scatter3d", "mode": "lines", "name": "cutting, by region", "x": x, "y": y, "z": z,
            "line": {"width": 3, "color": rc, "colorscale": steps, "cmin": -0.5, "cmax": k - 0.5},
            "hovertemplate": "x %{x} mm<br>y %{y} mm<br>z %{z} mm<extra>cut</extra>",
        })
        traces.append({  # x, y, z are the previous trace's: the page copies them ("xyz_from": -1)
            "type": "scatter3d", "mode": "lines", "name": "cutting, by B angle", "xyz_from": -1,
            "visible": False,
            "line": {"width": 3, "color": b, "colorscale": "Viridis",
                     "colorbar": {"title": {"text": "B, deg"}, "thickness": 14, "len": 0.6}},
            "hovertemplate": "x %{x} mm<br>y %{y} mm<br>z %{z} mm<br>B %{line.color:.1f} deg<extra>cut</extra>",
        })
    j = np.flatnonzero(move != 0)
    j = j[j > 0]
    if j.size:
        j = j[_keep_index(j.size, MAX_POINTS // 2)]
        seg = np.stack([cc[j - 1], cc[j], np.full((j.size, 3), np.nan)], axis=1).reshape(-1, 3)
        vals = [[None if not np.isfinite(v) else round(float(v), 2) for v in seg[:, a]] for a in range(3)]
        traces.append({
            "type": "scatter3d", "mode": "lines", "name": "links and rapids", "x": vals[0], "y": vals[1], "z": vals[2],
            "line": {"width": 1, "color": "#e0a800"}, "opacity": 0.45, "hoverinfo": "skip",
        })
    return traces


def surface_trace(zmap: np.ndarray, mask: np.ndarray, origin_mm, resolution: float) -> dict | None:
    """The Z-map (mm) as a grey plotly surface, subsampled to at most MAX_SURFACE samples a side."""
    if not mask.any():
        return None
    h, w = zmap.shape
    k = max(1, int(np.ceil(max(h, w) / MAX_SURFACE)))
    z = np.where(mask[::k, ::k], zmap[::k, ::k], np.nan).astype(np.float64)
    x = origin_mm[0] + (np.arange(0, w, k) + 0.5) / resolution
    y = origin_mm[1] + (np.arange(0, h, k) + 0.5) / resolution
    zl = [[None if not np.isfinite(v) else round(float(v), 2) for v in row] for row in z]
    return {
        "type": "surface", "name": "Z-map", "x": np.round(x, 2).tolist(), "y": np.round(y, 2).tolist(), "z": zl,
        "colorscale": [[0, "#cfd8dc"], [1, "#eceff1"]], "showscale": False, "opacity": 0.55, "hoverinfo": "skip",
        "lighting": {"ambient": 0.8, "diffuse": 0.5},
    }


def write_view(path: Path, traces: list[dict]) -> Path:
    """Write ``window.TPATH_VIEW3D = {"traces": [...]}`` (JSON, no NaN) to ``path``."""
    text = json.dumps({"traces": traces}, separators=(",", ":"), allow_nan=False)
    path.write_text(f"window.TPATH_VIEW3D = {text};\n", encoding="utf-8")
    return path
