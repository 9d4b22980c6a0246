"""Emissive materials: the per-texel exitance map (emissiveFactor x strength x
emissiveTexture), next-event estimation toward the emitters with MIS, --emission-scale, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.gltf_files import RawGltf, quad_xz
from tests.bake.test_bounce import _inward, _point_to_parallel_rectangle, _scene
from viewer import constants
from viewer.bake import BakeSettings, bake
from viewer.errors import UserError
from viewer.scene import load_scene
from viewer.scene.builtin import _object_from_quads, box_object

LAMP_HALF, LAMP_HEIGHT, LAMP_EXITANCE = 0.2, 2.9, 10.0


def _lamp_room():
    """A closed grey room (4 x 4 x 3 m) with a block on the floor and a small lamp (0.4 m square,
    exitance 10, facing down) 10 cm under the ceiling: 0.2 % of the room's surface emits."""
    h, z = LAMP_HALF, LAMP_HEIGHT
    lamp = _object_from_quads("lamp", [[(-h, h, z), (h, h, z), (h, -h, z), (-h, -h, z)]], (0.5, 0.5, 0.5))
    walls = _inward(box_object("room", (-2, -2, 0), (2, 2, 3), (0.5, 0.5, 0.5), drop_bottom=False))
    block = box_object("block", (-1.5, -0.5, 0), (-0.5, 0.5, 1.0), (0.5, 0.5, 0.5))
    return _scene("lamp-room", [lamp, walls, block], {"lamp": (LAMP_EXITANCE,) * 3})


LAMP_SETTINGS = dict(resolution=64, samples=2, shadow_rays=4, sky_rays=64, bounces=0, sky_strength=0.0)


def _emission_of_two_seeds(monkeypatch, scene, light_samples, **settings):
    monkeypatch.setattr(constants, "EMISSION_LIGHT_SAMPLES", light_samples)
    out = []
    for seed in (constants.JITTER_SEED, constants.JITTER_SEED + 1000):
        monkeypatch.setattr(constants, "JITTER_SEED", seed)
        result = bake(scene, BakeSettings(**settings), progress=False)
        out.append(result)
    monkeypatch.undo()
    return out


def test_light_samples_agree_with_the_gather_in_the_mean_and_cut_its_noise(monkeypatch):
    """A small lamp: the gather alone (S = 0) finds it with few of its 64 rays. With the light samples
    and MIS the mean stays (within the gather's noise), the floor matches the closed-form form factor,
    and two seeds differ far less."""
    scene = _lamp_room()
    gather = _emission_of_two_seeds(monkeypatch, scene, 0, **LAMP_SETTINGS)
    nee = _emission_of_two_seeds(monkeypatch, scene, constants.EMISSION_LIGHT_SAMPLES, **LAMP_SETTINGS)
    arrays = gather[0].arrays
    mask, pos, normal = arrays["mask"], arrays["position"], arrays["normal"]
    below = mask & (pos[..., 2] < 2.8)  # walls, floor, block: chosen by geometry, not by their light
    g = [r.emission[below][:, 0] for r in gather]
    n = [r.emission[below][:, 0] for r in nee]
    assert nee[0].meta["indirect"]["emission_sampling"]["light_rays"] > 0
    assert gather[0].meta["indirect"]["emission_sampling"]["light_rays"] == 0
    # the mean of each estimator over two seeds; the standard error of the gather's
    se = np.std(g[0] - g[1]) / (2 * np.sqrt(below.sum()))
    mean_g, mean_n = 0.5 * (g[0].mean() + g[1].mean()), 0.5 * (n[0].mean() + n[1].mean())
    assert abs(mean_n - mean_g) < 4 * se + 0.005 * mean_g, (mean_n, mean_g, se)
    # noise: the RMS difference of two seeds
    rms_g = np.sqrt(np.mean((g[0] - g[1]) ** 2))
    rms_n = np.sqrt(np.mean((n[0] - n[1]) ** 2))
    assert rms_g > 8 * rms_n, (rms_g, rms_n)
    # the floor (beside the block) against the closed form
    floor = mask & (normal[..., 2] > 0.9) & (pos[..., 2] < 0.01) & (pos[..., 0] > 0)
    h, z = LAMP_HALF, LAMP_HEIGHT
    expected = LAMP_EXITANCE * np.mean([sum(_point_to_parallel_rectangle(h - sx * x, h - sy * y, z) * 0.25
                                            for sx in (1, -1) for sy in (1, -1)) for x, y in pos[floor][:, :2]])
    got = np.mean([r.emission[floor][:, 0].mean() for r in nee])
    assert abs(got - expected) < 0.02 * expected, (got, expected)


