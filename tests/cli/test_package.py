"""The CLI package: one module per command, imports one way only (no circle), and
``tpath datasets`` from the package itself (a source checkout and an installed wheel)."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import tpath.cli
from tpath import example_surfaces
from tpath.surface import load

REPO = Path(__file__).resolve().parents[2]
CLI = REPO / "tpath" / "cli"
COMMANDS = ("plan", "run", "inspect", "compare", "gcode", "bench", "datasets")


def _cli_imports(path: Path) -> set[str]:
    """The tpath.cli modules a module of the package imports (relative or absolute)."""
    got: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1:  # from .x import y / from . import y
                if node.module:
                    got.add(node.module.split(".")[0])
                else:
                    got.update(a.name for a in node.names)
            elif node.level == 0 and node.module and node.module.startswith("tpath.cli"):
                got.add(node.module[len("tpath.cli."):].split(".")[0] or "__init__")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("tpath.cli"):
                    got.add(a.name[len("tpath.cli."):].split(".")[0] or "__init__")
    return got


def test_one_module_per_command_and_imports_run_one_way():
    names = {p.stem for p in CLI.glob("*.py")}
    assert names >= {"__init__", "__main__", "common", *COMMANDS}
    assert not list((REPO / "tpath").glob("cli_*.py"))
    assert _cli_imports(CLI / "common.py") == set()
    for name in names - {"__init__", "__main__", "common"}:
        assert _cli_imports(CLI / f"{name}.py") <= {"common"}, name
    assert _cli_imports(CLI / "__init__.py") == names - {"__init__", "__main__", "common"}
    commands = {c.name for c in tpath.cli.app.registered_commands}
    assert commands >= set(COMMANDS)


@pytest.mark.parametrize("name", ["common", *COMMANDS])
def test_each_module_imports_first_in_a_fresh_process(name):
    """With a circle, importing some module first would fail on a half-initialised one."""
    code = f"import tpath.cli.{name} as m, tpath.cli; assert tpath.cli.app.registered_commands; print(m.__name__)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == f"tpath.cli.{name}", r.stderr


def _check_datasets(out: Path) -> None:
    for name, build in example_surfaces.DATASETS.items():
        s, ref = load(out / f"{name}.stl"), build()
        assert s.n_faces == ref.n_faces and s.watertight == ref.watertight
        np.testing.assert_allclose(s.vertices[s.faces], ref.vertices[ref.faces], atol=1e-5)


def test_datasets_command_writes_every_example(tmp_path):
    out = tmp_path / "new" / "examples"  # made if missing
    res = CliRunner().invoke(tpath.cli.app, ["datasets", str(out)])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    n = len(example_surfaces.DATASETS)
    assert len(lines) == 2 * n
    assert lines[n:] == [str(out / f"{name}.stl") for name in example_surfaces.DATASETS]
    assert lines[0].startswith("convex.stl: 5000 triangles,") and "watertight False" in lines[0]
    _check_datasets(out)


@pytest.mark.slow
def test_datasets_from_an_installed_wheel(tmp_path):
    """Build the wheel from the package sources only (no datasets/ folder), install it into a
    folder of its own and run ``python -m tpath.cli datasets`` from there."""
    src = tmp_path / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("tpath", "kernels"):
        shutil.copytree(REPO / name, src / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path / "dist"), str(src)],
                           capture_output=True, text=True, timeout=600)
    if build.returncode != 0 and "setuptools" in build.stderr and "satisf" in build.stderr:
        pytest.skip(f"no build backend to build the wheel with: {build.stderr.strip().splitlines()[-1]}")
    assert build.returncode == 0, build.stderr
    (wheel,) = (tmp_path / "dist").glob("tpath-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    assert {f"tpath/cli/{c}.py" for c in COMMANDS} <= names and "tpath/example_surfaces.py" in names
    assert not any(n.startswith("datasets/") for n in names)
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:  # what `pip install --target` does for a pure wheel
        z.extractall(site)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = dict(os.environ, PYTHONPATH=str(site), TPATH_ARCH="cpu")
    code = "import tpath, sys; print(tpath.__file__); sys.argv = ['tpath', 'datasets', 'ex']; import tpath.cli; tpath.cli.main()"
    r = subprocess.run([sys.executable, "-c", code], cwd=work, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0] == str(site / "tpath" / "__init__.py")
    _check_datasets(work / "ex")
