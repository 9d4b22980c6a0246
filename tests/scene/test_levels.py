"""Levels from files, end to end: lightmap UVs and texel density, the atlas's limits, textured
albedo from the file to the bake and to the screen, identity and the cache."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tests.conftest import ROOT, make_view_data, run_cli
from tests.gltf_files import FLOOR_LIGHTMAP_UV, FLOOR_SIZE, RawGltf, cell_colour, quad_xz, textured_level
from viewer.bake import BakeSettings, bake
from viewer.bake.atlas import build_atlas
from viewer.errors import UserError
from viewer.scene import builtin_scene, load_scene

CORNELL = ROOT / "assets" / "levels" / "cornell-box" / "CornellBox.glb"


def quiet(path, **kw):
    return load_scene(str(path), warn=lambda line: None, **kw)


@pytest.fixture(scope="module")
def level_path(tmp_path_factory):
    return textured_level(tmp_path_factory.mktemp("level") / "level.gltf")


@pytest.fixture(scope="module")
def level(level_path):
    return quiet(level_path)


@pytest.fixture(scope="module")
def level_bake(level):
    return bake(level, BakeSettings(resolution=128, samples=8), progress=False)


def floor_cell(x, y):
    """(row, col) of the floor's 4 x 4 texture cells (tests/gltf_files.py) at floor points: u = (x + h) / 2h,
    v = (h - y) / 2h; row 0 at v = 0, the image's top, which lies at the floor's +y (north) edge."""
    h = FLOOR_SIZE / 2
    col = np.clip(np.floor((x + h) / (2 * h) * 4).astype(int), 0, 3)
    row = np.clip(np.floor((h - y) / (2 * h) * 4).astype(int), 0, 3)
    return row, col


def expected_albedo(x, y):
    """Linear albedo of the floor's texture at floor points (cell colours decoded from sRGB)."""
    from viewer.color import decode_u8

    return decode_u8(cell_colour(*floor_cell(x, y)).astype(np.uint8))


def distance_to_cell_border(x, y):
    cell = FLOOR_SIZE / 4
    fx = np.abs(((x + FLOOR_SIZE / 2) / cell) % 1 - 0.5)
    fy = np.abs(((y + FLOOR_SIZE / 2) / cell) % 1 - 0.5)
    return (0.5 - np.maximum(fx, fy)) * cell


# --- lightmap UVs and density ----------------------------------------------------------------------

def test_texcoord1_is_used_as_given(level):
    atlas = build_atlas(level, 128)
    floor = level.object_names.index("floor")
    assert atlas.uv_source[floor] == "file"
    assert atlas.uv_source[level.object_names.index("pillar")] == "generate"
    faces = level.object_faces("floor")
    given = level.uv1[level.faces[faces]].reshape(-1, 2).astype(np.float64)
    placed = atlas.uv[faces].reshape(-1, 2).astype(np.float64)
    # the atlas holds the file's layout up to one uniform scale and an offset (its block)
    design = np.c_[given, np.ones(len(given))]
    fit_u = np.linalg.lstsq(design, placed[:, 0], rcond=None)
    fit_v = np.linalg.lstsq(design, placed[:, 1], rcond=None)
    (su, zu, _), (zv, sv, _) = fit_u[0], fit_v[0]
    assert np.isclose(su, sv, rtol=1e-6) and su > 0 and abs(zu) < 1e-6 and abs(zv) < 1e-6
    assert np.allclose(design @ fit_u[0], placed[:, 0], atol=1e-6) and np.allclose(design @ fit_v[0], placed[:, 1],
                                                                                     atol=1e-6)
    # its texel density is the scene's: texels per metre of the block = the atlas's density
    lo, hi = FLOOR_LIGHTMAP_UV
    texels_per_m = su * (hi - lo) * 128 / FLOOR_SIZE
    assert texels_per_m == pytest.approx(atlas.texels_per_unit, rel=0.02)


