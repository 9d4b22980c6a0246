import numpy as np
import pytest

from viewer.errors import UserError
from viewer.resources import asset_dir
from viewer.scene import BUILTIN_SCENES, builtin_scene, export_builtin_scenes, load_scene


def object_albedo(scene, name):
    """The base colour factor of the material of an object's faces (one material per object)."""
    materials = np.unique(scene.face_material[scene.object_faces(name)])
    assert len(materials) == 1
    return np.asarray(scene.materials[materials[0]].base_color[:3])


def object_bounds(scene, name):
    faces = scene.object_faces(name)
    p = scene.positions[scene.faces[faces]].reshape(-1, 3)
    return p.min(axis=0), p.max(axis=0)


def test_thesis_room_matches_spec():
    s = builtin_scene("thesis-room")
    expected = {
        "floor": ((-5, -5, 0), (5, 5, 0)),
        "cube": ((-1, -1, 0), (1, 1, 2)),
        "west-wall": ((-5.2, -5, 0), (-5, 5, 3)),
        "north-wall": ((-5.2, 5, 0), (5, 5.2, 3)),
    }
    assert s.object_names == list(expected)
    for name, (lo, hi) in expected.items():
        got_lo, got_hi = object_bounds(s, name)
        assert np.allclose(got_lo, lo) and np.allclose(got_hi, hi), name
    floor = s.object_faces("floor")
    assert len(floor) == 2 and np.allclose(s.face_normals[floor], (0, 0, 1))  # one upward quad


def test_five_cubes_matches_spec():
    s = builtin_scene("five-cubes")
    assert len(s.object_names) == 6
    centres = []
    for name in s.object_names[2:]:
        lo, hi = object_bounds(s, name)
        assert np.allclose(hi - lo, 0.8) and lo[2] == 0.0
        centres.append(tuple(np.round((lo + hi)[:2] / 2, 6)))
    assert sorted(centres) == sorted([(0, 3.5), (0, -3.5), (3.5, 0), (-3.5, 0)])


@pytest.mark.parametrize("name", list(BUILTIN_SCENES))
def test_builtin_scene_is_closed_outward_and_coloured(name):
    s = builtin_scene(name)
    # normals point away from each box's centre (counter-clockwise winding from outside)
    for obj in s.object_names[1:]:
        faces = s.object_faces(obj)
        centre = s.triangles[faces].reshape(-1, 3).mean(axis=0)
        out = s.triangles[faces].mean(axis=1) - centre
        assert (np.einsum("ij,ij->i", out, s.face_normals[faces]) > 0).all(), obj
    assert np.allclose(np.linalg.norm(s.normals, axis=1), 1.0)
    albedo = np.array([object_albedo(s, name) for name in s.object_names])
    assert (albedo > 0).all() and (albedo <= 1).all()


@pytest.mark.parametrize("name", list(BUILTIN_SCENES))
def test_committed_gltf_matches_the_code(name, tmp_path):
    """assets/scenes/*.glb hold the same triangles and colours as the code (regenerate with
    `dynlight export-scenes` if this fails)."""
    def canonical(scene):
        return np.sort(np.round(scene.triangles.reshape(-1, 9), 5), axis=0)

    code = builtin_scene(name)
    for path in (asset_dir() / "scenes" / f"{name}.glb", export_builtin_scenes(tmp_path)[list(BUILTIN_SCENES).index(name)]):
        loaded = load_scene(str(path))
        assert np.array_equal(canonical(loaded), canonical(code))
        for obj in code.object_names:
            assert np.allclose(object_albedo(loaded, obj), object_albedo(code, obj), atol=1 / 255 + 1e-6)


def test_dark_gltf_colours_stay_dark(tmp_path):
    import trimesh
    from trimesh.visual.material import PBRMaterial
    from trimesh.visual.texture import TextureVisuals

    mesh = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0]], faces=[[0, 1, 2]], process=False,
                           visual=TextureVisuals(material=PBRMaterial(baseColorFactor=[0.004, 0.004, 0.0, 1.0])))
    path = tmp_path / "dark.glb"
    path.write_bytes(trimesh.Scene(mesh).export(file_type="glb"))
    assert load_scene(str(path)).vertex_albedo().max() < 0.01


def test_obj_file_loads_with_its_material_colour(tmp_path):
    (tmp_path / "m.mtl").write_text("newmtl red\nKd 0.9 0.1 0.1\n")
    (tmp_path / "tri.obj").write_text(
        "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nusemtl red\nf 1 2 3\nf 1 3 4\n")
    s = load_scene(str(tmp_path / "tri.obj"))
    assert len(s.faces) == 2
    assert np.allclose(s.vertex_albedo(), (0.9, 0.1, 0.1), atol=0.01)
    assert s.source.startswith("file:")


@pytest.mark.parametrize("spec, message", [
    ("no-such-scene", "unknown scene"),
    ("missing/file.glb", "not found"),
])
def test_bad_scene_names(spec, message):
    with pytest.raises(UserError, match=message):
        load_scene(spec)


def test_corrupt_scene_file(tmp_path):
    bad = tmp_path / "broken.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00garbage" * 3)
    with pytest.raises(UserError, match="broken.glb"):
        load_scene(str(bad))


@pytest.mark.parametrize("level", [1, 2, 5])
def test_subdivide_keeps_the_surface_and_its_uvs(level):
    from viewer.bake.atlas import build_atlas
    from viewer.scene import subdivide

    s = builtin_scene("thesis-room")
    uv = build_atlas(s, 64).uv
    fine, fine_uv = subdivide(s, uv, level)
    assert len(fine.faces) == len(s.faces) * level ** 2 and fine_uv.shape == (len(fine.faces), 3, 2)

    def area(t):
        return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)

    assert area(fine.triangles).sum() == pytest.approx(area(s.triangles).sum(), rel=1e-6)
    assert np.allclose(fine.face_normals, np.repeat(s.face_normals, level ** 2, axis=0), atol=1e-5)
    # every new corner's UV is the UV of the same point of the original triangle
    f = 3
    sub = slice(f * level ** 2, (f + 1) * level ** 2)
    base, base_uv = s.triangles[f], uv[f].astype(np.float64)
    m = np.linalg.lstsq(np.c_[base, np.ones(3)], base_uv, rcond=None)[0]  # affine map, exact on the plane
    pts = fine.triangles[sub].reshape(-1, 3)
    assert np.allclose(np.c_[pts, np.ones(len(pts))] @ m, fine_uv[sub].reshape(-1, 2), atol=1e-5)
