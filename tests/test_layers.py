"""The package's layers and the absence of circles (pyproject.toml's [tool.importlinter]), checked
with import-linter as .ci/run does, and shown to fail when a circle is brought back."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LINT = Path(sys.executable).parent / "lint-imports"

pytestmark = pytest.mark.skipif(not LINT.exists(), reason="import-linter is not installed (pip install -e '.[test]')")


def lint(root: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run([str(LINT), "--no-cache"], cwd=root, env=env, capture_output=True, text=True, timeout=300)


def test_the_contracts_are_kept():
    proc = lint(ROOT)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "2 kept, 0 broken" in proc.stdout


def test_every_module_of_the_package_is_in_a_layer():
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    (layers,) = [c["layers"] for c in config["contracts"] if c["type"] == "layers"]
    named = {m.strip() for layer in layers for m in layer.replace("|", ":").split(":")}
    package = ROOT / "viewer"
    modules = {f"viewer.{p.stem}" for p in package.glob("*.py") if p.stem != "__init__"}
    modules |= {f"viewer.{p.parent.name}" for p in package.glob("*/__init__.py")}
    assert modules - named == set(), "not in any layer: say where they sit (pyproject.toml, viewer/__init__.py)"


def _copy(tmp_path: Path) -> Path:
    shutil.copytree(ROOT / "viewer", tmp_path / "viewer", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def _append(path: Path, line: str) -> None:
    path.write_text(path.read_text() + "\n" + line + "\n")


def test_an_upward_import_breaks_the_layers(tmp_path):
    root = _copy(tmp_path)
    _append(root / "viewer" / "light.py", "import viewer.render.camera  # noqa")
    proc = lint(root)
    assert proc.returncode != 0
    assert "viewer.light is not allowed to import viewer.render" in proc.stdout


def test_a_circle_inside_a_layer_is_caught(tmp_path):
    root = _copy(tmp_path)  # two modules of the bake importing each other: the layers allow it, not the circles
    _append(root / "viewer" / "bake" / "gbuffer.py", "import viewer.bake.kernels  # noqa")
    _append(root / "viewer" / "bake" / "kernels.py", "import viewer.bake.gbuffer  # noqa")
    proc = lint(root)
    assert proc.returncode != 0
    assert "No cycles are allowed in viewer.bake" in proc.stdout
