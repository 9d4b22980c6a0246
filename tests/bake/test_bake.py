"""The bake: shadows where geometry puts them, Lambert over the cycle, no seams, robustness."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from tests.conftest import SMALL_RESOLUTION, SMALL_SAMPLES, decode_green
from viewer import constants
from viewer.color import decode_u8, encode_u8
from viewer.light import sky_scale

BOXES = {  # (lo, hi) of the thesis-room's occluders, from docs/formats.md
    "cube": ((-1, -1, 0), (1, 1, 2)),
    "west-wall": ((-5.2, -5, 0), (-5, 5, 3)),
    "north-wall": ((-5.2, 5, 0), (5, 5.2, 3)),
}


def shadow_distance(points_xy, box, toward_sun):
    """Signed distance (m) from floor points to the box's shadow on z = 0 (< 0 inside).

    The shadow of a box along a direction is the convex hull of its 8 projected corners.
    """
    lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    projected = corners[:, :2] - toward_sun[:2] * (corners[:, 2:] / toward_sun[2])
    hull = ConvexHull(projected)
    # equations: unit normal . x + offset <= 0 inside; the largest is the signed distance
    # (exact inside, a lower bound of the distance outside: fine for "well outside" tests)
    return (points_xy @ hull.equations[:, :2].T + hull.equations[:, 2]).max(axis=1)


def floor_texels(meta, arrays):
    mask = arrays["mask"] & (np.abs(arrays["position"][..., 2]) < 1e-5) & (arrays["normal"][..., 2] > 0.999)
    inside = (np.abs(arrays["position"][..., 0]) < 5) & (np.abs(arrays["position"][..., 1]) < 5)
    return np.flatnonzero((mask & inside).reshape(-1))


def direct_fraction(meta, arrays, i, texels):
    """Sun visibility of texels at sample i, recovered from the stored value (green channel)."""
    d = arrays["toward_sun"][i].astype(np.float64)
    n = arrays["normal"].reshape(-1, 3)[texels].astype(np.float64)
    value = decode_green(arrays["samples"][i].reshape(-1, 3)[texels]).astype(np.float64)
    sky = arrays["sky_visibility"].reshape(-1)[texels] * sky_scale(arrays["phase"][i]) * constants.SKY_RGB[1]
    return (value - sky) / (constants.SUN_RGB[1] * np.maximum(n @ d, 1e-6))


@pytest.mark.parametrize("i", [2, 4, 6, 10, 12, 14])  # not noon: the shadow hides under the cube
def test_shadows_are_where_geometry_says(small_bake, i):
    meta, arrays = small_bake
    texels = floor_texels(meta, arrays)
    xy = arrays["position"].reshape(-1, 3)[texels, :2].astype(np.float64)
    d = arrays["toward_sun"][i].astype(np.float64)
    margin = 1.5 / meta["atlas"]["texels_per_unit"]  # metres: 1.5 texels
    dist = {name: shadow_distance(xy, box, d) for name, box in BOXES.items()}
    visible = direct_fraction(meta, arrays, i, texels)
    under_cube = (np.abs(xy) < 1 + margin).all(axis=1)
    in_cube_shadow = (dist["cube"] < -margin) & ~under_cube
    well_lit = np.all([dist[name] > margin for name in BOXES], axis=0)
    assert in_cube_shadow.sum() > 20 and well_lit.sum() > 200
    assert visible[in_cube_shadow].max() < 0.05, "texels inside the cube's shadow are lit"
    assert visible[well_lit].min() > 0.95, "texels well outside every shadow are dark"


def test_unoccluded_floor_texel_follows_lambert(small_bake):
    meta, arrays = small_bake
    texels = floor_texels(meta, arrays)
    xy = arrays["position"].reshape(-1, 3)[texels, :2].astype(np.float64)
    pick = np.argmin(np.linalg.norm(xy - (3.0, -3.0), axis=1))
    texel = texels[pick]
    margin = 2.0 / meta["atlas"]["texels_per_unit"]
    checked = 0
    for i in range(1, SMALL_SAMPLES):
        d = arrays["toward_sun"][i].astype(np.float64)
        if min(shadow_distance(xy[pick:pick + 1], box, d)[0] for box in BOXES.values()) < margin:
            continue  # in (or near) some shadow at this phase
        linear = (np.asarray(constants.SUN_RGB) * max(d[2], 0.0)
                  + np.asarray(constants.SKY_RGB) * arrays["sky_visibility"].reshape(-1)[texel]
                  * sky_scale(arrays["phase"][i]))
        stored = arrays["samples"][i].reshape(-1, 3)[texel].astype(int)
        assert np.abs(stored - encode_u8(linear).astype(int)).max() <= 1, f"sample {i}"
        checked += 1
    assert checked >= SMALL_SAMPLES // 2
    # and the direct part really is N.L: brighter toward noon, symmetric about it
    value = decode_u8(arrays["samples"][:, :, :, 1].reshape(SMALL_SAMPLES, -1)[:, texel])
    assert value[SMALL_SAMPLES // 2] > value[SMALL_SAMPLES // 4] > value[1]


def test_sky_visibility_is_lower_in_corners(small_bake):
    meta, arrays = small_bake
    texels = floor_texels(meta, arrays)
    pos = arrays["position"].reshape(-1, 3)[texels]
    sky = arrays["sky_visibility"].reshape(-1)[texels]
    open_floor = sky[np.linalg.norm(pos[:, :2] - (3.5, -3.5), axis=1) < 0.5].mean()
    corner = sky[np.linalg.norm(pos[:, :2] - (-4.8, 4.8), axis=1) < 0.3].mean()
    by_cube = sky[(np.abs(pos[:, 0] - 1.15) < 0.1) & (np.abs(pos[:, 1]) < 0.5)].mean()
    assert open_floor > 0.95
    assert corner < 0.7 and corner < by_cube < open_floor


def bilinear(image, uv):
    """Bilinear fetch from (H, W) image at uv (n, 2) in [0, 1], texel centres at (i + 0.5) / W."""
    h, w = image.shape
    x = uv[:, 0] * w - 0.5
    y = uv[:, 1] * h - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    def at(yy, xx):
        return image[np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)]
    return ((1 - fx) * (1 - fy) * at(y0, x0) + fx * (1 - fy) * at(y0, x0 + 1)
            + (1 - fx) * fy * at(y0 + 1, x0) + fx * fy * at(y0 + 1, x0 + 1))


def test_no_dark_seams_along_chart_borders(small_bake):
    """On the sunlit inner face of the west wall, what a bilinear fetch returns just inside
    the chart's border is not darker than what it returns two texels further in."""
    from viewer.scene import builtin_scene

    meta, arrays = small_bake
    scene = builtin_scene("thesis-room")
    faces = scene.object_faces("west-wall")
    inner = faces[np.abs(scene.face_normals[faces] - (1, 0, 0)).max(axis=1) < 1e-6]
    assert len(inner) == 2
    i = 5  # morning: the sun is on the +x side, high enough that no shadow reaches the wall
    assert arrays["toward_sun"][i][0] > 0.25
    image = arrays["samples"][i][..., 1].astype(np.float64)
    uv = arrays["uv"][inner].astype(np.float64)  # (2, 3, 2)
    res = image.shape[0]
    centre = uv.reshape(-1, 2).mean(axis=0)
    # the quad's outer border: its four corners in UV are the extreme points of both triangles
    corners = np.unique(np.round(uv.reshape(-1, 2), 7), axis=0)
    hull = ConvexHull(corners)
    worst = 0.0
    for simplex in hull.simplices:
        a, b = corners[simplex[0]], corners[simplex[1]]
        t = np.linspace(0.02, 0.98, 40)[:, None]
        edge = a + t * (b - a)
        inward = centre - (a + b) / 2
        normal = np.array([-(b - a)[1], (b - a)[0]])
        normal *= np.sign(normal @ inward) / np.linalg.norm(normal)
        near = bilinear(image, edge + normal * (0.1 / res))
        far = bilinear(image, edge + normal * (2.1 / res))
        worst = max(worst, float((far - near).max()))
    assert worst <= 10.0, f"a chart border is {worst:.0f}/255 darker than two texels inside"
    assert image.max() > 150  # the wall really is sunlit


