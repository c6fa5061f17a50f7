"""Tests for tpath.surface: loading, validation, height maps, orientation,
open-surface projectability, and the bundled example datasets."""

from __future__ import annotations

import importlib.util
import json
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tpath.errors import SurfaceError
from tpath.surface import (
    SUPPORTED_SUFFIXES,
    Surface,
    load,
    open_surface_projectability,
    orient_open_surface,
)

REPO = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------- helpers


def write_binary_stl(path: Path, tris, *, count: int | None = None, header: bytes = b"tpath test") -> Path:
    """tris (F, 3, 3) float; count overrides the header's triangle count."""
    tris = np.asarray(tris, dtype="<f4").reshape(-1, 3, 3)
    n = tris.shape[0] if count is None else count
    rec = np.zeros(tris.shape[0], dtype=[("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = tris
    path.write_bytes(header.ljust(80, b" ")[:80] + struct.pack("<I", n) + rec.tobytes())
    return path


def unit_square_tris(z=0.0):
    """Two +Z-facing triangles over [0, 1]^2 at height z."""
    return np.array([[[0, 0, z], [1, 0, z], [1, 1, z]], [[0, 0, z], [1, 1, z], [0, 1, z]]], dtype=float)


def grid_mesh(nx=4, ny=3) -> trimesh.Trimesh:
    s = Surface.from_function(lambda x, y: 0.1 * x * x + 0.2 * y, (0, 3), (0, 2), (nx, ny))
    return s.mesh


def assert_error(path_or_call, *keywords, name=None):
    """Call (or load a path) and check the SurfaceError message: one line, the file
    name, and at least one of the reason keywords (case-insensitive)."""
    with pytest.raises(SurfaceError) as info:
        if callable(path_or_call):
            path_or_call()
        else:
            load(path_or_call)
    msg = str(info.value)
    assert "\n" not in msg
    want = name if name is not None else Path(path_or_call).name
    assert want in msg, msg
    assert any(k.lower() in msg.lower() for k in keywords), msg
    return msg


# ---------------------------------------------------------------- bad input


def test_missing_file(tmp_path):
    assert_error(tmp_path / "nothere.stl", "no such file")


def test_directory(tmp_path):
    d = tmp_path / "folder.stl"
    d.mkdir()
    assert_error(d, "directory")


@pytest.mark.parametrize("suffix", [".stl", ".obj", ".ply", ".off", ".glb", ".npy", ".png", ".tif"])
def test_empty_file(tmp_path, suffix):
    p = tmp_path / f"empty{suffix}"
    p.write_bytes(b"")
    assert_error(p, "empty file (0 bytes)")


@pytest.mark.parametrize(
    "suffix, keywords",
    [
        (".stl", ["truncated", "corrupt"]),
        (".obj", ["not a .obj text file"]),
        (".off", ["not a .off text file"]),
        (".ply", ["cannot read as PLY"]),
        (".glb", ["cannot read as GLB"]),
        (".gltf", ["not a .gltf"]),
        (".npy", ["cannot read as NPY"]),
        (".png", ["cannot read as PNG"]),
        (".tif", ["cannot read as TIF"]),
    ],
)
def test_random_bytes(tmp_path, suffix, keywords):
    p = tmp_path / f"noise{suffix}"
    p.write_bytes(np.random.default_rng(7).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    p.with_suffix(".json").write_text(json.dumps({"pixel_mm": 1.0, "z_scale_mm": 1.0}))
    assert_error(p, *keywords)


def test_binary_stl_header_claims_more_triangles_than_file_holds(tmp_path):
    p = write_binary_stl(tmp_path / "short.stl", unit_square_tris(), count=4_000_000_000)
    msg = assert_error(p, "truncated")
    assert "4000000000 triangles" in msg and "184 bytes" in msg


def test_binary_stl_cut_short(tmp_path):
    p = write_binary_stl(tmp_path / "cut.stl", unit_square_tris())
    p.write_bytes(p.read_bytes()[:-10])
    assert_error(p, "claims 2 triangles")


def test_stl_shorter_than_header(tmp_path):
    p = tmp_path / "tiny.stl"
    p.write_bytes(b"\x01\x02\x03")
    assert_error(p, "84-byte")


def test_binary_stl_with_solid_header_and_trailing_bytes_loads(tmp_path):
    p = write_binary_stl(tmp_path / "solid_header.stl", unit_square_tris(), header=b"solid exported by CAD")
    s = load(p)
    assert s.n_faces == 2 and s.meta["stl"] == "binary"
    q = tmp_path / "trailing.stl"
    write_binary_stl(q, unit_square_tris())
    q.write_bytes(q.read_bytes() + b"\x00" * 7)
    assert load(q).n_faces == 2


def test_ascii_stl_without_facets(tmp_path):
    p = tmp_path / "nofacets.stl"
    p.write_text("solid empty\nendsolid empty\n")
    assert_error(p, "no facets")


def test_binary_stl_zero_triangles(tmp_path):
    p = write_binary_stl(tmp_path / "zero.stl", np.zeros((0, 3, 3)))
    assert_error(p, "no faces")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_coordinates(tmp_path, bad):
    tris = unit_square_tris()
    tris[1, 2, 0] = bad
    p = write_binary_stl(tmp_path / "nan.stl", tris)
    assert_error(p, "NaN or infinite")


def test_non_finite_coordinates_obj(tmp_path):
    p = tmp_path / "nan.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    assert_error(p, "NaN or infinite")


def test_absurd_coordinates(tmp_path):
    p = write_binary_stl(tmp_path / "huge.stl", unit_square_tris() * 2e6)
    assert_error(p, "exceed the limit")


def test_no_faces_obj_and_point_cloud_ply(tmp_path):
    p = tmp_path / "points.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    assert_error(p, "no faces")
    q = tmp_path / "points.ply"
    q.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                 "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
    assert_error(q, "no faces")


def test_only_degenerate_faces(tmp_path):
    tris = np.array([[[0, 0, 0], [1, 1, 1], [2, 2, 2]], [[0, 0, 0], [0, 0, 0], [1, 0, 0]]], dtype=float)
    p = write_binary_stl(tmp_path / "flat.stl", tris)
    assert_error(p, "degenerate")


def test_degenerate_faces_are_dropped_and_counted(tmp_path):
    tris = np.concatenate([unit_square_tris(), [[[0, 0, 0], [1, 1, 1], [2, 2, 2]]], [[[5, 5, 5]] * 3]])
    s = load(write_binary_stl(tmp_path / "some_flat.stl", tris))
    assert s.n_faces == 2 and s.dropped_degenerate_faces == 2
    assert s.n_vertices == 6  # unused vertices of the dropped faces are gone
    assert s.area_mm2 == pytest.approx(1.0)
    np.testing.assert_array_equal(s.bounds_mm, [[0, 0, 0], [1, 1, 0]])


def test_face_limit_from_the_stl_header(tmp_path):
    p = write_binary_stl(tmp_path / "many.stl", unit_square_tris())
    assert_error(lambda: load(p, max_faces=1), "max_faces=1", name="many.stl")


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".off"])
def test_face_limit_other_formats(tmp_path, suffix):
    p = tmp_path / f"many{suffix}"
    grid_mesh().export(p)
    assert_error(lambda: load(p, max_faces=5), "max_faces=5", name=p.name)


def test_file_size_limit(tmp_path):
    p = write_binary_stl(tmp_path / "big.stl", unit_square_tris())
    assert_error(lambda: load(p, max_bytes=100), "GiB", name="big.stl")


@pytest.mark.parametrize("suffix", [".xyz", ".dxf", ""])
def test_unsupported_suffix(tmp_path, suffix):
    p = tmp_path / f"part{suffix}"
    p.write_text("whatever")
    msg = assert_error(p, "unsupported format")
    assert ".stl" in msg and ".png" in msg


@pytest.mark.parametrize("suffix", [".stp", ".STEP", ".igs", ".iges"])
def test_cad_files_are_refused_with_export_hint(tmp_path, suffix):
    p = tmp_path / f"part{suffix}"
    p.write_text("ISO-10303-21;\n")
    msg = assert_error(p, "unsupported format")
    assert "export to STL/OBJ/PLY" in msg


def test_garbage_text_obj_and_off(tmp_path):
    p = tmp_path / "words.obj"
    p.write_text("hello\nworld\n")
    assert_error(p, "no faces")
    q = tmp_path / "words.off"
    q.write_text("hello\nworld\n")
    assert_error(q, "cannot read as OFF")


def test_surface_constructor_validates():
    with pytest.raises(SurfaceError, match="expected a trimesh.Trimesh"):
        Surface("not a mesh", name="x")
    m = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [0, 1, np.nan]], faces=[[0, 1, 2]], process=False)
    with pytest.raises(SurfaceError, match="^part7: 1 vertices have NaN"):
        Surface(m, name="part7")
    with pytest.raises(SurfaceError, match="out of range"):
        Surface.from_arrays([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 3]], name="idx")
    with pytest.raises(SurfaceError, match="no faces"):
        Surface.from_arrays(np.zeros((3, 3)), np.zeros((0, 3), int), name="nofaces")
    with pytest.raises(SurfaceError, match="max_faces=1"):
        Surface(grid_mesh(), name="g", max_faces=1)


