"""The atlas and the texel G-buffer (GL-free)."""

import numpy as np
import pytest

from viewer.bake.atlas import build_atlas
from viewer.dilate import dilate, nearest_covered
from viewer.bake.gbuffer import _closest_barycentric, rasterize
from viewer.scene import builtin_scene


def gbuffer_for(name, resolution, jitter=4):
    scene = builtin_scene(name)
    atlas = build_atlas(scene, resolution)
    g = rasterize(atlas.uv, scene.triangles, scene.normals[scene.faces].astype(np.float64), scene.face_normals,
                  atlas.chart, resolution, jitter)
    return scene, atlas, g


@pytest.mark.parametrize("name", ["thesis-room", "five-cubes"])
@pytest.mark.parametrize("resolution", [64, 256])
def test_atlas_fits_and_charts_never_share_a_texel(name, resolution):
    scene, atlas, g = gbuffer_for(name, resolution)
    assert atlas.uv.shape == (len(scene.faces), 3, 2)
    assert atlas.uv.min() >= 0.0 and atlas.uv.max() <= 1.0
    assert (atlas.chart >= 0).all()
    assert g.shared_texels == 0
    # the charts use a fair part of the atlas
    assert g.mask.mean() > 0.4


def test_texel_density_follows_resolution():
    scene = builtin_scene("thesis-room")
    d = [build_atlas(scene, r).texels_per_unit for r in (128, 256, 512)]
    assert d[1] / d[0] == pytest.approx(2.0, rel=0.15)
    assert d[2] / d[1] == pytest.approx(2.0, rel=0.15)


def test_bilinear_taps_never_reach_another_chart():
    """For points all over every triangle, the 4 texels a bilinear fetch reads (after dilation
    from the nearest covered texel) all belong to the triangle's own chart."""
    scene, atlas, g = gbuffer_for("thesis-room", 128)
    res = 128
    texel_chart = np.where(g.mask, atlas.chart[np.maximum(g.face, 0)], -1).reshape(-1)
    source = nearest_covered(g.mask)
    rng = np.random.default_rng(1)
    for f in range(len(scene.faces)):
        w = rng.dirichlet((0.3, 0.3, 0.3), size=400)  # many points near edges and corners
        uv = w @ atlas.uv[f].astype(np.float64) * res - 0.5
        x0, y0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
        for dx in (0, 1):
            for dy in (0, 1):
                x = np.clip(x0 + dx, 0, res - 1)
                y = np.clip(y0 + dy, 0, res - 1)
                charts = texel_chart[source[y * res + x]]
                assert (charts == atlas.chart[f]).all(), f"face {f} reads another chart"


def test_texel_positions_lie_on_their_triangles():
    scene, atlas, g = gbuffer_for("thesis-room", 128)
    faces = g.face[g.mask]
    p = g.position[g.mask].astype(np.float64)
    tri = scene.triangles[faces]
    n = scene.face_normals[faces]
    plane = np.einsum("ij,ij->i", p - tri[:, 0], n)
    assert np.abs(plane).max() < 1e-4
    lo, hi = tri.min(axis=1) - 1e-4, tri.max(axis=1) + 1e-4
    assert ((p >= lo) & (p <= hi)).all()
    assert np.allclose(g.normal[g.mask], n, atol=1e-5)
    # jittered points are on the surface too, and spread inside the texel
    texel_m = 1.0 / atlas.texels_per_unit
    spread = np.linalg.norm(g.points - g.points.mean(axis=0), axis=2)
    assert spread.max() <= 1.5 * texel_m and np.median(spread) > 0.1 * texel_m


def test_covered_area_matches_geometry():
    scene, atlas, g = gbuffer_for("thesis-room", 256)
    # the floor chart: texels whose normal is up and position at z = 0
    floor = g.mask & (np.abs(g.position[..., 2]) < 1e-6) & (g.normal[..., 2] > 0.99)
    area_texels = 100.0 * atlas.texels_per_unit ** 2
    perimeter_texels = 40.0 * atlas.texels_per_unit
    assert area_texels <= floor.sum() <= area_texels + perimeter_texels + 8


def test_closest_barycentric_against_brute_force():
    rng = np.random.default_rng(3)
    a, b, c = (rng.normal(size=(200, 2)) for _ in range(3))
    p = rng.normal(size=(200, 2)) * 2
    bary, d2 = _closest_barycentric(p, a, b, c)
    assert (bary >= -1e-12).all() and np.allclose(bary.sum(axis=1), 1)
    q = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    assert np.allclose(((p - q) ** 2).sum(axis=1), d2)
    # brute force over a dense sampling of each triangle
    w = rng.dirichlet((1, 1, 1), size=4000)
    w = np.vstack([w, np.eye(3)])
    for i in range(0, 200, 20):
        pts = w @ np.stack([a[i], b[i], c[i]])
        assert d2[i] <= ((pts - p[i]) ** 2).sum(axis=1).min() + 1e-12


