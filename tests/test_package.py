"""The wheel ships shaders/ and assets/, and an installed package finds them."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    pytest.importorskip("hatchling")
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                           "--quiet", "-w", str(out), str(ROOT)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    (path,) = out.glob("dynlight-*.whl")
    return path


def test_wheel_contains_package_data(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "viewer/cli/__init__.py" in names and "viewer/cli/shot.py" in names  # the command line, a package
    assert "viewer/shaders/include/srgb.glsl" in names
    assert "viewer/assets/scenes/thesis-room.glb" in names
    assert "viewer/assets/scenes/five-cubes.glb" in names
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    assert "dynlight = viewer.cli:main" in zipfile.ZipFile(wheel).read(entry_points).decode()


def test_unpacked_wheel_finds_its_resources(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = ("from viewer.resources import shader_dir, asset_dir; from viewer.scene import load_scene;"
            "print(shader_dir()); print(asset_dir());"
            "print(len(load_scene(str(asset_dir() / 'scenes' / 'thesis-room.glb')).faces))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                          env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}, timeout=120)
    assert proc.returncode == 0, proc.stderr
    shaders, assets, faces = proc.stdout.split()
    assert Path(shaders) == site / "viewer" / "shaders"
    assert Path(assets) == site / "viewer" / "assets"
    assert int(faces) == 32
