"""What a scene file format declares: its name, the extensions it claims, its default up axis and
its loader. Each loader module lists its formats in ``SCENE_FORMATS`` (a tuple of SceneFormat);
viewer/scene/__init__.py gathers them into the one table that ``load_scene``, the ``--scene`` and
``--up`` help and the error messages are written from (as trimesh's exchange/load.py gathers each
exchange module's loaders)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

UP_AXES = ("y", "z")  # the file axes a SceneBuilder can turn into dynlight's +Z up


@dataclass(frozen=True)
class SceneFormat:
    name: str  # short and unique: "gltf", "obj"; loaders record it in the scene's options (the identity)
    label: str  # how help and messages name it: "glTF 2.0"
    extensions: tuple[str, ...]  # lower case, with the dot: (".gltf", ".glb")
    up: str  # the axis --up auto takes for it: one of UP_AXES
    load: Callable[[Path, str], object]  # (path, up axis) -> viewer.scene.model.SceneBuilder
    up_note: str = ""  # why that axis, for --up's help ("as its spec says"); "" where it is a guess

    def check(self) -> None:
        """ValueError unless the declaration is usable (raised at registration, not at a user's load)."""
        if not self.name or not self.label:
            raise ValueError(f"scene format {self!r}: name and label must be given")
        if not self.extensions or any(not e.startswith(".") or e != e.lower() or len(e) < 2 for e in self.extensions):
            raise ValueError(f"scene format {self.name!r}: extensions must be lower case with a dot, got "
                             f"{self.extensions!r}")
        if self.up not in UP_AXES:
            raise ValueError(f"scene format {self.name!r}: up must be one of {UP_AXES}, got {self.up!r}")
        if not callable(self.load):
            raise ValueError(f"scene format {self.name!r}: load must be callable")
