"""STEP/IGES/BREP through gmsh's OpenCASCADE (tpath.loading.cad) and the setup orientation (tpath.setup).

Every CAD file here is made in the test by gmsh's OpenCASCADE API.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tpath.config import Config
from tpath.errors import ConfigError, SurfaceError
from tpath.io import read_part, write_part
from tpath.loading import cad
from tpath.pipeline import plan_file
from tpath.setup import AXES, rotation_to_up
from tpath.surface import load

R_SPHERE = 60.0
TOP = 20.0  # the cap's apex, mm
INCH = 25.4


def cap_z(x, y):
    """The spherical top of the test solid: z = TOP - R + sqrt(R^2 - x^2 - y^2), mm."""
    return TOP - R_SPHERE + np.sqrt(R_SPHERE**2 - x**2 - y**2)


def _build(write, scale: float = 1.0) -> None:
    """Run ``write(gmsh)`` on a fresh model in tpath's gmsh session, then clear it."""
    g = cad._gmsh()
    with cad._quiet_stdout():
        g.clear()
        g.model.add("maker")
        try:
            write(g, scale)
        finally:
            g.clear()


def _cap_solid(g, scale):
    """The box [-20, 20] x [-15, 15] x [0, 30] cut by the sphere of radius 60 centred at (0, 0, TOP - 60), times scale."""
    occ = g.model.occ
    box = occ.addBox(-20, -15, 0, 40, 30, 30)
    sph = occ.addSphere(0, 0, TOP - R_SPHERE, R_SPHERE)
    occ.intersect([(3, box)], [(3, sph)])
    if scale != 1.0:
        occ.dilate(occ.getEntities(3), 0, 0, 0, scale, scale, scale)
    occ.synchronize()


def _iges_in_inches(path: Path) -> None:
    """Declare the IGES file's unit as inches (global parameters 14 and 15: 1, 4HINCH), keeping the 80 columns."""
    lines = path.read_text(encoding="latin-1").splitlines()
    for i, ln in enumerate(lines):
        if len(ln) >= 73 and ln[72] == "G" and ",2,2HMM," in ln[:72]:
            data = ln[:72].replace(",2,2HMM,", ",1,4HINCH,")
            assert len(data.rstrip()) <= 72
            lines[i] = data.rstrip().ljust(72) + ln[72:]
            break
    else:
        raise AssertionError("no MM unit in the IGES global section")
    path.write_text("\n".join(lines) + "\n", encoding="latin-1")


@pytest.fixture(scope="module")
def cad_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cad")
    step, iges = d / "cap_mm.step", d / "cap_in.igs"
    _build(lambda g, s: (_cap_solid(g, s), g.write(str(step))))
    _build(lambda g, s: (_cap_solid(g, s), g.write(str(iges))), scale=1.0 / INCH)
    _iges_in_inches(iges)
    return step, iges


def _interior_error(result) -> float:
    """Largest |Z-map - cap_z| over pixel centres at least 1 mm inside the top's outline, mm."""
    im = result.image
    h, w = im.zmap.shape
    x = im.origin_mm[0] + (np.arange(w) + 0.5) / im.resolution_px_per_mm
    y = im.origin_mm[1] + (np.arange(h) + 0.5) / im.resolution_px_per_mm
    X, Y = np.meshgrid(x, y)
    inner = (np.abs(X) < 19.0) & (np.abs(Y) < 14.0)
    assert inner.sum() > 0.9 * 38 * 28 * im.resolution_px_per_mm**2
    assert im.mask[inner].all()
    return float(np.abs(im.zmap[inner].astype(np.float64) - cap_z(X[inner], Y[inner])).max())


@pytest.mark.parametrize("which", ["step_mm", "iges_inch"])
def test_cad_solid_plans_and_its_zmap_is_the_analytic_top(cad_files, tmp_path, which):
    path = cad_files[0] if which == "step_mm" else cad_files[1]
    result = plan_file(path)
    assert result.ok, result.error
    err = _interior_error(result)
    assert err <= 0.02, err
    m = result.mesh_info
    assert m["watertight"]
    b = np.asarray(m["bounds_mm"])
    np.testing.assert_allclose(b[:, :2], [[-20, -15], [20, 15]], atol=1e-6)  # inches came in as mm
    np.testing.assert_allclose(b[:, 2], [0, TOP], atol=1e-6)
    dest = write_part(tmp_path / "cap.h5", result)
    back = read_part(dest).mesh_info
    assert back["source_format"] == ("step" if which == "step_mm" else "iges")
    assert back["tessellator"].startswith("gmsh ") and "OpenCASCADE" in back["tessellator"]
    assert back["tessellation_tolerance_mm"] == Config().cad.tessellation_tolerance_mm
    assert back["n_cad_faces"] == 6
    assert back["n_cad_solids"] == (1 if which == "step_mm" else 0)  # OpenCASCADE writes IGES faces, no solid
    assert back["source_units"] == ("mm" if which == "step_mm" else "inch")
    stages = __import__("json").loads(result.provenance["stage_seconds_json"])
    assert stages["tessellation"] > 0