def test_dilation_fills_from_the_nearest_covered_texel():
    mask = np.zeros((5, 7), bool)
    mask[1:3, 1:3] = True
    mask[4, 6] = True
    image = np.zeros((5, 7, 3), np.uint8)
    image[1:3, 1:3] = 100
    image[4, 6] = 200
    out = dilate(image, mask)
    assert (out[mask] == image[mask]).all()
    assert (out[0, 0] == 100).all() and (out[4, 5] == 200).all() and (out[3, 6] == 200).all()


def test_tiny_triangles_are_charted():
    """xatlas ignores triangles below FLT_EPSILON of area in its own units: a 1 mm x 0.2 mm bevel,
    or a small one under a lightmap scale of 0.25, must still get a chart."""
    from viewer.scene import SceneObject, scene_from_objects
    from viewer.scene.builtin import thesis_room_objects

    objects = thesis_room_objects()
    tiny = np.array([[0, 0, 2.5], [0.001, 0, 2.5], [0, 0.0002, 2.5]], np.float32)
    objects.append(SceneObject("tiny", tiny, np.array([[0, 1, 2]], np.int32),
                               np.tile(np.float32([0, 0, 1]), (3, 1)), (0.5, 0.5, 0.5)))
    scene = scene_from_objects("tiny-bevel", objects, "builtin:test")
    for patterns in ((), (("*", 0.25),)):
        atlas = build_atlas(scene, 128, scale_patterns=patterns)
        assert (atlas.chart >= 0).all() and 0 <= atlas.uv.min() and atlas.uv.max() <= 1


def test_uncharted_triangles_adopt_a_neighbour():
    from viewer.bake.atlas import _adopt_uncharted

    chart = np.array([3, -1, 5, -1])
    faces = np.array([[0, 1, 2], [2, 3, 4], [5, 6, 7], [8, 9, 10]])  # face 1 shares vertex 2 with face 0
    uv = np.arange(4 * 3 * 2, dtype=np.float64).reshape(4, 3, 2)
    _adopt_uncharted(chart, uv, faces)
    assert chart.tolist() == [3, 3, 5, 3]  # face 3 touches nothing: the first charted triangle's chart
    assert np.allclose(uv[1], uv[0].mean(axis=0)) and np.allclose(uv[3], uv[0].mean(axis=0))


# --- charts computed once, packed per density -------------------------------------------------------

def xatlas_input(scene):
    from viewer.bake import atlas as A

    scales, _ = A.object_scales(scene)
    layout = A._Layout(scene, scales, set())
    return layout, layout._xatlas_input


def generate(positions, indices, texels_per_unit):
    """The binding's own generate (charts and pack) at one density: what every try once did."""
    import xatlas

    a = xatlas.Atlas()
    a.add_mesh(positions, indices)
    pack = xatlas.PackOptions()
    pack.padding, pack.bilinear, pack.resolution, pack.texels_per_unit = 1, True, 0, float(texels_per_unit)
    a.generate(xatlas.ChartOptions(), pack)
    _, out_indices, uvs = a[0]
    return a.width, a.height, uvs, out_indices, [np.asarray(a.get_mesh_chart(0, k).faces)
                                                 for k in range(a.get_mesh_chart_count(0))]


@pytest.mark.parametrize("name", ["thesis-room", "five-cubes", "sphere"])
def test_packs_of_charts_computed_once_equal_whole_generates(name):
    """Packing one set of charts at densities in any order gives, bit for bit, what a fresh
    generate (charts recomputed) gives at each density."""
    from viewer.bake.xatlas_native import ChartedMesh, available

    assert available()
    if name == "sphere":
        from tests.gltf_files import bumpy_sphere

        positions, indices = bumpy_sphere(2000)
        positions = positions * 4
    else:
        _, (_, positions, indices) = xatlas_input(builtin_scene(name))
    charted = ChartedMesh(positions, indices.reshape(-1, 3))
    for density in (3.0, 20.0, 7.5, 3.0, 41.0):
        mine, theirs = charted.pack(density, 1), generate(positions, indices, density)
        assert mine[:2] == theirs[:2]
        assert np.array_equal(mine[2], theirs[2]) and mine[2].dtype == theirs[2].dtype
        assert np.array_equal(mine[3], theirs[3])
        assert len(mine[4]) == len(theirs[4]) and all(np.array_equal(a, b) for a, b in zip(mine[4], theirs[4]))


