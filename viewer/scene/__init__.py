"""Scenes: where they come from (the built-in scenes, scene files) and what they hold (model.py).

``load_scene(spec)`` takes a built-in scene's name or a path. The file formats are a table:
each loader module (``FORMAT_MODULES``) declares its formats in ``SCENE_FORMATS``
(viewer/scene/format.py: the extensions it claims, its default up axis, its loader), gathered
here into ``SCENE_FORMATS`` by name; the command line's ``--scene`` and ``--up`` help and the
messages below are written from it. A new format is one new module plus its name in
``FORMAT_MODULES``. glTF is +Y up (spec 3.4) and is turned to dynlight's +Z up,
(x, y, z) -> (x, -z, y); OBJ and PLY have no convention, so ``up`` says which of their axes is
up (default z).
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

from viewer.errors import UserError
from viewer.scene.builtin import (BUILTIN_SCENES, BUILTIN_VIEW, DEFAULT_SCENE, SceneObject, box_object,  # noqa: F401
                                  builtin_scene, export_builtin_scenes, floor_object, scene_from_objects)
from viewer.scene.format import UP_AXES, SceneFormat
from viewer.scene.model import (LIGHTMAP_SCALE_RANGE, LOADER_VERSION, CameraHint, LoadReport, Material,  # noqa: F401
                                ObjectInfo, Scene, SceneBuilder, SceneImage, TextureRef, subdivide)

FORMAT_MODULES = ("gltf", "meshfile")  # viewer/scene/<module>.py, each with SCENE_FORMATS
UP_CHOICES = ("auto", *UP_AXES)  # --up: auto takes the format's own axis

SCENE_FORMATS: dict[str, SceneFormat] = {}


def register_format(fmt: SceneFormat) -> SceneFormat:
    """Add ``fmt`` to SCENE_FORMATS (its name and its extensions must be new; ValueError)."""
    fmt.check()
    if fmt.name in SCENE_FORMATS:
        raise ValueError(f"scene format name {fmt.name!r} is taken")
    for other in SCENE_FORMATS.values():
        shared = set(fmt.extensions) & set(other.extensions)
        if shared:
            raise ValueError(f"scene format {fmt.name!r}: {', '.join(sorted(shared))} already read as {other.name!r}")
    SCENE_FORMATS[fmt.name] = fmt
    return fmt


def register_modules(modules) -> None:
    """Register the SCENE_FORMATS of each loader module named (viewer.scene.<name>)."""
    for module in modules:
        for fmt in importlib.import_module(f"viewer.scene.{module}").SCENE_FORMATS:
            register_format(fmt)


register_modules(FORMAT_MODULES)


def format_for(path: Path) -> SceneFormat | None:
    """The format that claims ``path``'s extension (case-insensitive), or None."""
    suffix = Path(path).suffix.lower()
    return next((f for f in SCENE_FORMATS.values() if suffix in f.extensions), None)


def _join(items: list[str], word: str) -> str:
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} {word} {items[-1]}"


def describe_formats(word: str = "or", extensions: bool = True) -> str:
    """The formats in words: 'glTF 2.0 (.gltf, .glb), OBJ (.obj) or PLY (.ply)'."""
    return _join([f"{f.label} ({', '.join(f.extensions)})" if extensions else f.label
                  for f in SCENE_FORMATS.values()], word)


def describe_up() -> str:
    """--up's choices in words: 'auto (glTF 2.0: y, as its spec says; OBJ, PLY: z), y or z'."""
    parts = []
    for axis in UP_AXES:
        formats = [f for f in SCENE_FORMATS.values() if f.up == axis]
        if formats:
            notes = sorted({f.up_note for f in formats if f.up_note})
            parts.append(f"{', '.join(f.label for f in formats)}: {axis}" + "".join(f", {n}" for n in notes))
    return f"auto ({'; '.join(parts)}), " + _join(list(UP_AXES), "or")


def describe_scenes() -> str:
    """--scene's values in words: the built-in scenes, then the file formats."""
    return f"built-in scene ({', '.join(BUILTIN_SCENES)}) or a {describe_formats()} file"


def _stderr(text: str) -> None:
    print(f"dynlight: warning: {text}", file=sys.stderr)


def load_scene(spec: str, up: str = "auto", warn=_stderr) -> Scene:
    """A built-in scene name, or a file of one of SCENE_FORMATS.

    ``up``: "auto" (the format's own axis, SceneFormat.up), or one of UP_AXES: the file's up axis.
    What cleaning dropped and any unreadable texture goes to ``warn``, one line each.
    """
    if up not in UP_CHOICES:
        raise UserError(f"--up must be one of {', '.join(UP_CHOICES)}, got {up!r}")
    if spec in BUILTIN_SCENES:
        return builtin_scene(spec)
    path = Path(spec)
    looks_like_path = path.suffix != "" or "/" in spec or "\\" in spec
    if not looks_like_path:
        raise UserError(f"unknown scene {spec!r}: use one of {', '.join(BUILTIN_SCENES)} or a path to a "
                        f"{describe_formats(extensions=False)} file")
    if not path.is_file():
        raise UserError(f"scene file not found: {spec}")
    fmt = format_for(path)
    if fmt is None:
        raise UserError(f"scene file {spec} has an unsupported type {path.suffix!r}: dynlight reads "
                        f"{describe_formats('and')}")
    builder = fmt.load(path, fmt.up if up == "auto" else up)
    scene = builder.build()
    for line in scene.report.lines(path.name):
        warn(line)
    return scene