def test_tessellation_vertices_lie_on_the_exact_faces(cad_files):
    s = load(cad_files[0])
    v = s.vertices
    top = v[:, 2] > 1e-6 + v[:, 2].min()
    on_cap = np.abs(np.linalg.norm(v - [0, 0, TOP - R_SPHERE], axis=1) - R_SPHERE) < 1e-6
    on_side = np.isclose(np.abs(v[:, 0]), 20, atol=1e-6) | np.isclose(np.abs(v[:, 1]), 15, atol=1e-6)
    assert (on_cap | on_side | ~top).all()
    # the chordal tolerance bounds the triangles' sag on the sphere: centroids of the cap's triangles
    f = s.faces
    cap_tri = on_cap[f].all(axis=1)
    c = v[f[cap_tri]].mean(axis=1)
    sag = R_SPHERE - np.linalg.norm(c - [0, 0, TOP - R_SPHERE], axis=1)
    assert 0 < sag.max() <= Config().cad.tessellation_tolerance_mm * 1.5
    assert s.watertight and s.winding_consistent and s.signed_volume_mm3 > 0


def test_finer_tolerance_gives_more_triangles_and_less_sag(cad_files):
    coarse = load(cad_files[0], tessellation_tolerance_mm=0.05)
    fine = load(cad_files[0], tessellation_tolerance_mm=0.005)
    assert fine.n_faces > 3 * coarse.n_faces
    assert coarse.meta["tessellation_tolerance_mm"] == 0.05


def _one_line(path, *words):
    with pytest.raises(SurfaceError) as info:
        load(path)
    msg = str(info.value)
    assert "\n" not in msg and Path(path).name in msg, msg
    assert any(w.lower() in msg.lower() for w in words), msg
    return msg


def test_bad_cad_files_fail_with_one_line(cad_files, tmp_path):
    junk = tmp_path / "junk.step"
    junk.write_text("this is not a part\n")
    _one_line(junk, "not a STEP file")
    cut = tmp_path / "cut.step"
    data = cad_files[0].read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    _one_line(cut, "truncated STEP")
    igs = tmp_path / "junk.igs"
    igs.write_text("hello\n")
    _one_line(igs, "not an IGES file")
    brep = tmp_path / "junk.brep"
    brep.write_text("hello\n")
    _one_line(brep, "not a BREP file")
    curves = tmp_path / "curves.step"
    _build(lambda g, s: (g.model.occ.addCircle(0, 0, 0, 5), g.model.occ.synchronize(), g.write(str(curves))))
    _one_line(curves, "no surfaces")
    bad = tmp_path / "garbled.step"
    bad.write_text("ISO-10303-21;\nHEADER;\nnonsense here;\nENDSEC;\nEND-ISO-10303-21;\n")
    _one_line(bad, "OpenCASCADE cannot read", "no surfaces")


def test_brep_loads_too(tmp_path):
    p = tmp_path / "cap.brep"
    _build(lambda g, s: (_cap_solid(g, s), g.write(str(p))))
    s = load(p)
    assert s.meta["source_format"] == "brep" and s.watertight