def test_meta_and_arrays_follow_the_spec(small_bake):
    meta, arrays = small_bake
    assert meta["format"] == "dynlight-bake" and isinstance(meta["version"], int)
    assert meta["encoding"] == "srgb8" and meta["N"] == SMALL_SAMPLES
    n, h, w = SMALL_SAMPLES, SMALL_RESOLUTION, SMALL_RESOLUTION
    assert arrays["samples"].shape == (n, h, w, 3) and arrays["samples"].dtype == np.uint8
    assert np.allclose(arrays["phase"], np.arange(n) / n)
    assert np.allclose(np.linalg.norm(arrays["toward_sun"], axis=1), 1, atol=1e-6)
    assert np.allclose(np.linalg.norm(arrays["normal"][arrays["mask"]], axis=1), 1, atol=1e-5)
    assert (arrays["position"][~arrays["mask"]] == 0).all()


def test_split_shares_cover_every_row_once():
    from viewer.bake.parallel import _split

    rows = [(0, 5), (9, 10), (20, 37), (40, 41)]
    for parts in (1, 2, 3, 7):
        shares = _split(rows, parts)
        assert len(shares) == parts
        got = [r for share in shares for a, b in share for r in range(a, b)]
        assert got == [r for a, b in rows for r in range(a, b)]
        sizes = [sum(b - a for a, b in share) for share in shares]
        assert max(sizes) - min(sizes) <= 1


