"""Height maps (.npy .tif .tiff .png) with their JSON sidecar.

Height maps: ``z[iy, ix]`` with row 0 the lowest Y (SPEC 1). Sample (iy, ix)
becomes the vertex (x0 + (ix + 0.5) p, y0 + (iy + 0.5) p, z_scale z + z_offset)
for pixel size p and origin (x0, y0) = the image's bottom-left corner, the
same pixel-centre convention as the Z-map. Image files (.png, .tif) store the
top row first, i.e. the top image row is the highest Y, so the loader flips
them vertically; a .npy array is taken as stored (row 0 = lowest Y).
Each 2 x 2 block of valid samples gives two triangles; a block with three
valid samples gives one, so masked borders follow the mask.

Height-map sidecar ``<stem>.json`` (required for .png/.tif, optional for
.npy, where pixel_mm and z_scale_mm default to 1.0)::

    {"pixel_mm": 0.1, "z_scale_mm": 0.001,       # required for images
     "origin_mm": [0, 0], "z_offset_mm": 0.0,    # optional
     "nodata": 0}                                # optional: raw value = no surface

Unknown keys are rejected, so a typo never silently becomes a default.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .validation import _fail, _finite_number, _positive_number

HEIGHTMAP_SUFFIXES = (".npy", ".tif", ".tiff", ".png")
SIDECAR_KEYS = ("pixel_mm", "z_scale_mm", "origin_mm", "z_offset_mm", "nodata")


def _read_sidecar(p: Path, required: bool) -> dict[str, Any]:
    side = p.with_suffix(".json")
    if not side.exists():
        if required:
            raise _fail(p, f"height map needs a sidecar {side.name} with pixel_mm and z_scale_mm")
        return {}
    try:
        data = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _fail(side, f"cannot read the height-map sidecar as JSON: {exc}") from None
    if not isinstance(data, dict):
        raise _fail(side, f"sidecar: expected a JSON object, got {type(data).__name__}")
    unknown = sorted(set(data) - set(SIDECAR_KEYS))
    if unknown:
        raise _fail(side, f"sidecar: unknown key(s) {', '.join(unknown)} (expected {', '.join(SIDECAR_KEYS)})")
    if required:
        missing = [k for k in ("pixel_mm", "z_scale_mm") if k not in data]
        if missing:
            raise _fail(side, f"sidecar: missing {', '.join(missing)} (required for image height maps)")
    data["_path"] = side
    return data


def _load_heightmap(p: Path, suffix: str, label: str, stem: str, max_faces: int) -> "Surface":
    is_image = suffix != ".npy"
    side = _read_sidecar(p, required=is_image)
    side_label = side.get("_path", p)

    def _limit(h: int, w: int) -> None:
        if h >= 2 and w >= 2 and 2 * (h - 1) * (w - 1) > max_faces:
            raise _fail(label, f"height map {h} x {w} gives up to {2 * (h - 1) * (w - 1)} faces, "
                               f"above the limit max_faces={max_faces}")

    if suffix == ".npy":
        arr = np.load(p, mmap_mode="r", allow_pickle=False)
        if arr.ndim == 2:
            _limit(*arr.shape)
        z = np.array(arr)
        del arr
    elif suffix == ".png":
        from PIL import Image

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # we check the size below
            im = Image.open(p)
        with im:
            w, h = im.size
            _limit(h, w)
            if im.mode not in ("L", "I", "I;16", "I;16B", "I;16L", "F"):
                raise _fail(label, f"expected a single-channel grayscale image (L, I;16, I or F), "
                                   f"got mode {im.mode}")
            z = np.array(im)[::-1]
    else:
        import tifffile

        with tifffile.TiffFile(p) as tf:
            if not tf.series:
                raise _fail(label, "TIFF holds no image")
            shape = tuple(int(s) for s in tf.series[0].shape)
            squeezed = tuple(s for s in shape if s != 1)
            if len(squeezed) != 2:
                raise _fail(label, f"expected a single-channel 2-D TIFF image, got shape {shape}")
            _limit(*squeezed)
            z = tf.series[0].asarray().reshape(squeezed)[::-1]

    if z.ndim != 2:
        raise _fail(label, f"height map: expected a 2-D (H, W) array, got shape {z.shape}")
    if z.dtype.kind not in "biuf":
        raise _fail(label, f"height map: expected real numbers, got dtype {z.dtype}")
    mask = None
    if side.get("nodata") is not None:
        nod = _finite_number(side["nodata"], "nodata", side_label)
        mask = z != nod
    pixel = side.get("pixel_mm", 1.0)
    zscale = side.get("z_scale_mm", 1.0)
    # check the sidecar values here so that errors name the sidecar file
    _positive_number(pixel, "pixel_mm", side_label)
    if _finite_number(zscale, "z_scale_mm", side_label) == 0:
        raise _fail(side_label, "z_scale_mm: expected a non-zero number, got 0")
    _finite_number(side.get("z_offset_mm", 0.0), "z_offset_mm", side_label)
    origin = side.get("origin_mm", (0.0, 0.0))
    if not isinstance(origin, (list, tuple)) or len(origin) != 2:
        raise _fail(side_label, f"origin_mm: expected [x0, y0], got {origin!r}")
    for t in origin:
        _finite_number(t, "origin_mm", side_label)
    from ..surface import Surface

    surf = Surface.from_heightmap(
        z, pixel_mm=pixel, z_scale_mm=zscale, z_offset_mm=side.get("z_offset_mm", 0.0),
        origin_mm=tuple(origin), mask=mask, name=stem, source=p, max_faces=max_faces,
    )
    if "_path" in side:
        surf.meta["sidecar"] = str(side["_path"])
    return surf