def test_3mf_without_lxml_is_a_clear_error(tmp_path):
    if "3mf" in trimesh.available_formats():
        pytest.skip("lxml installed: 3MF is covered by the round-trip test")
    p = tmp_path / "part.3mf"
    p.write_bytes(b"PK\x03\x04" + b"\x00" * 100)
    assert_error(p, "lxml")


# ---------------------------------------------------------------- heightmap errors


def test_heightmap_image_needs_sidecar(tmp_path):
    from PIL import Image

    p = tmp_path / "hm.png"
    Image.fromarray(np.zeros((3, 3), np.uint8)).save(p)
    assert_error(p, "sidecar hm.json")
    p.with_suffix(".json").write_text('{"pixel_mm": 1.0}')
    assert_error(p, "missing z_scale_mm", name="hm.json")
    p.with_suffix(".json").write_text('{"pixel_mm": 1.0, "z_scale_mm": 1, "pixelsize": 2}')
    assert_error(p, "unknown key(s) pixelsize", name="hm.json")
    p.with_suffix(".json").write_text("{not json")
    assert_error(p, "JSON", name="hm.json")
    p.with_suffix(".json").write_text('{"pixel_mm": -1.0, "z_scale_mm": 1}')
    assert_error(p, "pixel_mm: expected a positive number", name="hm.json")
    p.with_suffix(".json").write_text('{"pixel_mm": 1.0, "z_scale_mm": 0}')
    assert_error(p, "z_scale_mm", name="hm.json")