def test_trace_pool_gives_the_rays_of_one_process():
    """Helper processes trace exactly what one process would, ray for ray (sun and sky)."""
    from viewer.bake.parallel import TracePool
    from viewer.bake.raytrace import sky_frames, sky_visibility
    from viewer.scene import builtin_scene

    scene = builtin_scene("thesis-room")
    rng = np.random.default_rng(7)
    t, m = 3000, 4
    origins = np.ascontiguousarray(np.c_[rng.uniform(-5, 5, (t * m, 2)), np.full(t * m, 0.002)]
                                   .reshape(t, m, 3), dtype=np.float32)
    normals = np.tile(np.float32([0, 0, 1]), (t, 1))
    sun = np.float32([0.5, -0.3, 0.4])
    sun /= np.linalg.norm(sun)
    rows = [(0, 700), (900, 2500), (2600, 3000)]
    results = []
    other = -sun * np.float32([1, 1, -1])
    for workers in (0, 2):
        with TracePool(scene.triangles, origins, sky_frames(normals), workers=workers) as pool:
            assert pool.workers == workers
            pool.submit_sun(rows, sun, 0)
            pool.submit_sun(rows[:1], other, 1)  # two samples in flight, as the bake has them
            first, second = pool.collect(0), pool.collect(1)
            results.append((first, second, sky_visibility(pool, origins, normals, 16), pool.rays))
    (sun0, other0, sky0, rays0), (sun1, other1, sky1, rays1) = results
    assert np.array_equal(sun0, sun1) and np.array_equal(other0, other1) and np.array_equal(sky0, sky1)
    assert rays0 == rays1 and not np.array_equal(sun0[:700], other0[:700])
    assert rays0 == (700 + 1600 + 400 + 700) * m + t * 16
    assert 0.05 < (sun0[:700] < 1).mean() < 0.95  # the cube's shadow falls on some of them
    assert np.all(sun0[700:900] == 0)  # rows not asked for stay 0