def test_lightmap_uv_file_and_generate(level):
    with pytest.raises(UserError, match="'pillar' has no TEXCOORD_1"):
        build_atlas(level, 128, lightmap_uv="file")
    atlas = build_atlas(level, 128, lightmap_uv="generate")
    assert set(atlas.uv_source) == {"generate"}


def overlapping_uv1_quad(tmp_path):
    g = RawGltf()
    p, f = quad_xz(2.0)
    uv1 = np.array([[0.1, 0.1], [0.9, 0.1], [0.1, 0.9], [0.9, 0.9]], np.float32)  # the two triangles fold over
    g.node(name="folded", mesh=g.mesh([{"attributes": {"POSITION": g.accessor(p), "TEXCOORD_1": g.accessor(uv1, "VEC2")},
                                        "indices": g.accessor(f.reshape(-1), "SCALAR", 5125)}]))
    return g.write(tmp_path / "folded.gltf")


def test_invalid_texcoord1_is_refused_or_replaced(tmp_path):
    scene = quiet(overlapping_uv1_quad(tmp_path))
    with pytest.raises(UserError, match="overlapping triangles"):
        build_atlas(scene, 64, lightmap_uv="file")
    atlas = build_atlas(scene, 64)  # auto: generated instead, and said so
    assert atlas.uv_source == ["generate"] and any("overlapping" in n for n in atlas.notes)


def test_lightmap_scale_gives_an_object_more_texels():
    scene = builtin_scene("thesis-room")

    def density(atlas, name):  # texels per square metre of an object
        faces = scene.object_faces(name)
        t = atlas.uv[faces].astype(np.float64) * 256
        uv_area = 0.5 * np.abs((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1])
                               - (t[:, 1, 1] - t[:, 0, 1]) * (t[:, 2, 0] - t[:, 0, 0])).sum()
        return uv_area / scene.face_areas[faces].sum()

    plain = build_atlas(scene, 256)
    scaled = build_atlas(scene, 256, scale_patterns=[("cub*", 3.0)])
    before = density(plain, "cube") / density(plain, "floor")
    assert before == pytest.approx(1.0, rel=0.1)  # one density for all (up to xatlas's distortion)
    assert density(scaled, "cube") / density(scaled, "floor") / before == pytest.approx(9.0, rel=0.1)
    assert list(scaled.object_scale) == [1.0, 3.0, 1.0, 1.0]
    # a pattern that matches nothing is reported
    assert any("matches no" in n for n in build_atlas(scene, 64, scale_patterns=[("nothing*", 2.0)]).notes)


def test_extras_lightmap_scale_is_read_and_overridden(tmp_path):
    g = RawGltf()
    p, f = quad_xz(2.0)
    mesh = g.mesh([{"attributes": {"POSITION": g.accessor(p)}, "indices": g.accessor(f.reshape(-1), "SCALAR", 5125)}],
                  name="tile")
    g.node(name="big", mesh=mesh, extras={"lightmap_scale": 0.25})
    g.node(name="normal", mesh=mesh, translation=[5.0, 0.0, 0.0])
    scene = quiet(g.write(tmp_path / "s.gltf"))
    assert list(build_atlas(scene, 64).object_scale) == [0.25, 1.0]
    assert list(build_atlas(scene, 64, scale_patterns=[("big", 2.0)]).object_scale) == [2.0, 1.0]


def test_atlas_refuses_an_impossible_resolution_quickly():
    start = time.perf_counter()
    with pytest.raises(UserError, match=r"use --resolution (\d+) or more") as info:
        build_atlas(builtin_scene("five-cubes"), 16)
    assert time.perf_counter() - start < 30  # it used to search forever
    need = int(info.value.args[0].rsplit("--resolution ", 1)[1].split()[0])
    assert need > 16
    build_atlas(builtin_scene("five-cubes"), need)  # the resolution it names does work


