"""glTF 2.0 loading (GL-free): transforms and the up axis, accessors, topologies, materials, cleaning."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.gltf_files import (CHILD_SCALE, FLOAT, FLOOR_LIGHTMAP_UV, FLOOR_SIZE, UBYTE, USHORT, RawGltf, box_mesh,
                              quad_xz, textured_level)
from viewer.errors import UserError
from viewer.scene import load_scene


@pytest.fixture(scope="module")
def level_path(tmp_path_factory):
    return textured_level(tmp_path_factory.mktemp("level") / "level.gltf")


@pytest.fixture(scope="module")
def level(level_path):
    return load_scene(str(level_path), warn=lambda line: None)


def object_points(scene, name):
    faces = scene.object_faces(name)
    return scene.positions[scene.faces[faces]].reshape(-1, 3).astype(np.float64)


def test_floor_faces_up_after_the_y_up_conversion(level):
    faces = level.object_faces("floor")
    assert len(faces) == 2
    assert np.allclose(level.face_normals[faces], (0, 0, 1), atol=1e-6)  # glTF +Y is dynlight's +Z
    assert np.allclose(level.normals[level.faces[faces]].reshape(-1, 3), (0, 0, 1), atol=1e-6)  # the file's normals
    p = object_points(level, "floor")
    h = FLOOR_SIZE / 2
    assert np.allclose(p.min(axis=0), (-h, -h, 0)) and np.allclose(p.max(axis=0), (h, h, 0))


def test_node_hierarchy_trs_is_applied_before_the_up_rotation(level):
    # box [-0.5, 0.5] x [0, 1] x [-0.5, 0.5], child scale (1, 2, 3): x in +-0.5, y in [0, 2], z in +-1.5;
    # the parent's +90 deg about +Y: x' = z, z' = -x; its translation (2, 0, -3); then (x, y, z) -> (x, -z, y)
    p = object_points(level, "pillar")
    assert np.allclose(p.min(axis=0), (0.5, 2.5, 0.0), atol=1e-5)
    assert np.allclose(p.max(axis=0), (3.5, 3.5, 2.0), atol=1e-5)
    # one corner followed through by hand: local (0.5, 1, -0.5) -> scaled (0.5, 2, -1.5) -> rotated
    # (-1.5, 2, -0.5) -> translated (0.5, 2, -3.5) -> dynlight (0.5, 3.5, 2)
    assert np.linalg.norm(p - (0.5, 3.5, 2.0), axis=1).min() < 1e-5
    assert CHILD_SCALE == (1.0, 2.0, 3.0)


@pytest.mark.parametrize("name", ["pillar", "mirror"])
def test_transformed_normals_and_winding_agree(level, name):
    """Normals go through the inverse transpose (a non-uniform scale, a mirror); a mirrored node's
    triangles are rewound, so the geometric normals still point out of the box."""
    faces = level.object_faces(name)
    geometric = level.face_normals[faces]
    shading = level.normals[level.faces[faces]].mean(axis=1)
    assert (np.einsum("ij,ij->i", geometric, shading) > 0.999).all()
    centre = object_points(level, name).mean(axis=0)
    outward = level.triangles[faces].mean(axis=1) - centre
    assert (np.einsum("ij,ij->i", outward, geometric) > 0).all()


def test_one_mesh_instanced_by_two_nodes(level):
    names = level.object_names
    assert {"pillar", "mirror"} <= set(names)
    meshes = {o.name: o.mesh for o in level.objects}
    assert meshes["pillar"] == meshes["mirror"] == "box"
    assert len(level.object_faces("pillar")) == len(level.object_faces("mirror")) == 12


def test_zero_area_triangle_is_dropped_and_counted(level):
    assert len(level.object_faces("sliver")) == 1
    assert level.report.dropped_degenerate == 1
    # the kept one has no normals in the file: flat normals, as the spec says, and counted
    assert np.allclose(level.normals[level.faces[level.object_faces("sliver")]], (0, 0, 1), atol=1e-6)
    assert level.report.normals_computed == 3


def test_texture_material_and_uv_sets(level):
    cells = next(m for m in level.materials if m.name == "cells")
    ref = cells.base_color_texture
    assert ref is not None and ref.texcoord == 0 and ref.wrap == ("clamp", "clamp") and ref.nearest
    pixels = level.images[ref.image].pixels
    assert pixels.shape == (32, 32, 4) and tuple(pixels[0, 0, :3]) == (40, 20, 40)  # cell (0, 0) top left
    assert tuple(pixels[31, 0, :3]) == (40, 20, 220) and tuple(pixels[0, 31, :3]) == (220, 20, 40)
    floor = level.object_faces("floor")
    lo, hi = FLOOR_LIGHTMAP_UV
    uv1 = level.uv1[level.faces[floor]]
    assert level.face_has_uv1[floor].all() and np.isclose(uv1.min(), lo) and np.isclose(uv1.max(), hi)
    assert not level.face_has_uv1[level.object_faces("pillar")].any()


def test_identity_changes_with_what_is_loaded(tmp_path):
    """The same files give the same identity wherever they are; an option, a texture's pixels or a
    sampler's wrap mode changes it."""
    import shutil

    from PIL import Image

    from tests.gltf_files import cells_png

    (tmp_path / "a").mkdir()
    path = textured_level(tmp_path / "a" / "level.gltf", image_uri="cells.png")
    (tmp_path / "a" / "cells.png").write_bytes(cells_png())
    quiet = lambda p, **kw: load_scene(str(p), warn=lambda line: None, **kw)  # noqa: E731
    a = quiet(path)
    assert a.images and a.identity == quiet(path).identity
    shutil.copytree(tmp_path / "a", tmp_path / "moved")
    assert quiet(tmp_path / "moved" / "level.gltf").identity == a.identity  # moving the files changes nothing
    assert quiet(path, up="z").identity != a.identity
    pixels = np.asarray(Image.open(tmp_path / "a" / "cells.png")).copy()
    pixels[0, 0] = (1, 2, 3)
    Image.fromarray(pixels).save(tmp_path / "moved" / "cells.png")  # one pixel of the texture
    assert quiet(tmp_path / "moved" / "level.gltf").identity != a.identity
    doc = json.loads(path.read_text())
    doc["samplers"][0]["wrapS"] = 10497
    (tmp_path / "a" / "level.gltf").write_text(json.dumps(doc))  # a wrap mode
    assert quiet(path).identity != a.identity