@pytest.mark.parametrize("name, resolution", [("thesis-room", 256), ("five-cubes", 128), ("thesis-room", 64)])
def test_atlas_is_the_one_every_try_recomputing_the_charts_gave(name, resolution, monkeypatch):
    """The search over packs of one set of charts ends in the atlas the binding's generate per try
    gives, and computes the charts once."""
    from viewer.bake import xatlas_native

    made = []
    original = xatlas_native.ChartedMesh.__init__

    def counting(self, *args, **kw):
        made.append(1)
        original(self, *args, **kw)

    monkeypatch.setattr(xatlas_native.ChartedMesh, "__init__", counting)
    scene = builtin_scene(name)
    fast = build_atlas(scene, resolution)
    assert len(made) == 1
    monkeypatch.setattr(xatlas_native, "available", lambda: False)  # the binding's generate per try
    slow = build_atlas(scene, resolution)
    assert len(made) == 1
    assert fast.texels_per_unit == slow.texels_per_unit and fast.chart_count == slow.chart_count
    assert np.array_equal(fast.uv, slow.uv) and np.array_equal(fast.chart, slow.chart)


def test_large_mesh_is_charted_in_groups_and_fits(monkeypatch):
    """Above LARGE_MESH_TRIANGLES the charts are bounded: spatial groups of at most
    LARGE_MESH_GROUP_FACES triangles (no chart crosses one) and a chart area limit."""
    from tests.gltf_files import bumpy_sphere
    from viewer.bake import atlas as A, xatlas_native
    from viewer.scene.model import Material, ObjectInfo, SceneBuilder

    monkeypatch.setattr(A, "LARGE_MESH_TRIANGLES", 4000)
    monkeypatch.setattr(A, "LARGE_MESH_GROUP_FACES", 1500)
    seen = {}
    original = xatlas_native.ChartedMesh.__init__

    def spy(self, positions, indices, max_chart_area=0.0, groups=None):
        seen.update(max_chart_area=max_chart_area, groups=groups)
        original(self, positions, indices, max_chart_area=max_chart_area, groups=groups)

    monkeypatch.setattr(xatlas_native.ChartedMesh, "__init__", spy)
    positions, faces = bumpy_sphere(6000)
    b = SceneBuilder("sphere", "test:sphere", up="z")
    b.add_material(Material("grey"))
    b.add_triangles(b.add_object(ObjectInfo("sphere", "sphere")), 0, positions, faces)
    scene = b.build()
    atlas = build_atlas(scene, 256)
    groups = seen["groups"]
    assert seen["max_chart_area"] > 0 and groups is not None
    assert np.bincount(groups).max() <= 1500 and len(np.unique(groups)) >= 4
    # the groups are compact (halves of a box), and no chart has triangles of two groups
    for c in np.unique(atlas.chart):
        assert len(np.unique(groups[atlas.chart == c])) == 1
    assert atlas.uv.min() >= 0 and atlas.uv.max() <= 1 and (atlas.chart >= 0).all()


# --- a useful density -------------------------------------------------------------------------------

def test_an_atlas_too_small_for_any_texel_is_refused_naming_one_texel_per_metre():
    import re

    from viewer.errors import UserError

    scene = builtin_scene("thesis-room")
    with pytest.raises(UserError, match="shrink into their padding") as info:
        build_atlas(scene, 16)
    message = str(info.value)
    assert "\n" not in message and "one texel per metre" in message
    side = int(re.search(r"--resolution (\d+)", message).group(1))
    assert 16 < side < 64
    density = build_atlas(scene, side).texels_per_unit
    assert density >= 0.9  # the named resolution gives (about) one texel per metre
    assert build_atlas(scene, 32).texels_per_unit > 1.0  # and a useful atlas is not refused


@pytest.mark.soak
def test_a_230k_triangle_model_gets_its_atlas_in_under_30_s():
    """The target for large models: a finely tessellated, curved 230k-triangle model (one generate
    of it used to run for more than ten minutes, and the search made several)."""
    import time

    from tests.gltf_files import bumpy_sphere
    from viewer.scene.model import Material, ObjectInfo, SceneBuilder

    positions, faces = bumpy_sphere(230_000)
    b = SceneBuilder("sphere", "test:sphere", up="z")
    b.add_material(Material("grey"))
    b.add_triangles(b.add_object(ObjectInfo("sphere", "sphere")), 0, positions, faces)
    scene = b.build()
    start = time.perf_counter()
    atlas = build_atlas(scene, 1024)
    assert time.perf_counter() - start < 30
    assert len(scene.faces) > 220_000 and atlas.texels_per_unit > 0 and (atlas.chart >= 0).all()