def test_cli_bad_lightmap_options_are_one_line_errors(level_path, tmp_path):
    for args, message in ((["--lightmap-scale", "floor=0"], "--lightmap-scale"),
                          (["--lightmap-scale", "floor"], "PATTERN=S"),
                          (["--lightmap-uv", "file"], "no TEXCOORD_1"),
                          (["--resolution", "8"], "or more")):
        out = tmp_path / "b.npz"
        proc = run_cli("bake", "--scene", level_path, "--samples", "4", *args, "--quiet", "--out", out)
        lines = [line for line in proc.stderr.strip().splitlines() if "warning" not in line]
        assert proc.returncode == 2 and len(lines) == 1 and message in lines[0], (args, proc.stderr)
        assert not out.exists()


# --- albedo: file -> bake -> screen ---------------------------------------------------------------

def test_baked_albedo_follows_the_texture(level, level_bake):
    a = level_bake.arrays
    floor_face = np.isin(np.arange(len(level.faces)), level.object_faces("floor"))
    # covered floor texels: their position is on the floor (z = 0, normal up, inside the square)
    pos, nrm = a["position"], a["normal"]
    sel = a["mask"] & (np.abs(pos[..., 2]) < 1e-4) & (nrm[..., 2] > 0.99) & \
        (np.abs(pos[..., 0]) < FLOOR_SIZE / 2) & (np.abs(pos[..., 1]) < FLOOR_SIZE / 2)
    assert floor_face.any() and sel.sum() > 500
    x, y = pos[sel, 0], pos[sel, 1]
    texel_m = 1.0 / level_bake.meta["atlas"]["texels_per_unit"]
    inner = distance_to_cell_border(x, y) > 1.5 * texel_m
    albedo = a["albedo"][sel][inner]
    expected = expected_albedo(x[inner], y[inner])
    assert len(np.unique(expected, axis=0)) == 16  # every cell is seen
    assert np.allclose(albedo, expected, atol=0.01)
    # untextured objects carry their factor
    grey = a["albedo"][a["mask"] & (pos[..., 2] > 0.5)]
    assert np.allclose(grey, 0.5, atol=1e-6)


@pytest.mark.parametrize("mode", ["lerp", "cpu-idct", "gpu-idct/fast", "shadowmap"])
def test_shot_pixels_follow_the_texture(ctx, level, level_bake, mode):
    from viewer.color import decode_u8
    from viewer.headless import render_image
    from viewer.render.camera import top_down_camera
    from viewer.render.modes import FrameState
    from viewer.render.renderer import Renderer

    data = make_view_data(level_bake.meta, level_bake.arrays, keep=8, scene=level)
    renderer = Renderer(ctx, data)
    try:
        size = (256, 256)
        camera = top_down_camera(centre=(0.0, 0.0, 0.0), height=10.0)
        image, _ = render_image(renderer, mode, FrameState(phase=0.3), size, camera=camera)
        light, _ = render_image(renderer, mode, FrameState(phase=0.3, light_only=True), size, camera=camera)
        # the centre of every texture cell, projected to the screen
        cell = FLOOR_SIZE / 4
        centres = (np.arange(4) + 0.5) * cell - FLOOR_SIZE / 2
        x, y = (v.ravel() for v in np.meshgrid(centres, centres))
        p = np.c_[x, y, np.zeros(16), np.ones(16)]
        clip = (camera.view_proj(1.0) @ p.T).T
        ndc = clip[:, :2] / clip[:, 3:]
        px = np.clip(((ndc[:, 0] + 1) / 2 * size[0]).astype(int), 0, size[0] - 1)
        py = np.clip(((1 - ndc[:, 1]) / 2 * size[1]).astype(int), 0, size[1] - 1)  # image row 0 is the top
        seen = ~((y > 2) & (x > 0))  # the pillar (x 0.5..3.5, y 2.5..3.5) hides two cells
        # what the screen says the albedo is: the lit frame over the light alone, in linear light
        shown = decode_u8(image[py, px]) / np.maximum(decode_u8(light[py, px]), 1e-3)
        expected = expected_albedo(x, y)
        assert seen.sum() == 14
        assert np.abs(shown[seen] - expected[seen]).max() < 0.06, np.c_[shown[seen], expected[seen]]
    finally:
        renderer.release()