# --- accessors and topologies, from hand-written JSON ----------------------------------------------

def test_interleaved_strides_sparse_and_no_buffer_view(tmp_path):
    g = RawGltf()
    p, f = quad_xz(2.0)
    n = np.tile([0, 1, 0], (4, 1)).astype(np.float32)
    interleaved = np.hstack([p, n, np.zeros((4, 2), np.float32)])  # 32-byte stride: position, normal, padding
    view = g.view(interleaved.tobytes(), stride=32)
    pos = g.accessor(view=view, kind="VEC3", count=4, min=[-1, 0, -1], max=[1, 0, 1])
    nrm = g.accessor(view=view, kind="VEC3", count=4, offset=12)
    # sparse: vertex 2 moves up by 1 (glTF y), substituted into the positions
    sparse_idx = g.view(np.array([2], np.uint16).tobytes())
    sparse_val = g.view(np.array([[1, 1, -1]], np.float32).tobytes())
    pos_sparse = g.accessor(view=view, kind="VEC3", count=4, sparse={
        "count": 1, "indices": {"bufferView": sparse_idx, "componentType": USHORT},
        "values": {"bufferView": sparse_val}})
    idx = g.accessor(f.reshape(-1).astype(np.uint16), kind="SCALAR", component=USHORT)
    # an accessor without a buffer view is all zeros, sparse on top of it: vertices 1 and 2 are set
    zero_base = g.accessor(kind="VEC3", count=3, sparse={
        "count": 2, "indices": {"bufferView": g.view(np.array([1, 2], np.uint8).tobytes()), "componentType": UBYTE},
        "values": {"bufferView": g.view(np.array([[1, 0, 0], [0, 0, -1]], np.float32).tobytes())}})
    g.node(name="plain", mesh=g.mesh([{"attributes": {"POSITION": pos, "NORMAL": nrm}, "indices": idx}]))
    g.node(name="sparse", mesh=g.mesh([{"attributes": {"POSITION": pos_sparse, "NORMAL": nrm}, "indices": idx}]))
    g.node(name="zeros", mesh=g.mesh([{"attributes": {"POSITION": zero_base}}]))
    s = load_scene(str(g.write(tmp_path / "a.gltf")), warn=lambda line: None)
    plain = object_points(s, "plain")
    assert np.allclose(np.sort(plain[:, 2]), 0) and np.allclose(s.normals[s.faces[s.object_faces("plain")]], (0, 0, 1))
    moved = object_points(s, "sparse")
    assert np.isclose(moved[:, 2].max(), 1.0) and np.allclose(moved[moved[:, 2] > 0.5][0], (1, 1, 1))
    # "zeros": (0, 0, 0) from no buffer view, (1, 0, 0) and (0, 0, -1) from the sparse values
    zeros = object_points(s, "zeros")
    assert {tuple(np.round(p, 6)) for p in zeros} == {(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)}