def test_heightmap_rgb_png_refused(tmp_path):
    from PIL import Image

    p = tmp_path / "colour.png"
    Image.fromarray(np.zeros((3, 3, 3), np.uint8)).save(p)
    p.with_suffix(".json").write_text('{"pixel_mm": 1.0, "z_scale_mm": 1}')
    assert_error(p, "grayscale")


def test_heightmap_npy_bad_shapes(tmp_path):
    p = tmp_path / "cube.npy"
    np.save(p, np.zeros((3, 3, 3)))
    assert_error(p, "2-D")
    q = tmp_path / "strings.npy"
    np.save(q, np.array([["a", "b"], ["c", "d"]]))
    assert_error(q, "real numbers")
    r = tmp_path / "allnan.npy"
    np.save(r, np.full((4, 4), np.nan))
    assert_error(r, "no valid samples")
    s = tmp_path / "line.npy"
    np.save(s, np.zeros((1, 9)))
    assert_error(s, "at least 2 x 2")


def test_heightmap_face_limit(tmp_path):
    p = tmp_path / "wide.npy"
    np.save(p, np.zeros((10, 10)))
    assert_error(lambda: load(p, max_faces=100), "max_faces=100", name="wide.npy")


# ---------------------------------------------------------------- from_function / from_parametric


def test_from_function_grid_counts_and_exact_heights():
    f = lambda x, y: 0.5 * x - 0.25 * y * y  # noqa: E731
    s = Surface.from_function(f, (-1.0, 2.0), (0.0, 4.0), (4, 5), name="ramp")
    assert s.kind == "function" and s.name == "ramp" and s.source is None
    assert s.n_vertices == 20 and s.n_faces == 2 * 3 * 4
    v = s.vertices
    assert v.dtype == np.float64 and s.faces.dtype == np.int64
    xs, ys = np.linspace(-1, 2, 4), np.linspace(0, 4, 5)
    np.testing.assert_array_equal(v[:, 0].reshape(5, 4), np.tile(xs, (5, 1)))
    np.testing.assert_array_equal(v[:, 1].reshape(5, 4), np.tile(ys[:, None], (1, 4)))
    np.testing.assert_array_equal(v[:, 2], f(v[:, 0], v[:, 1]))
    assert (s.face_normals[:, 2] > 0).all()
    np.testing.assert_allclose(np.linalg.norm(s.face_normals, axis=1), 1.0, rtol=0, atol=1e-15)
    assert not s.watertight and s.winding_consistent
    assert s.n_boundary_edges == 2 * (3 + 4)


def test_from_function_plane_area_and_scalar():
    s = Surface.from_function(lambda x, y: 0.5 * x, (0, 2), (0, 1), 7)
    assert s.area_mm2 == pytest.approx(2.0 * np.sqrt(1.25), rel=1e-12)
    np.testing.assert_allclose(s.face_normals, np.tile([-0.5, 0, 1] / np.sqrt(1.25), (s.n_faces, 1)),
                               atol=1e-12)
    flat = Surface.from_function(lambda x, y: 3.0, (0, 1), (0, 1), 2)
    np.testing.assert_array_equal(flat.vertices[:, 2], 3.0)
    np.testing.assert_array_equal(flat.bounds_mm, [[0, 0, 3], [1, 1, 3]])


