"""The built-in scenes, made in code exactly as docs/formats.md lists them.

Units: metres, z up, right-handed. Triangles wind counter-clockwise seen from outside. Faces
that rest on the floor (the bottoms of boxes at z = 0) can never be seen or lit and are left
out, so they take no room in the lightmap atlas. ``export_builtin_scenes`` writes them as +Y-up
glTF files (``assets/scenes/*.glb``) that load back to the same triangles.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from viewer.errors import UserError
from viewer.scene.model import CameraHint, Material, ObjectInfo, Scene, SceneBuilder


@dataclass
class SceneObject:
    """One object of a built-in scene: a mesh with one colour."""

    name: str
    positions: np.ndarray  # (V, 3) float32, metres
    faces: np.ndarray  # (F, 3) int32, counter-clockwise from outside
    normals: np.ndarray  # (V, 3) float32, unit
    albedo: tuple[float, float, float]  # linear reflectance in [0, 1]


# --- building blocks --------------------------------------------------------------------

def _quad(a, b, c, d):
    """Four corners counter-clockwise seen from the front -> (4, 3) corners, 2 faces."""
    return [a, b, c, d]


def box_object(name, lo, hi, albedo, drop_bottom=True) -> SceneObject:
    """Axis-aligned box [lo, hi]; flat-shaded (corners not shared between faces)."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    quads = [
        _quad((x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)),  # +x
        _quad((x0, y1, z0), (x0, y0, z0), (x0, y0, z1), (x0, y1, z1)),  # -x
        _quad((x1, y1, z0), (x0, y1, z0), (x0, y1, z1), (x1, y1, z1)),  # +y
        _quad((x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)),  # -y
        _quad((x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)),  # +z
    ]
    if not drop_bottom:
        quads.append(_quad((x0, y1, z0), (x1, y1, z0), (x1, y0, z0), (x0, y0, z0)))  # -z
    return _object_from_quads(name, quads, albedo)


def _object_from_quads(name, quads, albedo) -> SceneObject:
    positions = np.asarray(quads, dtype=np.float32).reshape(-1, 3)
    base = np.arange(len(quads), dtype=np.int32)[:, None] * 4
    faces = (base[:, None, :] + np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)[None]).reshape(-1, 3)
    normals = np.zeros_like(positions)
    for q in range(len(quads)):
        p = positions[4 * q:4 * q + 4].astype(np.float64)
        n = np.cross(p[1] - p[0], p[2] - p[0])
        normals[4 * q:4 * q + 4] = n / np.linalg.norm(n)
    return SceneObject(name, positions, faces, normals, tuple(float(a) for a in albedo))


def floor_object(albedo=(0.70, 0.70, 0.68)) -> SceneObject:
    """The floor of both built-in scenes: one upward quad over [-5, 5]^2 at z = 0."""
    return _object_from_quads("floor", [_quad((-5, -5, 0), (5, -5, 0), (5, 5, 0), (-5, 5, 0))], albedo)


def thesis_room_objects() -> list[SceneObject]:
    """The thesis's Fig. 4.1: a floor, two walls and a cube (docs/formats.md table)."""
    return [
        floor_object(),
        box_object("cube", (-1, -1, 0), (1, 1, 2), (0.80, 0.32, 0.25)),
        box_object("west-wall", (-5.2, -5, 0), (-5, 5, 3), (0.85, 0.82, 0.75)),
        box_object("north-wall", (-5.2, 5, 0), (5, 5.2, 3), (0.85, 0.82, 0.75)),
    ]


def five_cubes_objects() -> list[SceneObject]:
    """The thesis's Fig. 3.1: the floor, the central cube and four cubes of edge 0.8."""
    objects = [floor_object(), box_object("cube", (-1, -1, 0), (1, 1, 2), (0.80, 0.32, 0.25))]
    colours = [(0.30, 0.55, 0.80), (0.35, 0.70, 0.35), (0.85, 0.75, 0.30), (0.65, 0.40, 0.75)]
    centres = [(0, 3.5), (0, -3.5), (3.5, 0), (-3.5, 0)]
    names = ["cube-north", "cube-south", "cube-east", "cube-west"]
    for name, (cx, cy), colour in zip(names, centres, colours):
        objects.append(box_object(name, (cx - 0.4, cy - 0.4, 0), (cx + 0.4, cy + 0.4, 0.8), colour))
    return objects


BUILTIN_SCENES = {
    "thesis-room": thesis_room_objects,
    "five-cubes": five_cubes_objects,
}
DEFAULT_SCENE = "thesis-room"


# The opening view of the built-in scenes: from the south-south-west, both walls, the cube and
# its shadow in view (metres, degrees).
BUILTIN_VIEW = CameraHint(target=(0.0, 0.0, 0.8), distance=16.0, yaw_deg=-110.0, pitch_deg=38.0)


def scene_from_objects(name: str, objects: list[SceneObject], source: str, view: CameraHint | None = None) -> Scene:
    """A Scene of objects that each have one colour (one material per object)."""
    builder = SceneBuilder(name, source, up="z", options={"format": "builtin", "name": name})
    builder.view = view
    for obj in objects:
        index = builder.add_object(ObjectInfo(name=obj.name, mesh=obj.name))
        material = builder.add_material(Material(name=obj.name, base_color=(*obj.albedo, 1.0)))
        builder.add_triangles(index, material, obj.positions, obj.faces, obj.normals)
    return builder.build()


def builtin_scene(name: str) -> Scene:
    try:
        make = BUILTIN_SCENES[name]
    except KeyError:
        raise UserError(
            f"unknown scene {name!r}: use one of {', '.join(BUILTIN_SCENES)} or a path to a glTF/OBJ/PLY file"
        ) from None
    return scene_from_objects(name, make(), source=f"builtin:{name}", view=BUILTIN_VIEW)


def export_builtin_scenes(out_dir: Path) -> list[Path]:
    """Write every built-in scene as ``<name>.glb`` (+Y up, glTF 2.0) into ``out_dir`` (atomically)."""
    from viewer import __version__
    from viewer.assets import atomic_write_bytes
    from viewer.scene.gltf import write_glb

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, make in BUILTIN_SCENES.items():
        blob = write_glb([(o.name, o.positions, o.faces, o.normals, o.albedo) for o in make()],
                         generator=f"dynlight {__version__} export-scenes")
        target = out_dir / f"{name}.glb"
        atomic_write_bytes(target, blob)
        written.append(target)
    return written