def test_normalized_integer_attributes(tmp_path):
    """KHR_mesh_quantization-style: unsigned byte positions, normalized."""
    g = RawGltf()
    p = np.array([[0, 0, 255], [255, 0, 255], [255, 0, 0]], np.uint8)
    pad = np.zeros((3, 1), np.uint8)
    view = g.view(np.hstack([p, pad]).tobytes(), stride=4)  # VEC3 bytes need 4-byte element alignment
    pos = g.accessor(view=view, kind="VEC3", component=UBYTE, count=3, normalized=True, min=[0, 0, 0], max=[1, 0, 1])
    g.node(name="q", mesh=g.mesh([{"attributes": {"POSITION": pos}}]))
    s = load_scene(str(g.write(tmp_path / "q.gltf", embed=True)), warn=lambda line: None)
    pts = object_points(s, "q")
    assert np.allclose(np.sort(pts[:, 0]), [0, 1, 1]) and pts.max() <= 1.0 + 1e-9


@pytest.mark.parametrize("mode, indices, expected", [
    (5, [0, 1, 2, 3], [[0, 1, 2], [1, 3, 2]]),  # strip: p_i = {v_i, v_(i+1+i%2), v_(i+2-i%2)} (3.7.2.1)
    (6, [0, 1, 2, 3], [[1, 2, 0], [2, 3, 0]]),  # fan around vertex 0
    (4, [0, 1, 2, 0, 2, 3], [[0, 1, 2], [0, 2, 3]]),
])
def test_triangle_strips_and_fans(mode, indices, expected):
    from viewer.scene.gltf import triangulate

    assert triangulate(np.array(indices), mode).tolist() == expected


def test_strip_and_fan_primitives_face_up_and_lines_are_skipped(tmp_path):
    g = RawGltf()
    # a strip over the square: glTF ground plane, seen from +Y counter-clockwise when ordered as below
    strip = np.array([[0, 0, 1], [1, 0, 1], [0, 0, 0], [1, 0, 0]], np.float32)
    fan = strip[[0, 1, 3, 2]] + np.float32([3, 0, 0])
    pos_strip, pos_fan = g.accessor(strip), g.accessor(fan)
    g.node(name="strip", mesh=g.mesh([{"attributes": {"POSITION": pos_strip}, "mode": 5}]))
    g.node(name="fan", mesh=g.mesh([{"attributes": {"POSITION": pos_fan}, "mode": 6}]))
    g.node(name="wire", mesh=g.mesh([{"attributes": {"POSITION": pos_strip}, "mode": 1},
                                     {"attributes": {"POSITION": pos_strip}, "mode": 0}]))
    s = load_scene(str(g.write(tmp_path / "t.gltf")), warn=lambda line: None)
    for name in ("strip", "fan"):
        faces = s.object_faces(name)
        assert len(faces) == 2 and np.allclose(s.face_normals[faces], (0, 0, 1))
    assert s.report.skipped_primitives == {"LINES": 1, "POINTS": 1}