# --- identity and the cache ----------------------------------------------------------------------

def test_cache_misses_when_only_the_bin_changes(tmp_path):
    from viewer.cache import cached_bake_path

    path = textured_level(tmp_path / "lvl.gltf")
    settings = BakeSettings(resolution=64, samples=4)
    before = cached_bake_path(quiet(path), settings)
    gltf_bytes = path.read_bytes()
    blob = bytearray(path.with_suffix(".bin").read_bytes())
    value = np.frombuffer(bytes(blob[0:4]), np.float32)[0]
    blob[0:4] = np.float32(value - 0.25).tobytes()  # the floor's first corner moves 25 cm
    path.with_suffix(".bin").write_bytes(bytes(blob))
    assert path.read_bytes() == gltf_bytes  # the .gltf itself is untouched
    after = cached_bake_path(quiet(path), settings)
    assert after != before


def test_bake_file_from_another_scene_is_refused(level_path, tmp_path):
    out = tmp_path / "b.npz"
    env = {"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")}
    proc = run_cli("bake", "--scene", level_path, "--resolution", "64", "--samples", "4", "--quiet", "--out", out)
    assert proc.returncode == 0, proc.stderr
    shot = tmp_path / "s.png"
    ok = run_cli("shot", "--scene", level_path, "--bake-file", out, "--mode", "lerp", "--size", "64x48", "--out", shot,
                 "--quiet", env=env)
    assert ok.returncode == 0 and shot.exists(), ok.stderr
    for args in (["--scene", "thesis-room"], ["--scene", level_path, "--up", "z"]):
        proc = run_cli("shot", *args, "--bake-file", out, "--size", "64x48", "--out", tmp_path / "x.png", "--quiet",
                       env=env)
        lines = [line for line in proc.stderr.strip().splitlines() if "warning" not in line]
        assert proc.returncode == 2 and len(lines) == 1 and "scene identity" in lines[0], proc.stderr
        assert not (tmp_path / "x.png").exists()


def test_missing_image_warns_and_bakes(tmp_path):
    path = textured_level(tmp_path / "m.gltf", image_uri="gone.png")
    out = tmp_path / "m.npz"
    proc = run_cli("bake", "--scene", path, "--resolution", "64", "--samples", "4", "--quiet", "--out", out)
    assert proc.returncode == 0 and out.exists(), proc.stderr
    warning = [line for line in proc.stderr.splitlines() if "gone.png" in line]
    assert len(warning) == 1 and warning[0].startswith("dynlight: warning:")


def test_missing_buffer_is_an_error_and_writes_nothing(tmp_path):
    path = textured_level(tmp_path / "n.gltf")
    path.with_suffix(".bin").unlink()
    out = tmp_path / "n.npz"
    proc = run_cli("bake", "--scene", path, "--resolution", "64", "--samples", "4", "--quiet", "--out", out)
    assert proc.returncode == 2 and "n.bin" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()


# --- a real level from elsewhere ------------------------------------------------------------------

def test_cornell_box_comes_in_the_right_way_up():
    scene = quiet(CORNELL)
    floor = scene.face_normals[:, 2] > 0.99
    b = scene.bounds
    # the box's floor: upward faces at the bottom of the scene, its ceiling faces down at the top
    assert (scene.triangles[floor][..., 2] < b[0, 2] + 0.05 * (b[1, 2] - b[0, 2])).any()
    ceiling = scene.face_normals[:, 2] < -0.99
    assert (scene.triangles[ceiling][..., 2] > b[1, 2] - 0.1 * (b[1, 2] - b[0, 2])).any()
    # doubleSided materials: every triangle has a back-facing twin
    assert scene.report.double_sided_copies == len(scene.faces) // 2
    emitter = next(m for m in scene.materials if m.name == "Emitter")
    assert max(emitter.emissive) > 1.0  # KHR_materials_emissive_strength applied


