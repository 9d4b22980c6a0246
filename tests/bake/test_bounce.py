"""Bounce light: furnace, a closed-form form factor, energy, noise, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from viewer import constants
from viewer.bake import BakeSettings, bake
from viewer.color import decode_u8
from viewer.errors import UserError
from viewer.scene.builtin import SceneObject, _object_from_quads, box_object, floor_object, scene_from_objects
from viewer.scene.model import Material, ObjectInfo, SceneBuilder


def _inward(obj: SceneObject) -> SceneObject:
    """The object with its faces turned around (a box seen from inside)."""
    return SceneObject(obj.name, obj.positions, obj.faces[:, ::-1].copy(), -obj.normals, obj.albedo)


def _scene(name, objects, emissive=None, double_sided=()):
    """A Scene of one-colour objects; ``emissive`` {object name: linear exitance RGB};
    ``double_sided`` names of objects whose material is double-sided."""
    emissive = emissive or {}
    builder = SceneBuilder(name, f"test:{name}", up="z", options={"format": "test", "name": name})
    for obj in objects:
        index = builder.add_object(ObjectInfo(name=obj.name, mesh=obj.name))
        material = builder.add_material(Material(name=obj.name, base_color=(*obj.albedo, 1.0),
                                                 emissive=tuple(emissive.get(obj.name, (0.0, 0.0, 0.0))),
                                                 double_sided=obj.name in double_sided))
        builder.add_triangles(index, material, obj.positions, obj.faces, obj.normals)
    return builder.build()


def _light(result):
    """(N, T, 3) linear light of the covered texels."""
    return decode_u8(result.arrays["samples"])[:, result.arrays["mask"]]


SMALL = dict(resolution=64, samples=4, shadow_rays=1, sky_rays=64)


def _furnace(albedo, emit, bounces):
    box = _inward(box_object("box", (-1, -1, -1), (1, 1, 1), (albedo,) * 3, drop_bottom=False))
    scene = _scene("furnace", [box], {"box": (emit,) * 3})
    return bake(scene, BakeSettings(**SMALL, bounces=bounces), progress=False)


@pytest.mark.parametrize("bounces", [0, 1, 2, 3])
def test_furnace_matches_the_geometric_series(bounces):
    a, e0 = 0.5, 0.2
    result = _furnace(a, e0, bounces)
    light = _light(result)
    expected = e0 * (1 - a ** (bounces + 1)) / (1 - a)
    assert abs(np.median(light) - expected) < 0.02 * expected
    assert np.quantile(np.abs(light - expected), 0.95) < 0.04 * expected


def test_furnace_converges_to_e0_over_one_minus_albedo():
    a, e0 = 0.5, 0.2
    light = _light(_furnace(a, e0, 24))
    assert abs(np.median(light) - e0 / (1 - a)) < 0.02 * e0 / (1 - a)


def _point_to_parallel_rectangle(half_a, half_b, height):
    """Form factor from a point to a parallel rectangle of half-sides half_a, half_b centred above it
    at distance height (four corner rectangles, Howell's catalogue C-11)."""
    a, b = half_a / height, half_b / height
    one = (a / np.sqrt(1 + a * a) * np.arctan(b / np.sqrt(1 + a * a))
           + b / np.sqrt(1 + b * b) * np.arctan(a / np.sqrt(1 + b * b))) / (2 * np.pi)
    return 4 * one


@pytest.mark.parametrize("double_sided", [False, True])
def test_emission_from_a_facing_square_matches_the_closed_form_form_factor(double_sided):
    """A black, emissive square (exitance 1) 1 m above the centre of a black floor inside a black
    box, the sun and the sky blocked: the floor's light under it is the point-to-rectangle form factor.
    Double-sided: the rays hit either of two coincident triangles, the back copy's back is its front."""
    h, half = 1.0, 0.5
    corners = [(-half, half, h), (half, half, h), (half, -half, h), (-half, -half, h)]  # facing down
    if double_sided:  # facing up: the floor sees its back copy
        corners = corners[::-1]
    emitter = _object_from_quads("emitter", [corners], (0.0, 0.0, 0.0))
    floor = _object_from_quads("floor", [[(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)]], (0.0, 0.0, 0.0))
    room = _inward(box_object("room", (-2.01, -2.01, -0.01), (2.01, 2.01, 3), (0.0, 0.0, 0.0), drop_bottom=False))
    scene = _scene("facing", [emitter, floor, room], {"emitter": (1.0, 1.0, 1.0)},
                   double_sided=("emitter",) if double_sided else ())
    result = bake(scene, BakeSettings(resolution=128, samples=2, shadow_rays=1, sky_rays=256, bounces=1),
                  progress=False)
    pos = result.arrays["position"]
    normal = result.arrays["normal"]
    mask = result.arrays["mask"]
    centre = mask & (np.abs(pos[..., 0]) < 0.15) & (np.abs(pos[..., 1]) < 0.15) & (normal[..., 2] > 0.9) \
        & (np.abs(pos[..., 2]) < 0.01)
    assert centre.sum() >= 4
    light = decode_u8(result.arrays["samples"])[:, centre].mean()
    expected = np.mean([_point_to_parallel_rectangle(half - x, half - y, h) * 0.25
                        + _point_to_parallel_rectangle(half + x, half - y, h) * 0.25
                        + _point_to_parallel_rectangle(half - x, half + y, h) * 0.25
                        + _point_to_parallel_rectangle(half + x, half + y, h) * 0.25
                        for x, y in pos[centre][:, :2]])
    assert abs(light - expected) < 0.04 * expected, (light, expected)


def _room(floor_albedo=(0.7, 0.7, 0.68)):
    return scene_from_objects("room", [
        floor_object(floor_albedo),
        box_object("cube", (-1, -1, 0), (1, 1, 2), (0.80, 0.32, 0.25)),
        box_object("west-wall", (-5.2, -5, 0), (-5, 5, 3), (0.85, 0.82, 0.75)),
    ], source="test:room")


ROOM = dict(resolution=96, samples=8, shadow_rays=2, sky_rays=64)


def test_bounces_only_add_light_and_more_bounces_are_never_darker():
    scene = _room()
    previous = None
    for b in range(4):
        light = _light(bake(scene, BakeSettings(**ROOM, bounces=b), progress=False))
        if previous is not None:
            assert (light >= previous - 1e-6).all()
            assert light.mean() > previous.mean()
        previous = light


def test_black_surfaces_add_nothing():
    black = scene_from_objects("black", [
        floor_object((0.0, 0.0, 0.0)),
        box_object("cube", (-1, -1, 0), (1, 1, 2), (0.0, 0.0, 0.0)),
    ], source="test:black")
    direct = bake(black, BakeSettings(**ROOM, bounces=0), progress=False)
    bounced = bake(black, BakeSettings(**ROOM, bounces=3), progress=False)
    assert np.array_equal(direct.arrays["samples"], bounced.arrays["samples"])


def test_bounce_light_of_two_gather_seeds_differs_by_under_two_percent(monkeypatch):
    """The gather rays are the sky rays: their frames' seed is JITTER_SEED + 1 (raytrace.sky_frames)."""
    scene = _room()
    settings = dict(resolution=128, samples=8, shadow_rays=2, sky_rays=constants.SKY_RAYS)
    bounce = []
    for seed in (constants.JITTER_SEED, constants.JITTER_SEED + 1000):
        monkeypatch.setattr(constants, "JITTER_SEED", seed)
        result = bake(scene, BakeSettings(**settings, bounces=constants.BOUNCES), progress=False)
        bounce.append(result.indirect_mean[result.arrays["mask"]])  # linear, before the 8-bit encoding
    rms = np.sqrt(np.mean((bounce[0] - bounce[1]) ** 2))
    assert rms < 0.02 * np.mean(bounce[0]), (rms, np.mean(bounce[0]))


def test_sky_strength_scales_the_sky_and_zero_is_the_sun_alone():
    scene = _room()
    one = _light(bake(scene, BakeSettings(**ROOM, bounces=0), progress=False))
    none = _light(bake(scene, BakeSettings(**ROOM, bounces=0, sky_strength=0.0), progress=False))
    two = _light(bake(scene, BakeSettings(**ROOM, bounces=0, sky_strength=2.0), progress=False))
    assert none.mean() < one.mean() < two.mean()


def test_meta_records_the_indirect_settings():
    result = bake(_room(), BakeSettings(**ROOM, bounces=2), progress=False)
    meta = result.meta
    assert meta["bounces"] == 2 and meta["sky_strength"] == 1.0
    ind = meta["indirect"]
    assert ind["gather_rays"] == ROOM["sky_rays"] and len(ind["energy_fractions"]) == 2
    assert ind["energy_fractions"][0] > ind["energy_fractions"][1] > 0
    assert result.stats.gather_rays > 0 and result.stats.bounce_s > 0


@pytest.mark.parametrize("kwargs, message", [
    (dict(bounces=-1), "--bounces"), (dict(bounces=65), "--bounces"), (dict(bounces=1.5), "--bounces"),
    (dict(sky_strength=-0.1), "--sky-strength"), (dict(sky_strength=float("nan")), "--sky-strength"),
    (dict(sky_strength=float("inf")), "--sky-strength"),
])
def test_bad_settings_are_one_line_errors(kwargs, message):
    with pytest.raises(UserError, match=message) as info:
        BakeSettings(**kwargs).validate()
    assert "\n" not in str(info.value)


def test_non_finite_emission_is_a_one_line_error():
    box = _inward(box_object("box", (-1, -1, -1), (1, 1, 1), (0.5,) * 3, drop_bottom=False))
    scene = _scene("bad", [box], {"box": (float("nan"), 0.0, 0.0)})
    with pytest.raises(UserError, match="emissive") as info:
        bake(scene, BakeSettings(**SMALL, bounces=1), progress=False)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("args, message", [
    (["--bounces", "-1"], "--bounces"), (["--bounces", "x"], "--bounces"), (["--sky-strength", "nan"], "--sky-strength"),
    (["--sky-strength", "-1"], "--sky-strength"),
])
def test_cli_bad_values_exit_2_and_write_nothing(tmp_path, capsys, args, message):
    from viewer.cli import main

    out = tmp_path / "x.npz"
    try:
        code = main(["bake", "--resolution", "16", "--samples", "2", "--quiet", "--out", str(out), *args])
    except SystemExit as exc:  # argparse's own refusals
        code = exc.code
    assert code == 2 and not out.exists()
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_the_denoise_box_is_the_prefilters_chart_box():
    from viewer.bake.bounce import _chart_box, _chart_taps
    from viewer.codec.prefilter import chart_box_blur

    rng = np.random.default_rng(3)
    chart = rng.integers(-1, 3, size=(1, 1)).repeat(20, 0).repeat(24, 1)
    chart[:7, :9], chart[12:, 5:17], chart[3:5, 20:] = 1, 2, -1
    layers = rng.random((3, 20, 24, 3)).astype(np.float32)
    count, taps = _chart_taps(chart, 5)
    assert np.allclose(_chart_box(layers, count, taps, 5), chart_box_blur(layers, chart, 5), atol=1e-6)


def _reference_gather(tracer, origins, frame, local, first, gather, a):
    """gather_free_count written plainly (one full-size numpy pass per step, as the bake first had it)."""
    t, m = origins.shape[:2]
    free = np.zeros(t, dtype=np.int32)
    face_uv, twin, res = gather["face_uv"], gather.get("face_twin"), int(gather["resolution"])
    f = frame.reshape(t, 3, 3)  # f[i, axis] = (tx, ty, n)[axis]
    for k in range(len(local)):
        l0, l1, l2 = local[k]
        d = np.ascontiguousarray((f[:, :, 0] * l0 + f[:, :, 1] * l1) + f[:, :, 2] * l2)  # float32, in this order
        out = tracer.closest(np.ascontiguousarray(origins[:, (first + k) % m]), d)
        prim = out["primID"]
        hit = prim >= 0
        free += ~hit
        is_back = hit & (np.einsum("ij,ij->i", d, out["Ng"]) > 0.0)
        p, u, v = np.maximum(prim, 0), out["u"], out["v"]
        if twin is not None and is_back.any():
            turn = is_back & (twin[p] >= 0)
            p = np.where(turn, twin[p], p)
            u, v = np.where(turn, v, u), np.where(turn, u, v)
            is_back &= ~turn
        front = hit & ~is_back
        c = face_uv[p]
        x = np.clip((c[:, 0] + c[:, 1] * u + c[:, 2] * v).astype(np.int32), 0, res - 1)
        y = np.clip((c[:, 3] + c[:, 4] * u + c[:, 5] * v).astype(np.int32), 0, res - 1)
        gather["hits"][first + k, a:a + t] = np.where(front, y * res + x, -1)
        gather["back"][a:a + t] += is_back
        if gather.get("face_emit") is not None:
            gather["emit"][a:a + t] += gather["face_emit"][p] * front[:, None]
    return free.astype(np.float32)


def test_the_gathers_hit_mapping_is_the_plain_one(monkeypatch):
    """raytrace.gather_free_count (blocks, clip-mode takes, the front hits alone mapped, twins turned
    on the back hits only) gives exactly the hits, back-face counts, emission and free counts of the plain
    numpy mapping, over several blocks with a short last one, on double-sided emitting faces and
    with atlas coordinates that need clipping. A quarter of the origins lie above the room: their
    rays up miss, those down hit the back of its ceiling."""
    from viewer.bake import bounce
    from viewer.bake.raytrace import OcclusionTracer, gather_free_count, sky_directions, sky_frames

    half = 0.5
    emitter = _object_from_quads("emitter", [[(-half, half, 1), (half, half, 1), (half, -half, 1), (-half, -half, 1)]],
                                 (0.2, 0.2, 0.2))
    floor = _object_from_quads("floor", [[(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)]], (0.5, 0.5, 0.5))
    room = _inward(box_object("room", (-2.01, -2.01, -0.01), (2.01, 2.01, 3), (0.5, 0.5, 0.5), drop_bottom=False))
    scene = _scene("gather", [emitter, floor, room], {"emitter": (1.0, 0.5, 0.25)}, double_sided=("emitter",))
    twin = bounce.face_twins(scene)
    assert twin is not None
    rng = np.random.default_rng(3)
    t, m, res, rays, a = 20000, 3, 64, 12, 700
    origins = np.ascontiguousarray(np.c_[rng.uniform(-1.9, 1.9, (t * m, 2)), rng.uniform(0.01, 4.0, t * m)]
                                   .reshape(t, m, 3), dtype=np.float32)
    normals = rng.normal(size=(t, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    frame, local = sky_frames(normals), sky_directions(rays)
    f = len(scene.faces)
    face_uv = rng.uniform(-0.1 * res, 1.1 * res, (f, 6)).astype(np.float32)  # some texels off the atlas
    row_of_texel = rng.integers(0, a + t, res * res).astype(np.int32)
    emit = np.asarray([m.emissive for m in scene.materials], np.float32).reshape(-1, 3)[scene.face_material]
    results = []
    tracer = OcclusionTracer(scene.triangles)
    for fn in (_reference_gather, gather_free_count):
        gather = {"face_uv": face_uv, "row_of_texel": row_of_texel, "resolution": res, "face_twin": twin,
                  "face_emit": emit, "hits": np.full((rays, a + t), -7, dtype=np.int32),
                  "fronts": np.zeros(a + t, dtype=np.int32),
                  "back": np.zeros(a + t, dtype=np.int32), "emit": np.zeros((a + t, 3), dtype=np.float32)}
        monkeypatch.setattr(constants, "GATHER_BLOCK", 1536)
        free = np.concatenate([fn(tracer, origins, frame, local[first:first + 5], first, gather, a)[None]
                               for first in range(0, rays, 5)]).sum(axis=0)
        results.append((gather, free))
    (ref, free_ref), (got, free_got) = results
    assert np.array_equal(free_ref, free_got)
    for key in ("hits", "back", "emit"):
        assert np.array_equal(ref[key], got[key]), key
    assert np.array_equal(got["fronts"][a:], (got["hits"][:, a:] >= 0).sum(axis=0))  # counted as traced
    hits = got["hits"][:, a:]
    assert np.all(got["hits"][:, :a] == -7)  # other processes' rows untouched
    assert 0.05 < (hits == -1).mean() < 0.95 and got["back"][a:].sum() > 0 and got["emit"][a:].sum() > 0


def _nearest_plainly(valid, xy, chart):
    """fill_from_chart by brute force: every valid texel of the chart measured."""
    fill = np.arange(len(valid))
    order = xy[:, 1] * (xy[:, 0].max() + 1) + xy[:, 0]  # atlas order
    for i in np.flatnonzero(~valid):
        cand = np.flatnonzero(valid & (chart == chart[i]))
        if len(cand):
            d2 = ((xy[cand] - xy[i]) ** 2).sum(axis=1)
            tied = cand[d2 == d2.min()]
            fill[i] = tied[np.argmin(order[tied])]
    return fill


def test_fill_from_chart_is_the_nearest_valid_texel_of_the_chart_ties_to_the_first_in_atlas_order():
    """Texels inside geometry take the light of the nearest valid texel of their own chart; of
    equally near ones the first in the atlas's row order; a chart with no valid texel keeps its
    own. Against brute force on random charts, holes and coverages (many exact ties on a grid)."""
    from viewer.bake.bounce import fill_from_chart

    rng = np.random.default_rng(5)
    ties = 0
    for trial in range(40):
        h, w = rng.integers(2, 40, 2)
        yy, xx = np.mgrid[0:h, 0:w]
        chart_image = (xx * rng.integers(1, 4) // w) + 3 * (yy * rng.integers(1, 3) // h)
        covered = rng.random((h, w)) < 0.85
        xy = np.column_stack([xx[covered], yy[covered]])
        chart = chart_image[covered]
        perm = rng.permutation(len(xy))  # rows in any order
        xy, chart = xy[perm], chart[perm]
        valid = rng.random(len(xy)) < rng.choice([0.03, 0.3, 0.9])
        got = fill_from_chart(valid, xy, chart)
        assert np.array_equal(got, _nearest_plainly(valid, xy, chart)), trial
        assert np.all(chart[got] == chart) and np.all(got[valid] == np.flatnonzero(valid))
        for i in np.flatnonzero(~valid):  # count the texels that had a choice to make
            cand = np.flatnonzero(valid & (chart == chart[i]))
            if len(cand):
                d2 = ((xy[cand] - xy[i]) ** 2).sum(axis=1)
                ties += (d2 == d2.min()).sum() > 1
    assert ties > 100


def test_build_operator_is_the_plain_sparse_matrix_of_the_hits():
    """The CSR operator (compiled loops on threads, counts as traced or counted afresh) is the one
    scipy builds from the plain list of (texel, hit texel's row) pairs in ray order, divided by M,
    with the rows of texels inside geometry (more than BACKFACE_INVALID back hits) empty."""
    import scipy.sparse

    from viewer.bake.bounce import build_operator

    rng = np.random.default_rng(8)
    m, res = 16, 400
    t = 150_000  # enough rows for two threads
    hits = np.where(rng.random((m, t)) < 0.3, rng.integers(0, res * res, (m, t)), -1).astype(np.int32)  # texels
    row_of_texel = rng.integers(0, t, res * res).astype(np.int32)
    back = rng.integers(0, m // 2 + 1, t).astype(np.int32)
    texels = rng.permutation(res * res)[:t]
    chart = (texels % res) // 100
    invalid = back / m > constants.BACKFACE_INVALID
    rows, ks = np.nonzero(hits.T >= 0)  # row-major: each texel's hits in ray order
    keep = ~invalid[rows]
    plain = scipy.sparse.csr_matrix((np.full(keep.sum(), 1.0 / m, dtype=np.float32),
                                     row_of_texel[hits.T[rows[keep], ks[keep]]], np.r_[0, np.cumsum(
                                         np.bincount(rows[keep], minlength=t))]), shape=(t, t))
    for fronts in (True, False):
        traced = {"hits": hits, "back": back}
        if fronts:
            traced["fronts"] = (hits >= 0).sum(axis=0).astype(np.int32)
        g = build_operator(traced, m, texels, chart, res, row_of_texel)
        assert np.array_equal(g.operator.indptr, plain.indptr) and np.array_equal(g.operator.indices, plain.indices)
        assert np.array_equal(g.operator.data, plain.data) and g.operator.data.dtype == np.float32
        assert np.array_equal(g.invalid, invalid) and invalid.any() and not invalid.all()
        assert np.all(np.diff(g.operator.indptr)[invalid] == 0)