def test_from_function_errors():
    assert_error(lambda: Surface.from_function(lambda x, y: np.log(x), (0, 1), (0, 1), 3, name="logf"),
                 "NaN or infinite", name="logf")
    assert_error(lambda: Surface.from_function(lambda x, y: x[:2, :2], (0, 1), (0, 1), 3, name="shapef"),
                 "shape", name="shapef")
    assert_error(lambda: Surface.from_function(lambda x, y: 1 / 0, (0, 1), (0, 1), 3, name="raisef"),
                 "ZeroDivisionError", name="raisef")
    assert_error(lambda: Surface.from_function(np.hypot, (0, 1), (0, 1), 1, name="nf"), "n:", name="nf")
    assert_error(lambda: Surface.from_function(np.hypot, (1, 0), (0, 1), 3, name="lim"), "xlim", name="lim")


def test_from_parametric_flips_downward_patch_and_drops_pole_faces():
    # upper hemisphere of radius 10 with u = polar angle: the (u, v) grid winds it inwards
    def sphere(u, v):
        return 10 * np.sin(u) * np.cos(v), 10 * np.sin(u) * np.sin(v), 10 * np.cos(u)

    s = Surface.from_parametric(sphere, (0, np.pi / 2), (0, 2 * np.pi), (9, 17))
    assert s.mean_normal_z() > 0
    centroid = s.vertices[s.faces].mean(axis=1)
    assert (np.einsum("ij,ij->i", s.face_normals, centroid) > 0).all()  # outward = up
    assert s.dropped_degenerate_faces == 16  # one zero-area triangle per pole cell
    assert s.area_mm2 == pytest.approx(2 * np.pi * 100, rel=0.02)


# ---------------------------------------------------------------- height maps


def test_heightmap_npy_round_trip_row0_is_lowest_y(tmp_path):
    H, W = 5, 4
    z = np.repeat(np.arange(H, dtype=float)[:, None], W, axis=1)  # increases with row
    p = tmp_path / "ramp.npy"
    np.save(p, z)
    p.with_suffix(".json").write_text(json.dumps({"pixel_mm": 0.5, "z_scale_mm": 2.0,
                                                  "origin_mm": [10, 20], "z_offset_mm": 1.0}))
    s = load(p)
    assert s.kind == "heightmap" and s.name == "ramp" and s.source == p
    assert s.n_vertices == H * W and s.n_faces == 2 * (H - 1) * (W - 1)
    v = s.vertices
    iy = (v[:, 1] - 20) / 0.5 - 0.5
    ix = (v[:, 0] - 10) / 0.5 - 0.5
    np.testing.assert_allclose(iy, np.round(iy), atol=1e-12)
    np.testing.assert_allclose(ix, np.round(ix), atol=1e-12)
    np.testing.assert_array_equal(v[:, 2], 2.0 * np.round(iy) + 1.0)  # z grows with Y
    np.testing.assert_allclose(s.bounds_mm, [[10.25, 20.25, 1.0], [11.75, 22.25, 9.0]])
    assert (s.face_normals[:, 2] > 0).all()


def test_heightmap_npy_without_sidecar_defaults(tmp_path):
    p = tmp_path / "plain.npy"
    np.save(p, np.arange(6, dtype=np.float32).reshape(2, 3))
    s = load(p)
    assert s.meta["pixel_mm"] == 1.0 and s.meta["z_scale_mm"] == 1.0
    np.testing.assert_array_equal(s.bounds_mm, [[0.5, 0.5, 0], [2.5, 1.5, 5]])


def test_heightmap_png_is_flipped_vertically(tmp_path):
    from PIL import Image

    H, W = 4, 3
    img = np.repeat(np.arange(H, dtype=np.uint16)[:, None] * 1000, W, axis=1)  # grows downward
    p = tmp_path / "img16.png"
    Image.fromarray(img).save(p)
    p.with_suffix(".json").write_text(json.dumps({"pixel_mm": 2.0, "z_scale_mm": 0.001}))
    s = load(p)
    v = s.vertices
    iy = np.round(v[:, 1] / 2.0 - 0.5).astype(int)  # row from the bottom
    # the image's top row (0) is the highest Y: z = (H-1 - iy) * 1000 * 0.001
    np.testing.assert_allclose(v[:, 2], (H - 1 - iy) * 1.0, rtol=0, atol=1e-12)
    assert s.n_faces == 2 * (H - 1) * (W - 1)
    assert s.meta["sidecar"].endswith("img16.json")


def test_heightmap_png_8bit_and_tif_float(tmp_path):
    import tifffile
    from PIL import Image

    img = np.array([[9, 9], [0, 0], [3, 3]], dtype=np.uint8)  # top row highest
    p = tmp_path / "g8.png"
    Image.fromarray(img).save(p)
    p.with_suffix(".json").write_text(json.dumps({"pixel_mm": 1, "z_scale_mm": 0.5}))
    s = load(p)
    by_row = {round(y - 0.5): z for y, z in zip(s.vertices[:, 1], s.vertices[:, 2])}
    assert by_row == {0: 1.5, 1: 0.0, 2: 4.5}

    t = tmp_path / "f32.tif"
    tifffile.imwrite(t, img.astype(np.float32) - 1.5)
    t.with_suffix(".json").write_text(json.dumps({"pixel_mm": 1, "z_scale_mm": 1}))
    s2 = load(t)
    by_row = {round(y - 0.5): z for y, z in zip(s2.vertices[:, 1], s2.vertices[:, 2])}
    assert by_row == {0: 1.5, 1: -1.5, 2: 7.5}
    assert s2.kind == "heightmap" and s2.name == "f32"