def test_node_matrix_equals_its_trs(tmp_path):
    g = RawGltf()
    p, f = quad_xz(2.0)
    pos, idx = g.accessor(p), g.accessor(f.reshape(-1), kind="SCALAR", component=5125)
    mesh = g.mesh([{"attributes": {"POSITION": pos}, "indices": idx}])
    angle = np.deg2rad(30)
    trs = {"translation": [1.0, 2.0, 3.0], "rotation": [float(np.sin(angle / 2)), 0.0, 0.0, float(np.cos(angle / 2))],
           "scale": [2.0, 1.0, 0.5]}
    g.node(name="trs", mesh=mesh, **trs)
    r = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    m = np.eye(4)
    m[:3, :3] = r @ np.diag(trs["scale"])
    m[:3, 3] = trs["translation"]
    g.node(name="matrix", mesh=mesh, matrix=[float(v) for v in m.T.reshape(-1)])  # column-major
    s = load_scene(str(g.write(tmp_path / "m.gltf")), warn=lambda line: None)
    assert np.allclose(object_points(s, "trs"), object_points(s, "matrix"), atol=1e-6)
    expected = (p.astype(np.float64) @ m[:3, :3].T + m[:3, 3])[f.reshape(-1)]
    expected = expected[:, [0, 2, 1]] * (1, -1, 1)  # (x, y, z) -> (x, -z, y)
    assert np.allclose(np.sort(object_points(s, "trs"), axis=0), np.sort(expected, axis=0), atol=1e-5)


def test_texture_transform_and_webp_and_emission(tmp_path):
    from PIL import Image

    g = RawGltf()
    p, f = quad_xz(2.0)
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)
    webp = tmp_path / "tex.webp"
    Image.new("RGB", (4, 4), (10, 200, 10)).save(webp, format="WEBP", lossless=True)
    g.doc["images"] = [{"uri": "missing-fallback.png"}, {"uri": "tex.webp"}]
    g.doc["textures"] = [{"source": 0, "extensions": {"EXT_texture_webp": {"source": 1}}}]
    g.doc["materials"] = [{"name": "m", "emissiveFactor": [1, 0.5, 0],
                           "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 4.0}},
                           "pbrMetallicRoughness": {"baseColorTexture": {"index": 0, "extensions": {
                               "KHR_texture_transform": {"offset": [0.5, 0], "rotation": float(np.pi / 2),
                                                         "scale": [2, 3]}}}}}]
    g.doc["extensionsUsed"] = ["EXT_texture_webp", "KHR_texture_transform", "KHR_materials_emissive_strength"]
    g.node(name="q", mesh=g.mesh([{"attributes": {"POSITION": g.accessor(p), "TEXCOORD_0": g.accessor(uv, "VEC2")},
                                   "indices": g.accessor(f.reshape(-1), "SCALAR", 5125), "material": 0}]))
    warnings = []
    s = load_scene(str(g.write(tmp_path / "w.gltf")), warn=warnings.append)
    m = s.materials[0]
    assert m.emissive == (4.0, 2.0, 0.0)
    ref = m.base_color_texture
    assert ref is not None and tuple(s.images[ref.image].pixels[0, 0, :3]) == (10, 200, 10)  # the WebP source
    assert not warnings  # the webp was preferred: the missing fallback was never needed
    # a WebP that does not decode falls back to the plain source silently, when that one works
    webp.write_bytes(b"not a webp")
    Image.new("RGB", (4, 4), (200, 10, 10)).save(tmp_path / "missing-fallback.png")
    warnings = []
    s = load_scene(str(tmp_path / "w.gltf"), warn=warnings.append)
    assert tuple(s.images[s.materials[0].base_color_texture.image].pixels[0, 0, :3]) == (200, 10, 10)
    assert not warnings
    # KHR_texture_transform: uv' = T R S uv, R turning the UVs counter-clockwise on the image (v down):
    # (1, 0) -> S (2, 0) -> R (0, -2) -> T (0.5, -2)
    assert np.allclose(ref.apply(np.array([[1.0, 0.0]])), [[0.5, -2.0]], atol=1e-9)