def test_light_samples_keep_the_furnace_right(monkeypatch):
    """Every face emits (a big emitter, all around): with and without light samples the closed box's
    emission is E0 everywhere; the light samples must not bias the near field (box edges, corners)."""
    box = _inward(box_object("box", (-1, -1, -1), (1, 1, 1), (0.5,) * 3, drop_bottom=False))
    scene = _scene("furnace", [box], {"box": (0.2,) * 3})
    for samples in (0, constants.EMISSION_LIGHT_SAMPLES):
        monkeypatch.setattr(constants, "EMISSION_LIGHT_SAMPLES", samples)
        result = bake(scene, BakeSettings(resolution=64, samples=2, shadow_rays=1, sky_rays=64, bounces=0),
                      progress=False)
        e = result.emission[result.arrays["mask"]][:, 0]
        assert abs(e.mean() - 0.2) < 0.002, (samples, e.mean())
        edge = np.abs(result.arrays["position"][result.arrays["mask"]]).max(axis=1) > 0.97
        edge &= (np.abs(result.arrays["position"][result.arrays["mask"]]) > 0.97).sum(axis=1) >= 2
        assert edge.sum() > 50 and abs(e[edge].mean() - 0.2) < 0.006, (samples, e[edge].mean())


CELL_PIXELS = 32
GREY_CODE = 128  # sRGB code of the dim cells: linear 0.2158 (undecoded it would read 0.502)
FACTOR, STRENGTH, LIFT = (1.0, 0.5, 0.25), 2.0, 0.1  # emissiveFactor, emissiveStrength, metres above the floor


def _checker_png() -> bytes:
    """2 x 2 cells: white top-left and bottom-right, grey the other two (image rows from the top)."""
    import io

    from PIL import Image

    cells = np.array([[255, GREY_CODE], [GREY_CODE, 255]], np.uint8)
    img = np.repeat(np.repeat(cells, CELL_PIXELS, 0), CELL_PIXELS, 1)
    out = io.BytesIO()
    Image.fromarray(np.stack([img] * 3, axis=-1)).save(out, format="PNG")
    return out.getvalue()


def _emissive_checker_level(path, strength=STRENGTH, factor=FACTOR, nan_strength=False):
    """A 4 m grey floor and, LIFT above it, a 1 m square facing down whose emission is FACTOR x
    strength x a checker texture (clamped, linear): glTF u runs along +x, v along +z (toward the
    viewer in glTF, -y in dynlight), so image cell (row, col) lies over x in col's half, z in row's."""
    g = RawGltf()
    floor_p, floor_f = quad_xz(4.0)
    lamp_p, lamp_f = quad_xz(1.0, y=LIFT)
    lamp_f = lamp_f[:, ::-1].copy()  # facing down
    uv = ((lamp_p[:, [0, 2]] + 0.5)).astype(np.float32)  # u = x + 1/2, v = z + 1/2
    png = _checker_png()
    view = g.view(png)
    g.doc["images"] = [{"bufferView": view, "mimeType": "image/png"}]
    g.doc["samplers"] = [{"wrapS": 33071, "wrapT": 33071}]
    g.doc["textures"] = [{"source": 0, "sampler": 0}]
    lamp = {"name": "lamp", "emissiveFactor": list(factor), "emissiveTexture": {"index": 0},
            "pbrMetallicRoughness": {"baseColorFactor": [0.1, 0.1, 0.1, 1.0]},
            "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": strength}}}
    g.doc["materials"] = [{"name": "floor", "pbrMetallicRoughness": {"baseColorFactor": [0.5, 0.5, 0.5, 1.0]}}, lamp]
    g.doc["extensionsUsed"] = ["KHR_materials_emissive_strength"]
    g.node(name="floor", mesh=g.mesh([{"attributes": {"POSITION": g.accessor(floor_p)},
                                       "indices": g.accessor(floor_f.reshape(-1), "SCALAR", 5125), "material": 0}]))
    g.node(name="lamp", mesh=g.mesh([{"attributes": {"POSITION": g.accessor(lamp_p),
                                                     "TEXCOORD_0": g.accessor(uv, "VEC2")},
                                      "indices": g.accessor(lamp_f.reshape(-1), "SCALAR", 5125), "material": 1}]))
    out = g.write(path, embed=True)
    if nan_strength:  # what Python's json reads (NaN) but a finite-only writer never produces
        doc = json.loads(out.read_text())
        doc["materials"][1]["extensions"]["KHR_materials_emissive_strength"]["emissiveStrength"] = float("nan")
        out.write_text(json.dumps(doc))
    return out