def test_heightmap_holes_nodata_and_mask():
    z = np.zeros((3, 3))
    z[1, 1] = np.nan  # every 2x2 block misses its centre corner: one triangle each
    s = Surface.from_heightmap(z, pixel_mm=1.0)
    assert s.n_vertices == 8 and s.n_faces == 4
    z = np.zeros((3, 3))
    z[0, 0] = np.nan  # one block with three corners, three full blocks
    assert Surface.from_heightmap(z, pixel_mm=1.0).n_faces == 7
    mask = np.ones((3, 3), bool)
    mask[0, 0] = False
    s3 = Surface.from_heightmap(np.zeros((3, 3)), pixel_mm=1.0, mask=mask)
    assert s3.n_faces == 7 and (s3.face_normals[:, 2] > 0).all()
    assert s3.area_mm2 == pytest.approx(3.5)


def test_heightmap_nodata_from_sidecar(tmp_path):
    from PIL import Image

    img = np.full((3, 3), 7, np.uint8)
    img[0, 0] = 0  # top-left image pixel -> highest Y, lowest X
    p = tmp_path / "nod.png"
    Image.fromarray(img).save(p)
    p.with_suffix(".json").write_text(json.dumps({"pixel_mm": 1, "z_scale_mm": 1, "nodata": 0}))
    s = load(p)
    assert s.n_faces == 7 and s.n_vertices == 8
    assert not ((s.vertices[:, 0] == 0.5) & (s.vertices[:, 1] == 2.5)).any()


@settings(deadline=None, max_examples=40)
@given(
    z=hnp.arrays(np.float64, st.tuples(st.integers(2, 6), st.integers(2, 6)),
                 elements=st.one_of(st.floats(-50, 50, allow_subnormal=False), st.just(np.nan))),
    pixel=st.sampled_from([0.1, 0.5, 1.0, 2.5]),
)
def test_heightmap_property_projected_area(z, pixel):
    """Every face points up and the projected area is exactly p^2/2 per triangle;
    vertices sit on the sample centres with the sample heights."""
    valid = np.isfinite(z)
    blocks = valid[:-1, :-1].astype(int) + valid[:-1, 1:] + valid[1:, :-1] + valid[1:, 1:]
    n_tri = int(2 * (blocks == 4).sum() + (blocks == 3).sum())
    if n_tri == 0:
        with pytest.raises(SurfaceError, match="no"):
            Surface.from_heightmap(z, pixel_mm=pixel)
        return
    s = Surface.from_heightmap(z, pixel_mm=pixel)
    assert s.n_faces == n_tri
    assert (s.face_normals[:, 2] > 0).all()
    assert float(np.dot(s.face_areas, s.face_normals[:, 2])) == pytest.approx(n_tri * pixel**2 / 2)
    ix = np.round(s.vertices[:, 0] / pixel - 0.5).astype(int)
    iy = np.round(s.vertices[:, 1] / pixel - 0.5).astype(int)
    np.testing.assert_array_equal(s.vertices[:, 2], z[iy, ix])


# ---------------------------------------------------------------- topology, orientation, projectability


def test_watertight_box_from_stl_triangle_soup(tmp_path):
    box = trimesh.creation.box(extents=(2, 3, 4))
    p = write_binary_stl(tmp_path / "box.stl", box.triangles)
    s = load(p)
    assert s.n_vertices == 36  # not merged (process=False)
    assert s.watertight and s.winding_consistent and s.n_boundary_edges == 0
    assert s.signed_volume_mm3 == pytest.approx(24.0)
    faces = s.faces.copy()
    faces[0] = faces[0, ::-1]
    bad = Surface.from_arrays(s.vertices, faces, name="badwind")
    assert bad.watertight and not bad.winding_consistent


def test_orientation_flip_of_downward_plane():
    up = Surface.from_function(lambda x, y: 0.2 * x, (0, 4), (0, 3), 5)
    down = Surface.from_arrays(up.vertices, up.faces[:, ::-1], name="down")
    assert (down.face_normals[:, 2] < 0).all()
    assert open_surface_projectability(down) == (True, 0.0)  # after orientation
    fixed = orient_open_surface(down)
    assert fixed is not down and fixed.orientation_flipped
    assert (fixed.face_normals[:, 2] > 0).all()
    np.testing.assert_allclose(fixed.face_normals, up.face_normals, atol=1e-15)
    assert orient_open_surface(up) is up and not up.orientation_flipped