def test_texture_transform_matches_the_extensions_example():
    """KHR_texture_transform's README: offset [0, 1], rotation pi/2, scale 0.5 'utilizes only the
    lower left quadrant of the source image, rotated clockwise 90 degrees'."""
    from viewer.scene.gltf import _texture_transform
    from viewer.scene.model import TextureRef

    ref = TextureRef(image=0, transform=_texture_transform({"offset": [0, 1], "rotation": np.pi / 2, "scale": [0.5, 0.5]}))
    corners = ref.apply(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))
    assert np.allclose(corners.min(axis=0), (0.0, 0.5)) and np.allclose(corners.max(axis=0), (0.5, 1.0))
    # the image turned clockwise: the UV square's top edge (v = 0) lands on the quadrant's left edge
    assert np.allclose(corners[:2, 0], 0.0)


# --- bad files --------------------------------------------------------------------------------------

def test_missing_buffer_is_an_error_and_missing_image_a_warning(tmp_path):
    path = textured_level(tmp_path / "a.gltf", image_uri="nowhere.png")
    warnings = []
    s = load_scene(str(path), warn=warnings.append)
    missing = [w for w in warnings if "nowhere.png" in w]
    assert len(missing) == 1 and "colour factor alone" in missing[0] and "\n" not in missing[0]
    assert all(m.base_color_texture is None for m in s.materials)
    path.with_suffix(".bin").unlink()
    with pytest.raises(UserError, match="buffer file 'a.bin' is missing"):
        load_scene(str(path))


@pytest.mark.parametrize("make, message", [
    (lambda d: (d / "x.stl").write_text("solid x\nendsolid x\n"), "unsupported type"),
    (lambda d: (d / "x.gltf").write_text("{not json"), "neither a GLB nor glTF JSON"),
    (lambda d: (d / "x.gltf").write_text(json.dumps({"asset": {"version": "1.0"}})), "glTF 1.0"),
    (lambda d: (d / "x.gltf").write_text(json.dumps({"asset": {"version": "2.0"},
                                                     "extensionsRequired": ["KHR_draco_mesh_compression"]})),
     "KHR_draco_mesh_compression"),
    (lambda d: (d / "x.glb").write_bytes(b"glTF\x02\x00\x00\x00\xff\xff\x00\x00" + bytes(16)), "truncated GLB"),
    (lambda d: (d / "x.gltf").write_text(json.dumps({"asset": {"version": "2.0"}})), "contains no triangles"),
])
def test_bad_files_are_one_line_errors(tmp_path, make, message):
    make(tmp_path)
    path = next(tmp_path.iterdir())
    with pytest.raises(UserError, match=message) as info:
        load_scene(str(path))
    assert "\n" not in str(info.value)


def test_non_finite_positions_and_all_degenerate(tmp_path):
    g = RawGltf()
    g.node(name="nan", mesh=g.mesh([{"attributes": {"POSITION": g.accessor(
        np.array([[0, 0, 0], [1, 0, 0], [np.nan, 0, 1]], np.float32))}}]))
    with pytest.raises(UserError, match="non-finite vertex positions"):
        load_scene(str(g.write(tmp_path / "nan.gltf")))
    g = RawGltf()
    g.node(name="flat", mesh=g.mesh([{"attributes": {"POSITION": g.accessor(
        np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], np.float32))}}]))
    with pytest.raises(UserError, match="no triangles left"):
        load_scene(str(g.write(tmp_path / "flat.gltf")))


def test_bad_extras_lightmap_scale(tmp_path):
    g = RawGltf()
    p, f = quad_xz(2.0)
    mesh = g.mesh([{"attributes": {"POSITION": g.accessor(p)}, "indices": g.accessor(f.reshape(-1), "SCALAR", 5125)}])
    g.node(name="ok", mesh=mesh, extras={"lightmap_scale": 4})
    s = load_scene(str(g.write(tmp_path / "ok.gltf")), warn=lambda line: None)
    assert s.objects[0].lightmap_scale == 4.0
    g.node(name="bad", mesh=mesh, extras={"lightmap_scale": -1})
    with pytest.raises(UserError, match="lightmap_scale"):
        load_scene(str(g.write(tmp_path / "bad.gltf")))


def test_box_mesh_helper_is_closed_and_outward():
    p, n, f = box_mesh()
    t = p[f].astype(np.float64)
    geometric = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    assert (np.einsum("ij,ij->i", geometric, n[f[:, 0]]) > 0).all()
    assert FLOAT == 5126


