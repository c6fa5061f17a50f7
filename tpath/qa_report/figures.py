"""The part page's pictures, drawn with matplotlib's Agg backend (no display, no pyplot state).

Every function takes plain arrays (mm, rad, deg, s) and writes one PNG; maps are drawn
in millimetres with the image's origin at the lower left, as the Z-map stores it (row
0 at ``origin_mm[1]``). Large images are subsampled to at most :data:`MAX_MAP_PX` pixels
a side and long paths are drawn from their per-pixel envelope, so a picture costs about
the same for a 100-pixel and a 4096-pixel part.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LightSource, ListedColormap
from matplotlib.figure import Figure

from .palette import PATH_COLOURS, PATH_LABELS, REGION_COLOURS

#: largest side (pixels) of a map drawn into a picture; bigger images are subsampled
MAX_MAP_PX = 700
#: picture width (inches) at :data:`DPI`
WIDTH_IN = 6.4
DPI = 100
THUMB_PX = 112

_INK = "#263238"
_GRID = "#dde3e8"


def _style(ax) -> None:
    ax.tick_params(colors=_INK, labelsize=8, length=3)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    for side in ("left", "bottom"):
        ax.spines[side].set_color("#90a4ae")
    ax.title.set_color(_INK)
    ax.xaxis.label.set_color(_INK)
    ax.yaxis.label.set_color(_INK)


def _save(fig: Figure, path: Path, *, tight: bool = True, palette: bool = True) -> Path:
    """Render ``fig`` to a PNG at ``path``: RGB, or with ``palette`` 256 colours (a third of the
    bytes; used for pictures of flat colours and lines, not for smooth shading, which would band)."""
    import io

    from PIL import Image

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=fig.dpi, bbox_inches="tight" if tight else None,
                pad_inches=0.06 if tight else 0.0, facecolor="white", pil_kwargs={"compress_level": 0})
    buf.seek(0)
    im = Image.open(buf).convert("RGB")
    if palette:
        im = im.quantize(256)
    im.save(path, format="PNG", compress_level=6)
    return path


def map_stride(shape: tuple[int, int]) -> int:
    """Subsampling step so that the larger side of an (H, W) image is at most MAX_MAP_PX."""
    return max(1, int(np.ceil(max(shape) / MAX_MAP_PX)))


def extent_mm(shape: tuple[int, int], origin_mm: tuple[float, float], resolution: float) -> tuple[float, ...]:
    """imshow extent (left, right, bottom, top) in mm of an (H, W) image at ``resolution`` px/mm."""
    h, w = shape
    x0, y0 = origin_mm
    return (x0, x0 + w / resolution, y0, y0 + h / resolution)


def _map_figure(shape: tuple[int, int], *, colourbar: bool) -> tuple[Figure, object]:
    h, w = shape
    aspect = h / max(w, 1)
    width = WIDTH_IN * (0.82 if colourbar else 0.7)
    fig = Figure(figsize=(WIDTH_IN, min(max(width * aspect, 2.6), 7.5)), dpi=DPI)
    ax = fig.add_subplot(1, 1, 1)
    _style(ax)
    ax.set_xlabel("x, mm", fontsize=8)
    ax.set_ylabel("y, mm", fontsize=8)
    return fig, ax


def _sub(img: np.ndarray, k: int) -> np.ndarray:
    return img[::k, ::k]


def hillshade(path: Path, zmap: np.ndarray, mask: np.ndarray, origin_mm, resolution: float) -> Path:
    """Shaded relief of the Z-map (mm, NaN outside the mask), tinted by height, with a height colourbar."""
    k = map_stride(zmap.shape)
    z = _sub(zmap, k).astype(np.float64)
    m = _sub(mask, k) & np.isfinite(z)
    fig, ax = _map_figure(z.shape, colourbar=True)
    ext = extent_mm(zmap.shape, origin_mm, resolution)
    if m.any():
        lo, hi = float(z[m].min()), float(z[m].max())
        filled = np.where(m, z, lo)
        import matplotlib
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        cmap = matplotlib.colormaps["gist_earth"]
        span = max(hi - lo, 1e-9)
        norm = Normalize(lo - 0.3 * span, hi + 0.1 * span)
        # height tint times the light's intensity (sun at the upper left, 45 deg up, relief x2)
        light = LightSource(azdeg=315, altdeg=45).hillshade(filled, vert_exag=2.0, dx=k / resolution, dy=k / resolution)
        rgb = cmap(norm(filled))[..., :3] * (0.55 + 0.45 * light[..., None])
        rgb[~m] = 1.0
        ax.imshow(np.clip(rgb, 0.0, 1.0), origin="lower", extent=ext, interpolation="bilinear")
        sm = ScalarMappable(norm=norm, cmap=cmap)
        cb = fig.colorbar(sm, ax=ax, fraction=0.046, pad=0.03)
        cb.set_label("z, mm", fontsize=8)
        cb.ax.tick_params(labelsize=7)
        cb.ax.set_ylim(lo, hi)
    ax.set_title("Z-map, shaded relief", fontsize=10, loc="left")
    return _save(fig, path, palette=False)


def inclination(path: Path, theta_rad: np.ndarray, mask: np.ndarray, origin_mm, resolution: float) -> Path:
    """The inclination image (angle of the normal to +Z, shown in degrees)."""
    k = map_stride(theta_rad.shape)
    t = np.degrees(_sub(theta_rad, k).astype(np.float64))
    t = np.where(_sub(mask, k), t, np.nan)
    fig, ax = _map_figure(t.shape, colourbar=True)
    import matplotlib

    cmap = matplotlib.colormaps["cividis"].with_extremes(bad="white")
    im = ax.imshow(np.ma.masked_invalid(t), origin="lower", extent=extent_mm(theta_rad.shape, origin_mm, resolution),
                   cmap=cmap, interpolation="nearest")
    cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
    cb.set_label("inclination, deg", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    ax.set_title("Inclination image", fontsize=10, loc="left")
    return _save(fig, path, palette=False)


def _region_rgb(labels: np.ndarray) -> np.ndarray:
    cols = np.array([[int(c[i:i + 2], 16) / 255 for i in (1, 3, 5)] for c in REGION_COLOURS])
    rgb = np.ones(labels.shape + (3,))
    inside = labels >= 0
    rgb[inside] = cols[labels[inside] % len(cols)]
    return rgb


def _path_lines(cc: np.ndarray, move: np.ndarray, curve_id: np.ndarray) -> tuple[tuple, tuple]:
    """(cut x, y), (link x, y) polylines of a path: cuts split where the curve changes,
    links and rapids as the segments into each non-cut point."""
    cut = move == 0
    cx, cy = np.zeros(0), np.zeros(0)
    if cut.any():
        idx = np.flatnonzero(cut)
        brk = np.flatnonzero((np.diff(idx) > 1) | (np.diff(curve_id[idx]) != 0)) + 1
        cx = np.insert(cc[idx, 0], brk, np.nan)
        cy = np.insert(cc[idx, 1], brk, np.nan)
    j = np.flatnonzero(~cut)
    j = j[j > 0]
    if j.size:
        seg = np.stack([cc[j - 1, :2], cc[j, :2], np.full((j.size, 2), np.nan)], axis=1).reshape(-1, 2)
        lx, ly = seg[:, 0], seg[:, 1]
    else:
        lx, ly = np.zeros(0), np.zeros(0)
    return (cx, cy), (lx, ly)


def regions(path: Path, labels: np.ndarray, origin_mm, resolution: float, cc: np.ndarray, move: np.ndarray,
            curve_id: np.ndarray, region_table: np.ndarray | None = None, *, thumb: Path | None = None) -> Path:
    """The regions (one colour each) with their CC curves (white: cutting, yellow: links), as the
    README's figure; with ``thumb`` also a THUMB_PX-pixel picture without axes."""
    k = map_stride(labels.shape)
    lab = _sub(labels, k)
    rgb = _region_rgb(lab)
    ext = extent_mm(labels.shape, origin_mm, resolution)
    (cx, cy), (lx, ly) = _path_lines(cc, move, curve_id)
    fig, ax = _map_figure(lab.shape, colourbar=False)
    ax.imshow(rgb, origin="lower", extent=ext, interpolation="nearest")
    ax.plot(cx, cy, color="white", lw=0.45, alpha=0.95, solid_joinstyle="round")
    ax.plot(lx, ly, color="#ffd400", lw=0.5, alpha=0.85)
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    if region_table is not None and len(region_table):
        from matplotlib.patches import Patch

        handles = [Patch(facecolor=REGION_COLOURS[int(r["region_id"]) % len(REGION_COLOURS)],
                         label=f"region {int(r['region_id'])}: B {np.degrees(r['beta_rad']):.1f}°")
                   for r in region_table[:14]]
        if len(region_table) > 14:
            handles.append(Patch(facecolor="white", edgecolor="white", label=f"... {len(region_table) - 14} more"))
        ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False,
                  title="regions", title_fontsize=8)
    ax.set_title("Regions and CC curves (white: cutting, yellow: links)", fontsize=10, loc="left")
    _save(fig, path)
    if thumb is not None:
        h, w = lab.shape
        s = THUMB_PX / DPI
        tf = Figure(figsize=(s, s), dpi=DPI)
        tax = tf.add_axes((0, 0, 1, 1))
        tax.set_axis_off()
        tax.imshow(rgb, origin="lower", extent=ext, interpolation="nearest")
        tax.plot(cx, cy, color="white", lw=0.25, alpha=0.9)
        tax.set_xlim(ext[0], ext[1])
        tax.set_ylim(ext[2], ext[3])
        tax.set_aspect("equal")
        _save(tf, thumb, tight=False)
    return path


