"""Scenes: where they come from (built-in, glTF 2.0, OBJ, PLY) and what they hold (model.py).

``load_scene(spec)`` takes a built-in scene's name or a path. glTF is +Y up (spec 3.4) and is
turned to dynlight's +Z up, (x, y, z) -> (x, -z, y); OBJ and PLY have no convention, so ``up``
says which of their axes is up (default z).
"""

from __future__ import annotations

import sys
from pathlib import Path

from viewer.errors import UserError
from viewer.scene.builtin import (BUILTIN_SCENES, BUILTIN_VIEW, DEFAULT_SCENE, SceneObject, box_object,  # noqa: F401
                                  builtin_scene, export_builtin_scenes, floor_object, scene_from_objects)
from viewer.scene.model import (LIGHTMAP_SCALE_RANGE, LOADER_VERSION, CameraHint, LoadReport, Material,  # noqa: F401
                                ObjectInfo, Scene, SceneBuilder, SceneImage, TextureRef, subdivide)

SCENE_FORMATS = {".gltf": "gltf", ".glb": "gltf", ".obj": "obj", ".ply": "ply"}
UP_CHOICES = ("auto", "y", "z")


def _stderr(text: str) -> None:
    print(f"dynlight: warning: {text}", file=sys.stderr)


def load_scene(spec: str, up: str = "auto", warn=_stderr) -> Scene:
    """A built-in scene name, or a glTF (.gltf, .glb), OBJ or PLY file.

    ``up``: "auto" (glTF: y, as its spec says; OBJ/PLY: z), "y" or "z": the file's up axis.
    What cleaning dropped and any unreadable texture goes to ``warn``, one line each.
    """
    if up not in UP_CHOICES:
        raise UserError(f"--up must be one of {', '.join(UP_CHOICES)}, got {up!r}")
    if spec in BUILTIN_SCENES:
        return builtin_scene(spec)
    path = Path(spec)
    looks_like_path = path.suffix != "" or "/" in spec or "\\" in spec
    if not looks_like_path:
        return builtin_scene(spec)  # raises the "unknown scene" error
    if not path.is_file():
        raise UserError(f"scene file not found: {spec}")
    kind = SCENE_FORMATS.get(path.suffix.lower())
    if kind is None:
        raise UserError(f"scene file {spec} has an unsupported type {path.suffix!r}: dynlight reads glTF 2.0 "
                        "(.gltf, .glb), OBJ (.obj) and PLY (.ply)")
    axis = ("y" if kind == "gltf" else "z") if up == "auto" else up
    if kind == "gltf":
        from viewer.scene.gltf import load_gltf

        builder = load_gltf(path, up=axis)
    else:
        from viewer.scene.meshfile import load_mesh_file

        builder = load_mesh_file(path, up=axis)
    scene = builder.build()
    for line in scene.report.lines(path.name):
        warn(line)
    return scene