def test_normals_follow_the_inverse_transpose_of_a_non_uniform_scale(tmp_path):
    """A 45-degree slope with its true normal in the file, under a node scale of (1, 3, 1): the
    transformed file normal must stay perpendicular to the scaled triangle (M n would not)."""
    g = RawGltf()
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, -1]], np.float32)  # glTF: rises toward -z
    n = np.tile(np.float32([0, 1, 1]) / np.sqrt(2), (3, 1)).astype(np.float32)
    g.node(name="slope", mesh=g.mesh([{"attributes": {"POSITION": g.accessor(p), "NORMAL": g.accessor(n)}}]),
           scale=[1.0, 3.0, 1.0])
    s = load_scene(str(g.write(tmp_path / "slope.gltf")), warn=lambda line: None)
    geometric = s.face_normals[0]
    assert np.allclose(s.normals[s.faces[0]], geometric, atol=1e-6)
    expected = np.array([0.0, 1.0 / 3.0, 1.0])  # inverse-transpose of diag(1, 3, 1) applied to (0, 1, 1)
    expected = expected / np.linalg.norm(expected)
    assert np.allclose(geometric, (expected[0], -expected[2], expected[1]), atol=1e-6)  # (x, y, z) -> (x, -z, y)


def _quad_file(tmp_path, name, edit):
    g = RawGltf()
    p, f = quad_xz(2.0)
    uv = np.zeros((4, 2), np.float32)
    g.node(name="q", mesh=g.mesh([{"attributes": {"POSITION": g.accessor(p), "TEXCOORD_0": g.accessor(uv, "VEC2")},
                                   "indices": g.accessor(f.reshape(-1), "SCALAR", 5125)}]), rotation=[0, 0, 0, 1])
    edit(g)
    return g.write(tmp_path / name, embed=name.startswith("embed"))


@pytest.mark.parametrize("name, edit, message", [
    ("count.gltf", lambda g: g.doc["accessors"][1].update(count=2), "TEXCOORD_0 has 2 elements"),
    ("length.gltf", lambda g: g.doc["bufferViews"][0].pop("byteLength"), "malformed glTF"),
    ("rotation.gltf", lambda g: g.doc["nodes"][0].update(rotation=[0, 0, 1]), "malformed glTF"),
    ("sparse.gltf", lambda g: g.doc["accessors"][0].update(sparse={"count": 1, "indices": {
        "bufferView": 0, "componentType": 9999}, "values": {"bufferView": 0}}), "malformed glTF"),
    ("mesh.gltf", lambda g: g.doc["nodes"][0].update(mesh=7), r"meshes\[7\] does not exist"),
])
def test_malformed_files_are_one_line_errors(tmp_path, name, edit, message):
    path = _quad_file(tmp_path, name, edit)
    with pytest.raises(UserError, match=message) as info:
        load_scene(str(path), warn=lambda line: None)
    assert str(info.value).startswith("cannot read scene file") and "\n" not in str(info.value)


def test_percent_encoded_data_uri(tmp_path):
    g = RawGltf()
    p, f = quad_xz(2.0)
    g.node(name="q", mesh=g.mesh([{"attributes": {"POSITION": g.accessor(p)},
                                   "indices": g.accessor(f.reshape(-1), "SCALAR", 5125)}]))
    path = g.write(tmp_path / "u.gltf")
    doc = json.loads(path.read_text())
    blob = path.with_suffix(".bin").read_bytes()
    doc["buffers"][0]["uri"] = "data:application/octet-stream," + "".join(f"%{b:02X}" for b in blob)
    path.write_text(json.dumps(doc))
    s = load_scene(str(path), warn=lambda line: None)
    assert len(s.faces) == 2