def scallop(path: Path, scallop_mm: np.ndarray, mask: np.ndarray, origin_mm, resolution: float, h_mm: float) -> Path:
    """The ball-sweep scallop map: 0..h graded, above h in red; h marked on the colourbar."""
    import matplotlib

    k = map_stride(scallop_mm.shape)
    s = _sub(scallop_mm, k).astype(np.float64)
    s = np.where(_sub(mask, k), s, np.nan)
    fig, ax = _map_figure(s.shape, colourbar=True)
    cmap = matplotlib.colormaps["Blues"].with_extremes(over="#d62728", bad="#f1f3f5")
    finite = np.isfinite(s)
    hmax = h_mm if np.isfinite(h_mm) and h_mm > 0 else (float(np.nanmax(s)) if finite.any() else 1.0)
    im = ax.imshow(np.ma.masked_invalid(s), origin="lower", extent=extent_mm(scallop_mm.shape, origin_mm, resolution),
                   cmap=cmap, vmin=0.0, vmax=hmax, interpolation="nearest")
    cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03, extend="max")
    cb.set_label(f"scallop height, mm (red: above h = {h_mm:g} mm)" if np.isfinite(h_mm) else "scallop height, mm",
                 fontsize=8)
    cb.ax.tick_params(labelsize=7)
    if np.isfinite(h_mm):
        ticks = [t for t in cb.get_ticks() if t < 0.95 * h_mm] + [h_mm]
        cb.set_ticks(ticks)
        cb.set_ticklabels([f"{t:g}" for t in ticks[:-1]] + [f"h = {h_mm:g}"])
    n_eval = int(finite.sum())
    over = int((s[finite] > h_mm).sum()) if n_eval and np.isfinite(h_mm) else 0
    smax = float(np.nanmax(scallop_mm)) if np.isfinite(scallop_mm).any() else float("nan")
    # /verify/scallop is the vertical gap over the whole mask, the outer band along the edge included;
    # the part's max_scallop_mm is the interior's, along the normal, so the two maxima differ.
    ax.set_title(f"Ball-sweep scallop, vertical gap incl. edge band: max {smax:.3f} mm, "
                 f"{100 * over / max(n_eval, 1):.2f} % of pixels above h (red)", fontsize=10, loc="left")
    return _save(fig, path)