def test_orientation_of_inverted_closed_solid():
    box = trimesh.creation.box(extents=(1, 1, 1))
    inv = Surface.from_arrays(box.vertices, box.faces[:, ::-1], name="inside_out")
    assert inv.watertight and inv.signed_volume_mm3 == pytest.approx(-1.0)
    fixed = orient_open_surface(inv)
    assert fixed.orientation_flipped and fixed.signed_volume_mm3 == pytest.approx(1.0)


def _square(x0, y0, z, size=1.0, up=True):
    v = np.array([[x0, y0, z], [x0 + size, y0, z], [x0 + size, y0 + size, z], [x0, y0 + size, z]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    return v, (f if up else f[:, ::-1])


def _join(*parts):
    vs, fs, off = [], [], 0
    for v, f in parts:
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    return np.concatenate(vs), np.concatenate(fs)


def test_open_projectability_vertical_wall_fraction():
    # floor 10 x 10 (area 100) + vertical wall 10 x 5 along x at y = 10 (area 50)
    floor_v = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]], float)
    wall_v = np.array([[0, 10, 0], [10, 10, 0], [10, 10, 5], [0, 10, 5]], float)
    v, f = _join((floor_v, np.array([[0, 1, 2], [0, 2, 3]])), (wall_v, np.array([[0, 1, 2], [0, 2, 3]])))
    s = Surface.from_arrays(v, f, name="wall")
    ok, frac = open_surface_projectability(s)
    assert not ok and frac == pytest.approx(1 / 3, rel=1e-12)


@pytest.mark.parametrize("n_up, n_down", [(3, 1), (1, 3), (5, 0), (2, 2)])
def test_open_projectability_half_flipped(n_up, n_down):
    parts = [_square(2 * i, 0, 0, up=True) for i in range(n_up)]
    parts += [_square(2 * i, 5, 1, up=False) for i in range(n_down)]
    s = Surface.from_arrays(*_join(*parts), name="mixed")
    ok, frac = open_surface_projectability(s)
    assert ok == (n_down == 0)
    assert frac == pytest.approx(min(n_up, n_down) / (n_up + n_down), rel=1e-12)


def test_open_projectability_tolerance():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0], [1, 0, 0], [0, 0, 1]], float)
    s = Surface.from_arrays(v, [[0, 1, 2], [3, 4, 5]], name="tee")  # flat + vertical (n_z = 0)
    ok, frac = open_surface_projectability(s)
    assert not ok and frac == pytest.approx(0.5)


# ---------------------------------------------------------------- formats


def _roundtrip_mesh():
    return Surface.from_function(lambda x, y: 5 + 0.1 * x * y, (0, 10), (0, 8), (6, 5)).mesh


@pytest.mark.parametrize("suffix, kw", [
    (".stl", {}), (".stl", {"file_type": "stl_ascii"}), (".obj", {}), (".ply", {}),
    (".ply", {"encoding": "ascii"}), (".off", {}), (".glb", {}), (".3mf", {}),
])
def test_mesh_format_round_trip(tmp_path, suffix, kw):
    if suffix == ".3mf" and "3mf" not in trimesh.available_formats():
        pytest.skip("trimesh needs lxml for 3MF (not installed)")
    mesh = _roundtrip_mesh()
    p = tmp_path / f"part{suffix}"
    data = mesh.export(file_type=kw.pop("file_type", suffix[1:]), **kw)
    p.write_bytes(data.encode() if isinstance(data, str) else data)
    s = load(p)
    assert s.kind == "mesh" and s.name == "part" and s.source == p
    assert s.n_faces == len(mesh.faces)
    assert s.area_mm2 == pytest.approx(mesh.area, rel=1e-6)
    np.testing.assert_allclose(s.bounds_mm, mesh.bounds, atol=1e-5)
    assert (s.face_normals[:, 2] > 0).all()
    assert not s.watertight and s.winding_consistent


def test_gltf_with_external_buffers(tmp_path):
    files = _roundtrip_mesh().export(file_type="gltf")
    for name, blob in files.items():
        (tmp_path / ("part.gltf" if name.endswith(".gltf") else name)).write_bytes(blob)
    s = load(tmp_path / "part.gltf")
    assert s.n_faces == 40 and (s.face_normals[:, 2] > 0).all()


def test_scene_is_flattened_with_transforms(tmp_path):
    a = trimesh.creation.box(extents=(1, 1, 1))
    b = trimesh.creation.box(extents=(1, 1, 1))
    scene = trimesh.Scene()
    scene.add_geometry(a, node_name="a", geom_name="a")
    T = np.eye(4)
    T[:3, 3] = [10, 0, 0]
    scene.add_geometry(b, node_name="b", geom_name="b", transform=T)
    p = tmp_path / "two.glb"
    p.write_bytes(scene.export(file_type="glb"))
    s = load(p)
    assert s.n_faces == 24
    np.testing.assert_allclose(s.bounds_mm, [[-0.5, -0.5, -0.5], [10.5, 0.5, 0.5]], atol=1e-6)
    assert s.watertight and s.signed_volume_mm3 == pytest.approx(2.0)