def test_skinned_bind_pose_with_unweighted_vertices_and_a_mirrored_joint(tmp_path):
    """Bind pose: each vertex goes through its joints' world x inverse bind matrices; a vertex with
    no weights keeps the node's transform; a mirroring joint rewinds the triangles."""
    g = RawGltf()
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 0, -1], [3, 0, 0], [4, 0, 0], [3, 0, -1]], np.float32)  # faces +Y
    joints = np.zeros((6, 4), np.uint16)
    weights = np.zeros((6, 4), np.float32)
    weights[:3, 0] = 1.0  # the first triangle bound to joint 0, the second to nothing
    mesh = g.mesh([{"attributes": {"POSITION": g.accessor(p), "JOINTS_0": g.accessor(joints, "VEC4", component=USHORT),
                                   "WEIGHTS_0": g.accessor(weights, "VEC4")}}])
    joint = g.node(root=False, name="joint", translation=[0.0, 5.0, 0.0], scale=[1.0, -1.0, 1.0])  # mirrors y
    g.doc["skins"] = [{"joints": [joint]}]  # no inverseBindMatrices: identity
    g.node(name="skinned", mesh=mesh, skin=0, translation=[0.0, 0.0, 10.0], children=[joint])
    s = load_scene(str(g.write(tmp_path / "skin.gltf")), warn=lambda line: None)
    order = np.argsort(s.triangles[:, :, 0].mean(axis=1))
    bound, free = s.triangles[order]
    normal_bound, normal_free = s.face_normals[order]
    # joint world = node (z + 10) @ joint (y + 5) @ mirror(y): glTF (0,0,0), (1,0,0), (0,0,-1) ->
    # (0,5,10), (1,5,10), (0,5,9) -> dynlight (x, -z, y): (0,-10,5), (1,-10,5), (0,-9,5)
    expected_bound = {(0.0, -10.0, 5.0), (1.0, -10.0, 5.0), (0.0, -9.0, 5.0)}
    assert {tuple(np.round(c, 5)) for c in bound} == expected_bound
    # the mirror turns the surface's normal from glTF +Y to -Y (dynlight -z): the triangle was rewound
    assert np.allclose(normal_bound, (0, 0, -1))
    # no weights: the node's own transform (z + 10), not the joints'
    assert {tuple(np.round(c, 5)) for c in free} == {(3.0, -10.0, 0.0), (4.0, -10.0, 0.0), (3.0, -9.0, 0.0)}
    assert np.allclose(normal_free, (0, 0, 1))


# --- EXT_mesh_gpu_instancing, required extensions, winding ------------------------------------------

def instanced_boxes(path, rotation_component=FLOAT, counts=(3, 3, 3), node_translation=(10.0, 0.0, 0.0)):
    """A box mesh on one node (translated) with EXT_mesh_gpu_instancing: 3 instances, each its own
    translation, rotation (quaternion x, y, z, w) and scale. Returns (path, T (3, 3), Q (3, 4), S (3, 3))."""
    g = RawGltf()
    positions, normals, faces = box_mesh()
    prim = {"attributes": {"POSITION": g.accessor(positions), "NORMAL": g.accessor(normals)},
            "indices": g.accessor(faces.reshape(-1), kind="SCALAR", component=5125)}
    t = np.array([[0.0, 0.0, 0.0], [5.0, 1.0, 0.0], [0.0, 0.0, -7.0]], np.float32)
    half = np.sqrt(0.5)
    # no turn, 90 degrees about y, 90 degrees about x
    q = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, half, 0.0, half], [half, 0.0, 0.0, half]], np.float32)
    s = np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0], [1.0, 3.0, 1.0]], np.float32)
    if rotation_component == FLOAT:
        q_acc = g.accessor(q[:counts[1]], kind="VEC4")
    else:  # normalized signed shorts, as the extension allows
        q_acc = g.accessor(np.round(q[:counts[1]] * 32767).astype("<i2"), kind="VEC4", component=5122, normalized=True)
    ext = {"attributes": {"TRANSLATION": g.accessor(t[:counts[0]]), "ROTATION": q_acc,
                          "SCALE": g.accessor(s[:counts[2]])}}
    g.node(mesh=g.mesh([prim], name="box"), name="crate", translation=list(node_translation),
           extensions={"EXT_mesh_gpu_instancing": ext})
    g.doc["extensionsUsed"] = ["EXT_mesh_gpu_instancing"]
    g.doc["extensionsRequired"] = ["EXT_mesh_gpu_instancing"]
    return g.write(path), t.astype(np.float64), q.astype(np.float64), s.astype(np.float64)


