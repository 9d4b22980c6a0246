"""Scenes: triangles, per-vertex normals, per-object albedo.

Built-in scenes are made in code exactly as SPEC.md lists them; ``export_builtin_scenes``
writes them as small glTF (.glb) files under ``assets/scenes/``. Any glTF/OBJ/PLY/... file
that trimesh reads loads through :func:`load_scene`.

Units: metres, z up, right-handed. Triangles wind counter-clockwise seen from outside.
Faces that rest on the floor (the bottoms of boxes at z = 0) can never be seen or lit and
are left out, so they take no room in the lightmap atlas.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from viewer.errors import UserError

BUILTIN_SCENE_VERSION = 1  # bump when a built-in scene's geometry changes (cache key)


@dataclass
class SceneObject:
    name: str
    positions: np.ndarray  # (V, 3) float32, metres
    faces: np.ndarray  # (F, 3) int32, counter-clockwise from outside
    normals: np.ndarray  # (V, 3) float32, unit
    albedo: tuple[float, float, float]  # linear reflectance in [0, 1]


@dataclass
class Scene:
    """All objects of a scene merged into one triangle list.

    positions (V, 3) float32; faces (F, 3) int32; normals (V, 3) float32 unit;
    face_object (F,) int32 index into ``object_names`` / ``albedo``; albedo (O, 3) float32.
    ``source`` identifies the geometry for cache keys (built-in name + version, or the
    SHA-256 of the file's bytes).
    """

    name: str
    positions: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    face_object: np.ndarray
    object_names: list[str]
    albedo: np.ndarray
    source: str = field(default="")

    @property
    def triangles(self) -> np.ndarray:
        """(F, 3, 3) float64 corner positions."""
        return self.positions[self.faces].astype(np.float64)

    @property
    def face_normals(self) -> np.ndarray:
        """(F, 3) float64 unit geometric normals (from the winding)."""
        t = self.triangles
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return n / np.maximum(length, 1e-30)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float64: min and max corner."""
        p = self.positions.astype(np.float64)
        return np.stack([p.min(axis=0), p.max(axis=0)])

    @property
    def diagonal(self) -> float:
        b = self.bounds
        return float(np.linalg.norm(b[1] - b[0]))

    def object_faces(self, name: str) -> np.ndarray:
        """Indices of the faces of object ``name``."""
        return np.flatnonzero(self.face_object == self.object_names.index(name))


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
    """The thesis's Fig. 4.1: a floor, two walls and a cube (SPEC.md table)."""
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


def merge_objects(name: str, objects: list[SceneObject], source: str) -> Scene:
    positions, faces, normals, face_object = [], [], [], []
    offset = 0
    for index, obj in enumerate(objects):
        positions.append(obj.positions)
        normals.append(obj.normals)
        faces.append(obj.faces + offset)
        face_object.append(np.full(len(obj.faces), index, dtype=np.int32))
        offset += len(obj.positions)
    if not objects or offset == 0:
        raise UserError(f"scene {name!r} has no triangles")
    return Scene(
        name=name,
        positions=np.concatenate(positions).astype(np.float32),
        faces=np.concatenate(faces).astype(np.int32),
        normals=np.concatenate(normals).astype(np.float32),
        face_object=np.concatenate(face_object),
        object_names=[o.name for o in objects],
        albedo=np.asarray([o.albedo for o in objects], dtype=np.float32),
        source=source,
    )


def builtin_scene(name: str) -> Scene:
    try:
        make = BUILTIN_SCENES[name]
    except KeyError:
        raise UserError(
            f"unknown scene {name!r}: use one of {', '.join(BUILTIN_SCENES)} or a path to a glTF/OBJ file"
        ) from None
    return merge_objects(name, make(), source=f"builtin:{name}:v{BUILTIN_SCENE_VERSION}")


# --- files --------------------------------------------------------------------------------

def _albedo_of(mesh) -> tuple[float, float, float]:
    """Linear-ish albedo in [0, 1] from a trimesh visual (material colour), default grey."""
    visual = getattr(mesh, "visual", None)
    colour = None
    try:
        material = getattr(visual, "material", None)
        if material is not None:
            colour = getattr(material, "baseColorFactor", None)
            if colour is None:
                colour = getattr(material, "main_color", None)
        elif visual is not None and getattr(visual, "kind", None) is not None:
            colour = visual.main_color
    except Exception:  # noqa: BLE001 - odd visuals only lose their colour
        colour = None
    if colour is None:
        return (0.8, 0.8, 0.8)
    raw = np.asarray(colour)
    c = raw.astype(np.float64).ravel()[:3]
    if np.issubdtype(raw.dtype, np.integer):  # trimesh keeps colours as uint8
        c = c / 255.0
    return tuple(float(v) for v in np.clip(c, 0.0, 1.0))


def load_scene(spec: str) -> Scene:
    """A built-in scene name, or a path to a mesh file trimesh can read."""
    if spec in BUILTIN_SCENES:
        return builtin_scene(spec)
    path = Path(spec)
    looks_like_path = path.suffix != "" or "/" in spec or "\\" in spec
    if not looks_like_path:
        return builtin_scene(spec)  # raises the "unknown scene" error
    if not path.is_file():
        raise UserError(f"scene file not found: {spec}")
    data = path.read_bytes()
    try:
        import trimesh

        loaded = trimesh.load(str(path), force="scene", process=False)
        meshes = loaded.dump(concatenate=False) if hasattr(loaded, "dump") else [loaded]
    except Exception as exc:  # noqa: BLE001 - any parser failure is bad input
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UserError(f"cannot read scene file {spec}: {first}") from None
    objects = []
    for index, mesh in enumerate(meshes):
        faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            continue
        positions = np.asarray(mesh.vertices, dtype=np.float64)
        if not np.isfinite(positions).all():
            raise UserError(f"scene file {spec} has non-finite vertex positions")
        normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
        bad = ~np.isfinite(normals).all(axis=1) | (np.linalg.norm(normals, axis=1) < 0.5)
        if bad.any():  # unreferenced or degenerate vertices: any unit vector will do
            normals[bad] = (0.0, 0.0, 1.0)
        name = str(getattr(mesh, "metadata", {}).get("name", "") or f"object-{index}")
        objects.append(SceneObject(name, positions.astype(np.float32), faces.astype(np.int32),
                                   normals.astype(np.float32), _albedo_of(mesh)))
    if not objects:
        raise UserError(f"scene file {spec} contains no triangles")
    digest = hashlib.sha256(data).hexdigest()
    return merge_objects(path.stem, objects, source=f"file:{digest}")


def scene_to_trimesh(name: str):
    """A built-in scene as a trimesh.Scene with one node and PBR material per object."""
    import trimesh
    from trimesh.visual.material import PBRMaterial
    from trimesh.visual.texture import TextureVisuals

    scene = trimesh.Scene()
    for obj in BUILTIN_SCENES[name]():
        material = PBRMaterial(name=obj.name, baseColorFactor=[*obj.albedo, 1.0],
                               metallicFactor=0.0, roughnessFactor=1.0)
        mesh = trimesh.Trimesh(vertices=obj.positions, faces=obj.faces, vertex_normals=obj.normals,
                               visual=TextureVisuals(material=material), process=False)
        mesh.metadata["name"] = obj.name
        scene.add_geometry(mesh, node_name=obj.name, geom_name=obj.name)
    return scene


def export_builtin_scenes(out_dir: Path) -> list[Path]:
    """Write every built-in scene as ``<name>.glb`` into ``out_dir`` (atomically)."""
    from viewer.assets import atomic_write_bytes

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name in BUILTIN_SCENES:
        blob = scene_to_trimesh(name).export(file_type="glb")
        target = out_dir / f"{name}.glb"
        atomic_write_bytes(target, blob)
        written.append(target)
    return written


def subdivide(scene: Scene, uv: np.ndarray, level: int) -> tuple[Scene, np.ndarray]:
    """Split every triangle into level^2 smaller ones, positions, normals and lightmap UVs alike.

    The surfaces (and so the bake) stay exactly the same; only the polygon count grows, by
    level^2 (benchmarks of polygon scaling). uv (F, 3, 2) -> (F * level^2, 3, 2).
    """
    s = int(level)
    if s < 1:
        raise ValueError("level must be >= 1")
    corners = []  # barycentric weights of each small triangle's corners, (s*s, 3, 3)
    for i in range(s):
        for j in range(s - i):
            a, b, c = (i, j), (i + 1, j), (i, j + 1)
            corners.append([a, b, c])
            if i + j < s - 1:
                corners.append([(i + 1, j), (i + 1, j + 1), (i, j + 1)])
    ij = np.asarray(corners, dtype=np.float64) / s  # (s*s, 3, 2): weights of corners 1 and 2
    w = np.concatenate([1.0 - ij.sum(axis=2, keepdims=True), ij], axis=2)  # (s*s, 3, 3)
    tri = scene.positions[scene.faces].astype(np.float64)  # (F, 3, 3)
    nrm = scene.normals[scene.faces].astype(np.float64)
    positions = np.einsum("tcw,fwd->ftcd", w, tri).reshape(-1, 3)
    normals = np.einsum("tcw,fwd->ftcd", w, nrm).reshape(-1, 3)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
    new_uv = np.einsum("tcw,fwd->ftcd", w, uv.astype(np.float64)).reshape(-1, 3, 2)
    count = len(positions) // 3
    out = Scene(
        name=f"{scene.name}x{s * s}",
        positions=positions.astype(np.float32),
        faces=np.arange(count * 3, dtype=np.int32).reshape(-1, 3),
        normals=normals.astype(np.float32),
        face_object=np.repeat(scene.face_object, s * s),
        object_names=list(scene.object_names),
        albedo=scene.albedo.copy(),
        source=f"{scene.source}/subdivided{s}",
    )
    return out, new_uv.astype(np.float32)