def test_supported_suffixes_constant():
    assert all(s.startswith(".") and s == s.lower() for s in SUPPORTED_SUFFIXES)
    assert {".stl", ".obj", ".ply", ".off", ".glb", ".gltf", ".3mf", ".npy", ".tif", ".tiff", ".png"} == set(
        SUPPORTED_SUFFIXES)


def test_uppercase_suffix_loads(tmp_path):
    p = write_binary_stl(tmp_path / "UPPER.STL", unit_square_tris())
    assert load(p).n_faces == 2


def test_info_is_plain_types(tmp_path):
    s = load(write_binary_stl(tmp_path / "info.stl", unit_square_tris()))
    info = s.info()
    json.dumps(info)
    assert info["n_faces"] == 2 and info["format"] == "stl" and info["file_bytes"] == 184


# ---------------------------------------------------------------- datasets


@pytest.fixture(scope="module")
def ds():
    from tpath import example_surfaces

    return example_surfaces


def test_make_datasets_script_is_the_package_generator(tmp_path):
    """datasets/make_datasets.py re-exports tpath.example_surfaces and writes the same files."""
    from tpath import example_surfaces

    spec = importlib.util.spec_from_file_location("make_datasets", REPO / "datasets" / "make_datasets.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["make_datasets"] = mod
    try:
        spec.loader.exec_module(mod)
        assert mod.DATASETS is example_surfaces.DATASETS and mod.ridge_z is example_surfaces.ridge_z
        written = mod.main(tmp_path)
    finally:
        sys.modules.pop("make_datasets", None)
    assert [p.name for p in written] == [f"{n}.stl" for n in example_surfaces.DATASETS]
    s, ref = load(written[0]), example_surfaces.DATASETS["convex"]()
    np.testing.assert_allclose(s.vertices[s.faces], ref.vertices[ref.faces], atol=1e-5)


OPEN_SETS = ("convex", "concave", "saddle", "ridge", "face")


@pytest.mark.parametrize("name", OPEN_SETS)
def test_dataset_open_surfaces(ds, name):
    s = ds.DATASETS[name]()
    assert s.n_faces == (20068 if name == "face" else 5000)
    assert not s.watertight and s.winding_consistent
    assert open_surface_projectability(s) == (True, 0.0)
    theta = np.arccos(s.face_normals[:, 2])
    assert theta.max() - theta.min() > 0.8
    assert theta.max() < np.radians(70)
    lo, hi = s.bounds_mm
    if name == "face":
        np.testing.assert_allclose([hi[0] - lo[0], hi[1] - lo[1]], [100, 130], atol=1e-9)
    else:
        np.testing.assert_allclose(s.bounds_mm[:, :2], [[-50, -50], [50, 50]])
        np.testing.assert_array_equal(s.vertices[:, 2], getattr(ds, f"{name}_z")(s.vertices[:, 0], s.vertices[:, 1]))


def test_dataset_curvature_signs(ds):
    x, y = np.meshgrid(np.linspace(-50, 50, 41), np.linspace(-50, 50, 41))
    h = 0.5

    def hessian(fn):
        fxx = (fn(x + h, y) - 2 * fn(x, y) + fn(x - h, y)) / h**2
        fyy = (fn(x, y + h) - 2 * fn(x, y) + fn(x, y - h)) / h**2
        fxy = (fn(x + h, y + h) - fn(x + h, y - h) - fn(x - h, y + h) + fn(x - h, y - h)) / (4 * h * h)
        return fxx, fyy, fxx * fyy - fxy**2

    fxx, fyy, det = hessian(ds.convex_z)
    assert (fxx < 0).all() and (fyy < 0).all() and (det > 0).all()  # dome
    fxx, fyy, det = hessian(ds.concave_z)
    assert (fxx > 0).all() and (fyy > 0).all() and (det > 0).all()  # bowl
    fxx, fyy, det = hessian(ds.saddle_z)
    assert (det < 0).all()  # saddle everywhere
    # C0 ridge: one-sided x-slopes differ by 0.5 along x = RIDGE_X_MM
    yy = np.linspace(-50, 50, 11)
    x0, e = ds.RIDGE_X_MM, 1e-6
    left = (ds.ridge_z(x0, yy) - ds.ridge_z(x0 - e, yy)) / e
    right = (ds.ridge_z(x0 + e, yy) - ds.ridge_z(x0, yy)) / e
    np.testing.assert_allclose(left - right, 0.5, atol=1e-4)


def test_dataset_closed_solid(ds):
    s = ds.dome_solid()
    assert s.watertight and s.winding_consistent
    assert s.n_faces == 5600 and s.signed_volume_mm3 > 0
    assert orient_open_surface(s) is s
    np.testing.assert_allclose(s.bounds_mm[0], [-50, -50, 0])
    assert s.vertices[:, 2].max() == pytest.approx(ds.convex_surface().vertices[:, 2].max())


@pytest.mark.parametrize("name", ["convex", "concave", "saddle", "ridge", "face", "dome_solid"])
def test_committed_stl_matches_builder(ds, name):
    p = REPO / "datasets" / f"{name}.stl"
    if not p.exists():
        pytest.skip(f"{p.name} not generated (run python datasets/make_datasets.py or tpath datasets)")
    s, ref = load(p), ds.DATASETS[name]()
    assert s.n_faces == ref.n_faces and s.watertight == ref.watertight
    np.testing.assert_allclose(s.vertices[s.faces], ref.vertices[ref.faces], atol=1e-5)


def test_binary_stl_planning_never_imports_trimesh_and_mesh_is_built_on_demand(tmp_path):
    """A fresh process planning a binary STL skips trimesh's and scipy.spatial's imports (~0.7 s).

    The paper part leaves uncovered pixels after its first curves, so the
    coverage re-check runs too. ``.mesh`` still gives the Trimesh, built once.
    """
    import subprocess

    from tpath import bench

    path = tmp_path / "paper_part.stl"
    bench._write_stl(bench.paper_part(0), path)
    code = (
        "import sys, numpy as np\n"
        "import tpath\n"
        "from tpath.config import Config\n"
        f"s = tpath.load({str(path)!r})\n"
        "assert 'trimesh' not in sys.modules, 'trimesh imported by load'\n"
        "cfg = Config().replace(**{'evaluation.benchmarks': False, 'evaluation.verify': False})\n"
        "r = tpath.plan(s, cfg)\n"
        "heavy = sorted(m for m in sys.modules if m.startswith(('trimesh', 'scipy.spatial')))\n"
        "assert not heavy, heavy\n"
        "m = s.mesh\n"
        "assert type(m).__name__ == 'Trimesh' and m is s.mesh\n"
        "assert np.array_equal(np.asarray(m.vertices), s.vertices) and np.array_equal(np.asarray(m.faces), s.faces)\n"
        "print('ok', s.n_faces, int(r.metrics['n_curves']))\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    ok, n_faces, n_curves = p.stdout.split()
    assert ok == "ok" and int(n_faces) == bench.paper_part(0).n_faces and int(n_curves) > 0


def _analyse_both_ways(s, res=5.0):
    """analyse() as planned (maybe through single_cover) and with the second raster pass forced."""
    from tpath.projectability import analyse, single_cover
    from tpath.zmap import zmap

    zm = zmap(s, res, 1.0)
    quick = single_cover(s, zm)
    a = analyse(s, zm)
    del zm._cover_count  # no record: the full second pass over the faces
    b = analyse(s, zm)
    return quick, a, b


def test_single_cover_skips_the_second_pass_only_where_it_finds_nothing():
    # a height field: every pixel centre has one face, so nothing is hidden, as the full pass finds
    hf = Surface.from_function(lambda x, y: 3 + 0.2 * np.sin(x) * y, (0, 10), (0, 8), (21, 17), name="hf")
    quick, a, b = _analyse_both_ways(hf)
    assert quick and a == b and a.projectable and a.hidden_area_fraction == 0.0
    # two stacked up-facing sheets: centres covered twice, the full pass runs and finds the lower sheet hidden
    stacked = Surface.from_arrays(*_join(_square(0, 0, 0, size=10.0), _square(2, 2, 3, size=4.0)), name="stacked")
    quick, a, b = _analyse_both_ways(stacked)
    assert not quick and a == b and not a.projectable and a.hidden_area_fraction == pytest.approx(16 / 116, rel=0.05)
    # a closed box: its bottom lies under its top, so the quick test does not apply; the top skin is projectable
    box = trimesh.creation.box(extents=(6, 6, 2))
    quick, a, b = _analyse_both_ways(Surface.from_arrays(box.vertices, box.faces, name="box"))
    assert not quick and a == b and a.projectable


def test_single_cover_needs_a_tolerance_above_float32_rounding():
    # a 0.05 mm patch 1000 mm up: float32 heights round by 3e-5 mm, above the 1e-6 mm tolerance
    from tpath.projectability import single_cover
    from tpath.zmap import zmap

    far = Surface.from_function(lambda x, y: 1000 + 0.1 * x, (0, 0.05), (0, 0.05), 3, name="far")
    zm = zmap(far, 200.0, 0.0)
    assert zm._cover_count[3] == np.count_nonzero(zm.mask) > 0  # one face per centre...
    assert not single_cover(far, zm)  # ...but the second pass decides