def _envelope(t: np.ndarray, y: np.ndarray, bins: int = 1500) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced to the min and max of y per time bin (what a pixel column shows), in time order."""
    n = t.shape[0]
    if n <= 2 * bins:
        return t, y
    edges = np.linspace(0, n, bins + 1).astype(np.int64)[:-1]
    lo = np.minimum.reduceat(y, edges)
    hi = np.maximum.reduceat(y, edges)
    tm = t[edges]
    return np.repeat(tm, 2), np.stack([lo, hi], axis=1).reshape(-1)


def axes_over_time(path: Path, series: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]) -> Path:
    """B and C (deg) against machining time (s), one panel per path, as the paper's axis plots.

    ``series``: (path name, cumulative time (N,) s, B (N,) deg, C (N,) deg) per path.
    The time axis is shared, so the panels' lengths compare the machining times.
    """
    n = max(len(series), 1)
    fig = Figure(figsize=(WIDTH_IN * 1.55, 1.9 * n + 0.5), dpi=DPI)
    axs = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    tmax = max((float(t[-1]) for _, t, _, _ in series if t.size), default=1.0)
    for ax, (name, t, b, c) in zip(axs, series):
        _style(ax)
        ax.grid(True, color=_GRID, lw=0.6)
        tb, bb = _envelope(t, b)
        tc, cc = _envelope(t, c)
        ax.plot(tb, bb, color="#1f5fa8", lw=0.9, label="B")
        ax.set_ylabel("B, deg", fontsize=8, color="#1f5fa8")
        ax2 = ax.twinx()
        _style(ax2)
        ax2.spines["right"].set_visible(True)
        ax2.spines["right"].set_color("#90a4ae")
        ax2.plot(tc, cc, color="#d9822b", lw=0.7, alpha=0.9, label="C")
        ax2.set_ylabel("C, deg", fontsize=8, color="#d9822b")
        total = float(t[-1]) if t.size else 0.0
        ax.set_title(f"{PATH_LABELS.get(name, name)}: {total:.1f} s", fontsize=9, loc="left")
        ax.set_xlim(0, tmax * 1.01)
    axs[-1].set_xlabel("machining time, s", fontsize=8)
    fig.suptitle("B and C against machining time (blue B, orange C)", fontsize=10, x=0.01, ha="left", color=_INK)
    fig.tight_layout()
    return _save(fig, path)


def length_time_bars(path: Path, rows: list[dict]) -> Path:
    """Length (mm) and time (s) of each path, cut / link / rapid stacked, as the paper's Fig. 27.

    ``rows``: per path, ``name``, ``cut_mm``, ``link_mm``, ``rapid_mm``, ``cut_s``, ``link_s``, ``rapid_s``.
    """
    fig = Figure(figsize=(WIDTH_IN * 1.55, 3.0), dpi=DPI)
    axs = fig.subplots(1, 2)
    names = [PATH_LABELS.get(r["name"], r["name"]) for r in rows]
    y = np.arange(len(rows))[::-1]
    shades = {"cut": 1.0, "link": 0.55, "rapid": 0.3}
    for ax, unit, title in ((axs[0], "mm", "Path length"), (axs[1], "s", "Machining time")):
        _style(ax)
        ax.grid(True, axis="x", color=_GRID, lw=0.6)
        ax.set_axisbelow(True)
        left = np.zeros(len(rows))
        for kind in ("cut", "link", "rapid"):
            vals = np.array([float(r[f"{kind}_{unit}"]) for r in rows])
            cols = [PATH_COLOURS.get(r["name"], "#607d8b") for r in rows]
            ax.barh(y, vals, left=left, color=cols, alpha=shades[kind], edgecolor="white", lw=0.5,
                    label=kind)
            left += vals
        top = left.max() if left.size else 1.0
        for yi, tot in zip(y, left):
            ax.text(tot + 0.01 * top, yi, f"{tot:,.0f} {unit}" if tot >= 100 else f"{tot:.1f} {unit}",
                    va="center", fontsize=8, color=_INK)
        ax.set_xlim(0, top * 1.22 if top > 0 else 1)
        ax.set_yticks(y)
        ax.set_yticklabels(names, fontsize=8)
        ax.set_xlabel(f"{title.lower()}, {unit} (dark: cut, light: link, lightest: rapid)", fontsize=8)
        ax.set_title(title, fontsize=10, loc="left")
    axs[1].set_yticklabels([])
    fig.tight_layout()
    return _save(fig, path)


def zmap_thumb(path: Path, zmap: np.ndarray, mask: np.ndarray) -> Path:
    """THUMB_PX-pixel thumbnail of a part without a tool path: its Z-map (mm) in greys."""
    k = map_stride(zmap.shape)
    z = np.where(_sub(mask, k), _sub(zmap, k), np.nan)
    s = THUMB_PX / DPI
    fig = Figure(figsize=(s, s), dpi=DPI)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_axis_off()
    cmap = ListedColormap(np.linspace(0.35, 0.9, 64)[:, None].repeat(3, 1)).with_extremes(bad="white")
    ax.imshow(np.ma.masked_invalid(z), origin="lower", cmap=cmap, interpolation="nearest")
    ax.set_aspect("equal")
    return _save(fig, path, tight=False)