def test_triangles_are_drawn_front_to_back_without_changing_the_picture(ctx, level, level_bake):
    from viewer.headless import render_image
    from viewer.render.camera import camera_for_scene
    from viewer.render.gl import SORT_BUCKETS
    from viewer.render.modes import FrameState
    from viewer.render.renderer import Renderer

    data = make_view_data(level_bake.meta, level_bake.arrays, keep=8, scene=level)
    renderer = Renderer(ctx, data)
    try:
        mesh = renderer.mesh
        assert len(mesh.draws) == 2  # the textured floor, and everything else
        camera = camera_for_scene(level)
        view_proj = camera.view_proj(4 / 3)
        file_order = np.frombuffer(mesh.index_buffer.read(), np.uint32).reshape(-1, 3).copy()
        assert mesh.sort_for_view(view_proj) and not mesh.sort_for_view(view_proj)  # once per view
        sorted_order = np.frombuffer(mesh.index_buffer.read(), np.uint32).reshape(-1, 3)
        direction = view_proj[3, :3] / np.linalg.norm(view_proj[3, :3])
        vertices = np.frombuffer(mesh.buffer.read(), np.float32).reshape(mesh.vertex_count, -1)[:, :3]
        near = (vertices[sorted_order] @ direction).min(axis=1)
        lo, hi = near.min(), near.max()
        for _, first, count in mesh.draws:
            rows = slice(first // 3, (first + count) // 3)
            # the same triangles in each draw, their depth slices in order
            assert sorted(map(tuple, sorted_order[rows])) == sorted(map(tuple, file_order[rows]))
            bucket = np.minimum(((near[rows] - lo) / (hi - lo) * SORT_BUCKETS).astype(int), SORT_BUCKETS - 1)
            assert (np.diff(bucket) >= 0).all()
        camera.yaw_deg += 30
        assert mesh.sort_for_view(camera.view_proj(4 / 3))  # a turned view sorts again
        # the order changes what is shaded, not what is seen
        a, _ = render_image(renderer, "lerp", FrameState(phase=0.3), (160, 120), camera=camera)
        mesh.index_buffer.write(np.ascontiguousarray(file_order).tobytes())
        mesh.sort_for_view = lambda vp: False
        b, _ = render_image(renderer, "lerp", FrameState(phase=0.3), (160, 120), camera=camera)
        assert np.abs(a.astype(int) - b).max() <= 1
    finally:
        renderer.release()


def test_double_sided_texcoord1_serves_both_sides(tmp_path):
    """A double-sided material's back-facing twins share the file's TEXCOORD_1: each side keeps the
    layout in a block of its own, and no texel holds both."""
    from viewer.bake.gbuffer import rasterize

    scene = quiet(textured_level(tmp_path / "two-sided.gltf", double_sided=True))
    floors = [i for i, o in enumerate(scene.objects) if o.name == "floor"]
    assert len(floors) == 2 and [scene.objects[i].back for i in floors] == [False, True]
    front, back = (np.flatnonzero(scene.face_object == i) for i in floors)
    assert np.allclose(scene.face_normals[front], (0, 0, 1)) and np.allclose(scene.face_normals[back], (0, 0, -1))
    atlas = build_atlas(scene, 128)
    assert [atlas.uv_source[i] for i in floors] == ["file", "file"]
    g = rasterize(atlas.uv, scene.triangles, scene.normals[scene.faces].astype(np.float64), scene.face_normals,
                  atlas.chart, 128, 2)
    assert g.shared_texels == 0
    a, b = atlas.uv[front].reshape(-1, 2), atlas.uv[back].reshape(-1, 2)
    assert a.min(axis=0)[0] >= b.max(axis=0)[0] or b.min(axis=0)[0] >= a.max(axis=0)[0] or \
        a.min(axis=0)[1] >= b.max(axis=0)[1] or b.min(axis=0)[1] >= a.max(axis=0)[1]  # separate blocks


def test_viewer_textures_wrap_as_the_bake_samples_them(ctx, tmp_path):
    """A texture repeated and mirrored over a quad (UVs from -1 to 2, wrapS mirrored repeat, wrapT
    repeat, nearest): the viewer's fragments show the texel the bake's CPU sampler picks, at the
    centre of every texel of the three periods (the mirrored axis is drawn from a doubled texture)."""
    from tests.gltf_files import cells_png
    from viewer.bench import GeometryReference
    from viewer.headless import Offscreen
    from viewer.render.camera import top_down_camera
    from viewer.render.modes import FrameState
    from viewer.render.renderer import Renderer
    from viewer.scene.texture import MipChain

    g = RawGltf()
    p, f = quad_xz(4.0)
    uv = np.array([[-1, 2], [2, 2], [2, -1], [-1, -1]], np.float32)
    g.doc["images"] = [{"bufferView": g.view(cells_png(4, 4)), "mimeType": "image/png"}]
    g.doc["samplers"] = [{"wrapS": 33648, "wrapT": 10497, "magFilter": 9728}]
    g.doc["textures"] = [{"source": 0, "sampler": 0}]
    g.doc["materials"] = [{"name": "tiles", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    g.node(name="q", mesh=g.mesh([{"attributes": {"POSITION": g.accessor(p), "TEXCOORD_0": g.accessor(uv, "VEC2")},
                                   "indices": g.accessor(f.reshape(-1), "SCALAR", 5125), "material": 0}]))
    scene = quiet(g.write(tmp_path / "tiles.gltf"))
    ref = scene.materials[0].base_color_texture
    assert ref.wrap == ("mirror", "repeat") and ref.nearest
    result = bake(scene, BakeSettings(resolution=32, samples=2, shadow_rays=1, sky_rays=1), progress=False)
    renderer = Renderer(ctx, make_view_data(result.meta, result.arrays, keep=2, scene=scene))
    target = Offscreen(ctx, (384, 384))
    try:
        camera = top_down_camera(centre=(0.0, 0.0, 0.0), height=5.0)
        view_proj = camera.view_proj(1.0)
        albedo_only = GeometryReference(renderer)
        albedo_only.prepare()
        renderer.frame(albedo_only, FrameState(), view_proj, target.fbo)  # albedo alone, linear
        image = target.image()
        # texel centres over the whole UV range [-1, 2]^2 (16 texels a period), mapped back to the floor
        t = (np.arange(-16, 32) + 0.5) / 16
        u, v = (a.ravel() for a in np.meshgrid(t, t))
        x, y = 4 * (u + 1) / 3 - 2, 2 - 4 * (v + 1) / 3
        clip = (view_proj @ np.c_[x, y, np.zeros_like(x), np.ones_like(x)].T).T
        ndc = clip[:, :2] / clip[:, 3:]
        px = ((ndc[:, 0] + 1) / 2 * 384).astype(int)
        py = ((1 - ndc[:, 1]) / 2 * 384).astype(int)
        shown = image[py, px].astype(np.float64) / 255
        expected = MipChain(scene.images[ref.image].pixels).sample(np.c_[u, v], ref.wrap, nearest=True)
        assert np.abs(shown - expected).max() <= 1.5 / 255
        # and the mirror shows: the period left of u = 0 is the image flipped, the one right of 1 too
        assert len(np.unique(np.round(expected, 4), axis=0)) == 16
    finally:
        target.release()
        renderer.release()


def test_wrap_index_and_mips():
    from viewer.scene.texture import MipChain, wrap_index

    i = np.arange(-6, 10)
    assert wrap_index(i, 4, "repeat").tolist() == [2, 3, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1]
    assert wrap_index(i, 4, "mirror").tolist() == [2, 3, 3, 2, 1, 0, 0, 1, 2, 3, 3, 2, 1, 0, 0, 1]
    assert wrap_index(i, 4, "clamp").tolist() == [0, 0, 0, 0, 0, 0, 0, 1, 2, 3, 3, 3, 3, 3, 3, 3]
    rng = np.random.default_rng(2)
    pixels = rng.integers(0, 256, (6, 5, 4), dtype=np.uint8)
    chain = MipChain(pixels)
    assert [lv.shape[:2] for lv in chain.levels] == [(6, 5), (3, 3), (2, 2), (1, 1)]
    from viewer.color import decode_u8

    linear = decode_u8(pixels[..., :3])
    assert np.allclose(chain.levels[1][0, 0], linear[:2, :2].mean(axis=(0, 1)), atol=1e-6)  # a 2x2 box
    # bilinear at a point a quarter between texel centres, in the interior
    uv = np.array([[(1.5 + 0.25) / 5, (2.5 + 0.5) / 6]])
    got = chain.sample(uv, ("clamp", "clamp"))[0]
    want = 0.5 * (0.75 * linear[2, 1] + 0.25 * linear[2, 2]) + 0.5 * (0.75 * linear[3, 1] + 0.25 * linear[3, 2])
    assert np.allclose(got, want, atol=1e-6)


def building_on_a_huge_plane(path, plane=2000.0):
    """A 6 x 4 x 3 m building (a box) in the middle of a ``plane`` metres square ground of two triangles."""
    from tests.gltf_files import RawGltf, box_mesh, quad_xz

    g = RawGltf()
    positions, normals, faces = box_mesh()
    prim = {"attributes": {"POSITION": g.accessor(positions), "NORMAL": g.accessor(normals)},
            "indices": g.accessor(faces.reshape(-1), kind="SCALAR", component=5125)}
    g.node(mesh=g.mesh([prim], name="house"), name="house", translation=[30.0, 0.0, 20.0], scale=[6.0, 3.0, 4.0])
    ground, ground_faces = quad_xz(plane)
    g.node(mesh=g.mesh([{"attributes": {"POSITION": g.accessor(ground)},
                         "indices": g.accessor(ground_faces.reshape(-1), kind="SCALAR", component=5125)}],
                       name="ground"), name="ground")
    return g.write(path)


def test_opening_view_frames_the_building_not_the_plane(tmp_path):
    from viewer.render.camera import camera_for_scene, geometry_bounds

    scene = load_scene(str(building_on_a_huge_plane(tmp_path / "plane.gltf")), warn=lambda line: None)
    house = scene.positions[scene.faces[scene.object_faces("house")]].reshape(-1, 3).astype(np.float64)
    b = geometry_bounds(scene)
    assert (b[0] <= house.min(axis=0) + 1e-6).all() and (b[1] >= house.max(axis=0) - 1e-6).all()
    assert np.linalg.norm(b[1] - b[0]) < 30  # the house (7.8 m across) and a little ground, not 2.8 km
    camera = camera_for_scene(scene, aspect=16 / 9)
    assert np.linalg.norm(np.asarray(camera.target)[:2] - house.mean(axis=0)[:2]) < 5.0
    # the house fills a fair part of the picture and lies inside it
    clip = np.c_[house, np.ones(len(house))] @ camera.view_proj(16 / 9).T
    ndc = clip[:, :2] / clip[:, 3:]
    assert (clip[:, 3] > 0).all() and (np.abs(ndc) <= 1).all()
    assert (ndc.max(axis=0) - ndc.min(axis=0)).max() > 0.5
    # the far plane still reaches the ground's far corners
    far_corner = scene.bounds[1]
    assert camera.clip_planes()[1] >= np.linalg.norm(far_corner - camera.eye())


def test_opening_view_of_a_level_without_outliers_is_its_bounding_box():
    from viewer.render.camera import camera_for_scene, geometry_bounds

    scene = quiet(CORNELL)
    assert np.array_equal(geometry_bounds(scene), scene.bounds)
    assert camera_for_scene(scene).extent is None  # the same view and clip planes as framing the box
