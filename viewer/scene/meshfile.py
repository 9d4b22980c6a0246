"""OBJ and PLY files, read with trimesh (which parses them well) and cleaned like every scene.

These formats have no up-axis convention: ``up="z"`` keeps the file's axes, ``up="y"`` turns
+Y up into +Z up as for glTF. Normals come from the file where it has them (trimesh keeps them
in its cache, and ``Scene.dump()`` would throw them away, so each node's mesh is read directly);
colours from the material (OBJ ``Kd``, linear) or sRGB vertex colours (PLY), textures from
``map_Kd`` with the file's UVs (OBJ's v axis points up; flipped to glTF's convention).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from viewer.color import decode_u8
from viewer.errors import UserError, first_line
from viewer.scene.format import SceneFormat
from viewer.scene.gltf import Y_UP_TO_Z_UP
from viewer.scene.model import Material, ObjectInfo, SceneBuilder, SceneImage, TextureRef


def _material(builder: SceneBuilder, visual, cache: dict) -> tuple[int, bool]:
    """(material index, whether it has a texture) for a trimesh visual."""
    material = getattr(visual, "material", None)
    key = id(material)
    if key in cache:
        return cache[key]
    colour, image, name = (0.8, 0.8, 0.8, 1.0), None, "default"
    if material is not None:
        name = getattr(material, "name", None) or name
        raw = getattr(material, "baseColorFactor", None)
        if raw is None:
            raw = getattr(material, "diffuse", None)
        if raw is not None:
            raw = np.asarray(raw)
            c = raw.astype(np.float64).ravel()
            if np.issubdtype(raw.dtype, np.integer):  # trimesh keeps colours as uint8
                c = c / 255.0
            colour = tuple(float(v) for v in np.clip(np.r_[c[:3], c[3:4] if len(c) > 3 else [1.0]], 0, 1))
        pil = getattr(material, "image", None)
        if pil is None:
            pil = getattr(material, "baseColorTexture", None)
        if pil is not None:
            pixels = np.asarray(pil.convert("RGBA"), dtype=np.uint8)
            image = builder.add_image(SceneImage(name, pixels, hashlib.sha256(pixels.tobytes()).hexdigest()))
    texture = TextureRef(image=image) if image is not None else None
    result = (builder.add_material(Material(name=name, base_color=colour, base_color_texture=texture)),
              texture is not None)
    cache[key] = result
    return result


def load_mesh_file(path: Path, up: str = "z") -> SceneBuilder:
    import trimesh

    path = Path(path)
    try:
        loaded = trimesh.load(str(path), force="scene", process=False)
    except Exception as exc:  # noqa: BLE001 - any parser failure is bad input
        raise UserError(f"cannot read scene file {path}: {first_line(exc)}") from None
    builder = SceneBuilder(path.stem, f"file:{path.resolve()}", up=up,
                           options={"format": path.suffix.lower().lstrip("."), "up": up}, missing_normals="smooth")
    rotate = Y_UP_TO_Z_UP if up == "y" else np.eye(3)
    cache: dict = {}
    for node in loaded.graph.nodes_geometry:
        transform, geom_name = loaded.graph[node]
        mesh = loaded.geometry[geom_name]
        faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            kind = type(mesh).__name__
            builder.report.skipped_primitives[kind] = builder.report.skipped_primitives.get(kind, 0) + 1
            continue
        positions = np.array(mesh.vertices, dtype=np.float64)
        if not np.isfinite(positions).all():
            bad = int((~np.isfinite(positions).all(axis=1)).sum())
            raise UserError(f"scene file {path} has {bad:,} non-finite vertex positions (in {geom_name!r})")
        # normals the file gave (trimesh keeps them in its cache); None -> computed when cleaning
        cached = mesh._cache.cache.get("vertex_normals") if hasattr(mesh, "_cache") else None
        normals = None if cached is None or len(cached) != len(positions) else np.array(cached, dtype=np.float64)
        visual = getattr(mesh, "visual", None)
        uv0 = colour = None
        if getattr(visual, "kind", None) == "texture" and getattr(visual, "uv", None) is not None \
                and len(visual.uv) == len(positions):
            uv0 = np.array(visual.uv, dtype=np.float64)[:, :2]
            uv0[:, 1] = 1.0 - uv0[:, 1]  # OBJ: v up from the image's bottom; glTF: v down from its top
        elif getattr(visual, "kind", None) == "vertex":
            rgba = np.asarray(visual.vertex_colors, dtype=np.uint8)
            colour = np.hstack([decode_u8(rgba[:, :3]), rgba[:, 3:4] / 255.0])
        elif getattr(visual, "kind", None) == "face":  # per-face colours: give each face its own corners
            rgba = np.asarray(visual.face_colors, dtype=np.uint8)
            corner = faces.reshape(-1)
            positions, faces = positions[corner], np.arange(len(corner)).reshape(-1, 3)
            normals = None if normals is None else normals[corner]
            colour = np.repeat(np.hstack([decode_u8(rgba[:, :3]), rgba[:, 3:4] / 255.0]), 3, axis=0)
        material, textured = _material(builder, visual, cache)
        if textured and uv0 is None:
            uv0 = np.zeros((len(positions), 2))
        m = np.asarray(transform, dtype=np.float64)
        m3 = rotate @ m[:3, :3]
        positions = positions @ m3.T + rotate @ m[:3, 3]
        if normals is not None:
            normals = normals @ np.linalg.inv(m3) if abs(np.linalg.det(m3)) > 1e-300 else None
        if np.linalg.det(m3) < 0:
            faces = faces[:, [0, 2, 1]]
        obj = builder.add_object(ObjectInfo(name=str(node), mesh=str(geom_name)))
        builder.add_triangles(obj, material, positions, faces, normals, uv0, None, colour)
    return builder


# the registration: viewer/scene/__init__.py gathers every loader module's SCENE_FORMATS (trimesh reads
# both; neither format says which axis is up, so z, dynlight's own)
SCENE_FORMATS = (SceneFormat("obj", "OBJ", (".obj",), up="z", load=load_mesh_file),
                 SceneFormat("ply", "PLY", (".ply",), up="z", load=load_mesh_file))