def test_emissive_texture_casts_its_pattern_and_its_total(tmp_path, capsys):
    scene = load_scene(str(_emissive_checker_level(tmp_path / "lamp.gltf")))
    result = bake(scene, BakeSettings(resolution=128, samples=2, shadow_rays=4, sky_rays=64, bounces=0,
                                      sky_strength=0.0), progress=False)
    assert "not sampled" not in capsys.readouterr().err
    # the emitter's total: factor x strength x the texture's mean in linear light x 1 m^2
    grey = ((GREY_CODE / 255 + 0.055) / 1.055) ** 2.4
    flux = np.asarray(result.meta["indirect"]["emission_sampling"]["flux"])
    expected = np.asarray(FACTOR) * STRENGTH * (1.0 + grey) / 2
    assert np.allclose(flux, expected, rtol=0.01), (flux, expected)
    # the floor under each cell's centre: brighter under the white cells, the factor's colour
    arrays = result.arrays
    pos, normal, mask = arrays["position"], arrays["normal"], arrays["mask"]
    floor = mask & (normal[..., 2] > 0.9) & (pos[..., 2] < 0.01)
    light = {}
    for row in (0, 1):
        for col in (0, 1):
            x, z = -0.25 + 0.5 * col, -0.25 + 0.5 * row  # glTF (x, z) of the cell's centre; dynlight y = -z
            under = floor & (np.abs(pos[..., 0] - x) < 0.12) & (np.abs(pos[..., 1] + z) < 0.12)
            assert under.sum() >= 4
            light[row, col] = result.emission[under].mean(axis=0)
    white = [light[0, 0], light[1, 1]]
    dim = [light[0, 1], light[1, 0]]
    assert min(v[0] for v in white) > 3.0 * max(v[0] for v in dim), light  # measured 3.55
    for v in white + dim:
        assert np.allclose(v / v[0], np.asarray(FACTOR) / FACTOR[0], rtol=0.02)


def test_emission_scale_multiplies_the_emission_and_zero_turns_it_off(tmp_path):
    scene = _lamp_room()
    one = bake(scene, BakeSettings(**LAMP_SETTINGS), progress=False)
    half = bake(scene, BakeSettings(**LAMP_SETTINGS, emission_scale=0.5), progress=False)
    off = bake(scene, BakeSettings(**LAMP_SETTINGS, emission_scale=0.0), progress=False)
    assert np.allclose(half.emission, 0.5 * one.emission, rtol=1e-5, atol=1e-7)
    assert off.emission is None and not off.arrays["samples"].any()  # sun and sky off, the lamp off: dark
    assert one.meta["emission_scale"] == 1.0 and half.meta["emission_scale"] == 0.5
    from viewer.cache import bake_key

    assert bake_key(scene, BakeSettings(**LAMP_SETTINGS)) != bake_key(scene, BakeSettings(**LAMP_SETTINGS,
                                                                                          emission_scale=0.5))


def test_segment_tracing_in_helpers_is_that_of_one_process():
    """The light samples' segments (tfar = their length) traced by helper processes, two batches in
    flight, give what one process gives; a segment stops short of what lies beyond its end."""
    from viewer.bake.parallel import TracePool

    floor = _object_from_quads("floor", [[(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)]], (0.5,) * 3)
    scene = _scene("plane", [floor])
    rng = np.random.default_rng(3)
    n = 20000
    o = np.c_[rng.uniform(-0.9, 0.9, (n, 2)), rng.uniform(0.1, 1.0, n)].astype(np.float32)
    d = np.tile(np.float32([0, 0, -1]), (n, 1))
    length = rng.uniform(0.0, 2.0, n).astype(np.float32)
    origins = o.reshape(n, 1, 3)
    results = []
    for workers in (0, 2):
        with TracePool(scene.triangles, origins, workers=workers) as pool:
            first = pool.submit_segments(o, d, length)
            second = pool.submit_segments(o[::-1].copy(), d, length)
            results.append((pool.collect_segments(first), pool.collect_segments(second), pool.rays))
    (a0, b0, r0), (a1, b1, r1) = results
    assert np.array_equal(a0, a1) and np.array_equal(b0, b1) and r0 == r1 == 2 * n
    assert np.array_equal(a0, length > o[:, 2])  # blocked exactly where the segment reaches the floor


@pytest.mark.parametrize("kwargs", [dict(emission_scale=-1.0), dict(emission_scale=float("nan")),
                                    dict(emission_scale=float("inf")), dict(emission_scale="x")])
def test_bad_emission_scale_is_a_one_line_error(kwargs):
    with pytest.raises(UserError, match="--emission-scale") as info:
        BakeSettings(**kwargs).validate()
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("value", ["-1", "nan", "inf", "x"])
def test_cli_bad_emission_scale_exits_2_and_writes_nothing(tmp_path, capsys, value):
    from viewer.cli import main

    out = tmp_path / "x.npz"
    try:
        code = main(["bake", "--resolution", "16", "--samples", "2", "--quiet", "--out", str(out),
                     "--emission-scale", value])
    except SystemExit as exc:
        code = exc.code
    assert code == 2 and not out.exists()
    err = capsys.readouterr().err.strip()
    assert "--emission-scale" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("make, message", [
    (dict(nan_strength=True), "not finite"),
    (dict(strength=float("inf")), "not finite"),
    (dict(factor=(1.0, -0.5, 0.0)), "negative"),
    (dict(strength=1e39), "overflows"),  # finite, but not as a float32 exitance
])
def test_bad_emissive_values_in_a_file_exit_2_and_write_nothing(tmp_path, capsys, make, message):
    from viewer.cli import main

    path = _emissive_checker_level(tmp_path / "bad.gltf", **make)
    out = tmp_path / "x.npz"
    code = main(["bake", "--scene", str(path), "--resolution", "32", "--samples", "2", "--quiet", "--out", str(out)])
    assert code == 2 and not out.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "emissi" in err[0], err