def rotate(q, p):
    """Quaternion (x, y, z, w) applied to points (n, 3), written out independently of the loader."""
    u, w = q[:3], q[3]
    return p + 2 * w * np.cross(u, p) + 2 * np.cross(u, np.cross(u, p))


@pytest.mark.parametrize("rotation_component", [FLOAT, 5122])
def test_gpu_instances_become_geometry(tmp_path, rotation_component):
    path, t, q, s = instanced_boxes(tmp_path / "inst.gltf", rotation_component)
    scene = load_scene(str(path), warn=lambda line: None)
    assert scene.object_names == ["crate#0", "crate#1", "crate#2"]
    box, _, faces = box_mesh()
    node = np.array([10.0, 0.0, 0.0])
    y_up_to_z_up = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    for k in range(3):
        expected = (rotate(q[k], box.astype(np.float64) * s[k]) + t[k] + node) @ y_up_to_z_up.T
        got = object_points(scene, f"crate#{k}")
        assert len(scene.object_faces(f"crate#{k}")) == 12
        # the same set of corners, wherever cleaning put them
        assert np.allclose(np.sort(got, axis=0), np.sort(expected[faces.reshape(-1)], axis=0), atol=2e-4)
    # the rotated instances' triangles still face outward (rotation, not mirroring)
    centre = scene.triangles.mean(axis=1)
    for k in range(3):
        f = scene.object_faces(f"crate#{k}")
        middle = scene.triangles[f].reshape(-1, 3).mean(axis=0)
        assert ((scene.face_normals[f] * (centre[f] - middle)).sum(axis=1) > 0).all()


def test_gpu_instancing_with_mismatched_counts_is_one_line(tmp_path):
    path, *_ = instanced_boxes(tmp_path / "bad.gltf", counts=(3, 2, 3))
    with pytest.raises(UserError, match="different counts") as info:
        load_scene(str(path))
    assert "\n" not in str(info.value)


def test_required_spec_gloss_names_the_conversion(tmp_path):
    path = tmp_path / "sg.gltf"
    path.write_text(json.dumps({"asset": {"version": "2.0"},
                                "extensionsRequired": ["KHR_materials_pbrSpecularGlossiness"]}))
    with pytest.raises(UserError) as info:
        load_scene(str(path))
    message = str(info.value)
    assert "KHR_materials_pbrSpecularGlossiness" in message and "gltf-transform metalrough" in message
    assert "decompress" not in message
    path.write_text(json.dumps({"asset": {"version": "2.0"}, "extensionsRequired": [
        "KHR_materials_pbrSpecularGlossiness", "KHR_draco_mesh_compression"]}))
    with pytest.raises(UserError) as info:
        load_scene(str(path))
    assert "metalrough" in str(info.value) and "decompress" in str(info.value)


def box_file(path, flip_winding=False, double_sided=False):
    g = RawGltf()
    positions, normals, faces = box_mesh()  # outward normals
    if flip_winding:
        faces = faces[:, [0, 2, 1]]
    prim = {"attributes": {"POSITION": g.accessor(positions), "NORMAL": g.accessor(normals)},
            "indices": g.accessor(faces.reshape(-1), kind="SCALAR", component=5125)}
    if double_sided:
        g.doc["materials"] = [{"doubleSided": True}]
        prim["material"] = 0
    g.node(mesh=g.mesh([prim], name="box"), name="box")
    return g.write(path)


@pytest.mark.parametrize("flip, double_sided, warned", [(True, False, True), (False, False, False),
                                                         (True, True, False)])
def test_winding_against_the_normals_is_warned(tmp_path, flip, double_sided, warned):
    lines = []
    scene = load_scene(str(box_file(tmp_path / "box.gltf", flip, double_sided)), warn=lines.append)
    hits = [line for line in lines if "wind clockwise" in line]
    assert len(hits) == int(warned), lines
    if warned:
        assert "'box'" in hits[0] and "Recalculate Outside" in hits[0] and "double-sided" in hits[0]
        assert any("wind clockwise" in w for w in scene.report.warnings)
