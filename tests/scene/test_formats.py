"""The table of scene file formats: what it holds, what it derives, and that a new format is one
module plus its registration (a throwaway one here)."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

import viewer.scene as scene_pkg
from viewer.errors import UserError
from viewer.scene import (FORMAT_MODULES, SCENE_FORMATS, UP_CHOICES, describe_formats, describe_scenes, describe_up,
                          format_for, load_scene, register_format)
from viewer.scene.format import UP_AXES, SceneFormat
from viewer.scene.model import Material, ObjectInfo, SceneBuilder


def test_the_table_is_gathered_from_every_loader_module():
    declared = [f for m in FORMAT_MODULES for f in __import__(f"viewer.scene.{m}", fromlist=["x"]).SCENE_FORMATS]
    assert list(SCENE_FORMATS.values()) == declared
    assert {f.name: f.extensions for f in declared} == {"gltf": (".gltf", ".glb"), "obj": (".obj",),
                                                         "ply": (".ply",)}
    assert {f.name: f.up for f in declared} == {"gltf": "y", "obj": "z", "ply": "z"}  # glTF spec 3.4; no convention
    extensions = [e for f in declared for e in f.extensions]
    assert len(extensions) == len(set(extensions))
    assert format_for("level.GLB").name == "gltf" and format_for("a/b.Ply").name == "ply"
    assert format_for("model.stl") is None and format_for("noext") is None
    assert UP_CHOICES == ("auto", *UP_AXES)


def test_what_is_written_from_the_table():
    for fmt in SCENE_FORMATS.values():
        for text in (describe_formats(), describe_scenes()):
            assert fmt.label in text and all(e in text for e in fmt.extensions), (fmt.name, text)
        assert f"{fmt.label}" in describe_up()
    assert describe_up().startswith("auto (glTF 2.0: y, as its spec says; OBJ, PLY: z)")
    assert "thesis-room" in describe_scenes() and "five-cubes" in describe_scenes()


def test_unsupported_and_unknown_name_every_format(tmp_path):
    stl = tmp_path / "x.stl"
    stl.write_text("solid x\nendsolid x\n")
    with pytest.raises(UserError, match="unsupported type") as exc:
        load_scene(str(stl))
    assert all(e in str(exc.value) for f in SCENE_FORMATS.values() for e in f.extensions)
    with pytest.raises(UserError, match="unknown scene") as exc:
        load_scene("no-such-scene")
    assert all(f.label in str(exc.value) for f in SCENE_FORMATS.values()) and "thesis-room" in str(exc.value)


def test_up_auto_is_the_format_s_own_axis(tmp_path):
    obj = tmp_path / "tri.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    auto, z, y = (load_scene(str(obj), up=u) for u in ("auto", "z", "y"))
    assert np.array_equal(auto.positions, z.positions) and auto.identity == z.identity
    assert not np.array_equal(auto.positions, y.positions)  # y up turns (0, 1, 0) into (0, 0, 1)
    assert y.positions[:, 2].max() == pytest.approx(1.0)


def _load_tri(path, up):
    """A throwaway format: one triangle per line, nine numbers (x y z of each corner)."""
    rows = np.loadtxt(path, ndmin=2).reshape(-1, 3, 3)
    if up == "y":
        rows = rows[..., [0, 2, 1]] * np.array([1.0, -1.0, 1.0])
    builder = SceneBuilder(path.stem, f"file:{path.resolve()}", up=up, options={"format": "tri", "up": up},
                           missing_normals="flat")
    obj = builder.add_object(ObjectInfo(name="tris", mesh="tris"))
    material = builder.add_material(Material(name="grey", base_color=(0.5, 0.5, 0.5, 1.0)))
    builder.add_triangles(obj, material, rows.reshape(-1, 3), np.arange(rows.shape[0] * 3).reshape(-1, 3))
    return builder


@pytest.fixture
def tri_format(monkeypatch):
    """The ``tri`` format as a module of its own declaring SCENE_FORMATS, registered as the package
    registers each of FORMAT_MODULES; gone again after the test."""
    module = types.ModuleType("viewer.scene.trifile")
    module.SCENE_FORMATS = (SceneFormat("tri", "TRI", (".tri",), up="y", load=_load_tri),)
    monkeypatch.setitem(sys.modules, "viewer.scene.trifile", module)
    monkeypatch.setattr(scene_pkg, "SCENE_FORMATS", dict(SCENE_FORMATS))
    scene_pkg.register_modules(["trifile"])  # what the package does at import for each of FORMAT_MODULES
    return module.SCENE_FORMATS[0]


def test_a_new_format_is_one_module_and_its_registration(tri_format, tmp_path):
    path = tmp_path / "plane.TRI"
    path.write_text("0 0 0  1 0 0  0 0 1\n")
    scene = load_scene(str(path))  # up auto: the format's y
    assert scene.positions.shape == (3, 3) and scene.positions[:, 1].min() == pytest.approx(-1.0)
    assert np.array_equal(load_scene(str(path), up="z").positions[:, 2], [0.0, 0.0, 1.0])
    assert "TRI (.tri)" in describe_formats() and "TRI: y" in describe_up()
    (tmp_path / "x.stl").write_text("solid x\nendsolid x\n")
    with pytest.raises(UserError, match=r"unsupported type .*TRI \(\.tri\)"):
        load_scene(str(tmp_path / "x.stl"))


def test_registration_refuses_a_bad_declaration(tri_format):
    load = tri_format.load
    for bad, message in ((SceneFormat("tri", "X", (".xx",), "z", load), "taken"),
                         (SceneFormat("tri2", "X", (".glb",), "z", load), "already read as 'gltf'"),
                         (SceneFormat("tri3", "X", (".xx",), "x", load), "up must be"),
                         (SceneFormat("tri4", "X", ("xx",), "z", load), "extensions"),
                         (SceneFormat("tri5", "X", (".XX",), "z", load), "extensions"),
                         (SceneFormat("tri6", "X", (".xx",), "z", None), "callable")):
        with pytest.raises(ValueError, match=message):
            register_format(bad)