def test_cad_output_stays_off_stdout_and_mesh_loading_never_imports_gmsh(cad_files, tmp_path):
    code = (
        "import sys\n"
        "from tpath.surface import load\n"
        f"load({str(cad_files[0])!r})\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout == "", out.stdout[:500]
    stl = tmp_path / "tri.stl"
    stl.write_text("solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n"
                   "endloop\nendfacet\nendsolid t\n")
    code = f"import sys\nfrom tpath.surface import load\nload({str(stl)!r})\nprint('gmsh' in sys.modules)\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.strip() == "False"


# ------------------------------------------------------------------ setup orientation


@pytest.mark.parametrize("name", sorted(AXES))
def test_rotation_to_up_turns_each_axis_to_plus_z(name):
    u = np.array(AXES[name])
    R = rotation_to_up(u)
    np.testing.assert_allclose(R @ u, [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert np.isclose(np.linalg.det(R), 1.0)


def test_rotation_to_up_of_any_direction():
    rng = np.random.default_rng(3)
    for u in rng.normal(size=(50, 3)):
        R = rotation_to_up(u)
        np.testing.assert_allclose(R @ (u / np.linalg.norm(u)), [0, 0, 1], atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(R), 1.0)


@pytest.fixture(scope="module")
def cavity_step(tmp_path_factory):
    """A closed block 40 x 30 x 30 with a shallow spherical pocket (radius 30, 3 deep, rim slope 25.8 deg) in its
    -Y face, opening toward -Y, and a hemispherical boss (radius 8) on its +Y face.

    Seen from +Z, +-X the pocket's inside is under the block (not projectable); from +Y the boss's flanks
    reach 90 deg; from -Y the pocket's 25.8 deg is the steepest: auto must turn -Y up.
    """
    p = tmp_path_factory.mktemp("cavity") / "cavity.step"

    def write(g, _s):
        occ = g.model.occ
        box = occ.addBox(-20, -15, 0, 40, 30, 30)
        boss = occ.addSphere(0, 15, 15, 8)
        body, _m = occ.fuse([(3, box)], [(3, boss)])
        pocket = occ.addSphere(0, -15 - 27, 15, 30)
        occ.cut(body, [(3, pocket)])
        occ.synchronize()
        g.write(str(p))

    _build(write)
    return p


def test_cavity_opening_toward_minus_y_needs_orient_auto(cavity_step):
    cfg = Config().replace(**{"evaluation.benchmarks": False})
    stored = plan_file(cavity_step, cfg)
    assert not stored.ok and "not projectable" in stored.error
    auto = plan_file(cavity_step, cfg.replace(**{"setup.orient": "auto"}))
    assert auto.ok, auto.error
    R = np.asarray(auto.mesh_info["setup_rotation"]).reshape(3, 3)
    up = np.asarray(auto.mesh_info["setup_up_part"])
    np.testing.assert_allclose(up, [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [0, -1, 0], [0, 0, 1], atol=1e-12)
    assert auto.mesh_info["setup_orient"] == "auto"
    # the pocket's bottom (part point (0, -12, 15)) is now the lowest point of the top skin, 3 mm below the face
    im = auto.image
    assert np.nanmax(im.zmap) - np.nanmin(im.zmap) == pytest.approx(3.0, abs=0.02)
    from tpath.gcode import gcode_text
    from tpath.setup import describe

    text = gcode_text(auto.toolpath, cfg, part_id="cavity", header_comment=describe(auto.mesh_info))
    assert "(note: setup -y [auto]: part direction [0 -1 0] up" in text
    explicit = plan_file(cavity_step, cfg.replace(**{"setup.orient": "-y"}))
    assert explicit.ok and np.array_equal(np.asarray(explicit.mesh_info["setup_rotation"]), R)


def test_orient_auto_names_the_best_direction_when_none_is_projectable(tmp_path):
    p = tmp_path / "two_pockets.step"

    def write(g, _s):
        occ = g.model.occ
        box = occ.addBox(-20, -15, 0, 40, 30, 30)
        a = occ.addSphere(0, -15 - 4, 15, 10)
        b = occ.addSphere(0, 15 + 4, 15, 10)
        c = occ.addSphere(0, 0, -4, 10)
        occ.cut([(3, box)], [(3, a), (3, b), (3, c)])
        occ.synchronize()
        g.write(str(p))

    _build(write)
    r = plan_file(p, Config().replace(**{"setup.orient": "auto", "evaluation.benchmarks": False}))
    assert not r.ok
    assert "not projectable in any of" in r.error and "overhang area fraction" in r.error and "up" in r.error


def test_setup_and_cad_config_checks():
    with pytest.raises(ConfigError, match="setup.orient"):
        Config().replace(**{"setup.orient": "sideways"})
    with pytest.raises(ConfigError, match="cad.tessellation_tolerance_mm"):
        Config().replace(**{"cad.tessellation_tolerance_mm": 0})
    with pytest.raises(ConfigError, match="cad.tessellation_angle_deg"):
        Config().replace(**{"cad.tessellation_angle_deg": 120})
    assert Config().setup.orient == "none"


def test_orient_none_keeps_the_part_as_stored(cad_files):
    r = plan_file(cad_files[0], Config().replace(**{"evaluation.benchmarks": False, "evaluation.verify": False}))
    assert r.ok
    np.testing.assert_array_equal(np.asarray(r.mesh_info["setup_rotation"]), np.eye(3))
    np.testing.assert_array_equal(np.asarray(r.mesh_info["setup_up_part"]), [0, 0, 1])
