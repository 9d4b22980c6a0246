import json

import numpy as np
import pytest

from viewer import constants
from viewer.light import DEFAULT_SUN, LIGHT_KINDS, SunLight, hour, sample_phases


def test_thesis_sample_angles():
    # The thesis bakes sample i of 128 at theta_i = (64 - i) / 64 * pi / 2 (ERRATA 6).
    i = np.arange(128)
    assert np.allclose(SunLight.elevation_param(sample_phases(128)), (64 - i) / 64 * np.pi / 2)


def test_direction_is_unit_and_follows_the_arc():
    sun = SunLight(yaw_deg=0.0)
    p = np.linspace(0, 1, 97, endpoint=False)
    d = sun.direction(p)
    assert d.dtype == np.float64 and d.shape == (97, 3)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.allclose(d[:, 0], 0.0)  # without yaw the arc lies in the y-z plane
    assert np.allclose(sun.direction(0.0), (0, -1, 0))  # sunrise on the -y horizon
    assert np.allclose(sun.direction(0.5), (0, 0, 1))  # noon at the zenith
    assert (d[:, 2] >= -1e-12).all()  # never below the horizon


def test_yaw_rotates_about_z():
    yaw = 30.0
    a, b = SunLight(yaw_deg=0.0).direction(0.2), SunLight(yaw_deg=yaw).direction(0.2)
    c, s = np.cos(np.deg2rad(yaw)), np.sin(np.deg2rad(yaw))
    assert np.allclose(b, [c * a[0] - s * a[1], s * a[0] + c * a[1], a[2]])


@pytest.mark.parametrize("yaw", [0.0, 30.0, -117.5])
def test_float32_batch_matches_the_float64_path(yaw):
    sun = SunLight(yaw_deg=yaw)
    p = np.random.default_rng(1).random(1000)
    fast = sun.directions_f32(p)
    assert fast.dtype == np.float32
    gap = np.linalg.norm(fast.astype(np.float64) - sun.direction(p), axis=1)  # ~ the angle, radians
    assert gap.max() < 1e-6  # float32 sines


@pytest.mark.parametrize("p, h", [(0.0, 6.0), (0.5, 12.0), (0.75, 15.0)])
def test_hour(p, h):
    assert hour(p) == pytest.approx(h)


def test_sky_scale_is_dimmest_at_the_horizon():
    sun = DEFAULT_SUN
    assert sun.sky_scale(0.5) == pytest.approx(1.0)
    assert sun.sky_scale(0.0) == pytest.approx(sun.sky_scale(1.0))
    assert sun.sky_scale(0.0) == pytest.approx(constants.SKY_NIGHT_FRACTION)
    assert sun.sky_scale(0.0) < sun.sky_scale(0.25) < 1.0


def test_sky_factor_is_strength_times_colour_times_scale():
    sun = SunLight(sky_rgb=(0.1, 0.2, 0.4), sky_strength=0.5, sky_night_fraction=0.2)
    for p in (0.0, 0.3, 0.5):
        expected = 0.5 * np.array([0.1, 0.2, 0.4]) * (0.2 + 0.8 * np.sin(np.pi * p))
        assert np.allclose(sun.sky_factor(p), expected, rtol=1e-6)


def test_meta_round_trip_through_json():
    sun = SunLight(yaw_deg=12.5, sun_rgb=(0.5, 0.4, 0.3), sky_rgb=(0.01, 0.02, 0.03), sky_night_fraction=0.1,
                   sky_strength=2.0)
    meta = json.loads(json.dumps({"yaw_deg": 12.5, "sky_strength": 2.0, "lighting": sun.to_meta()}))
    assert SunLight.from_meta(meta) == sun
    assert SunLight.from_meta(json.loads(json.dumps(sun.file_meta()))) == sun


def test_old_files_get_the_defaults():
    assert SunLight.from_meta({"yaw_deg": constants.SUN_YAW_DEG}) == DEFAULT_SUN


def test_identity_changes_with_every_field():
    base = SunLight()
    others = [SunLight(yaw_deg=1.0), SunLight(sun_rgb=(1, 1, 1)), SunLight(sky_rgb=(0, 0, 0)),
              SunLight(sky_night_fraction=0.5), SunLight(sky_strength=0.5)]
    ids = {json.dumps(base.identity(), sort_keys=True)} | {json.dumps(o.identity(), sort_keys=True) for o in others}
    assert len(ids) == 1 + len(others)


def test_registry_holds_the_sun():
    assert LIGHT_KINDS == {"sun": SunLight}


def test_shadowmap_takes_the_bake_files_colours(small_bake, gl_context, ctx):
    """Every mode reads the light from the bake's meta: a bake with a dimmer sun and a redder sky
    is drawn dimmer and redder by the shadow-map baseline too (it once read the constants)."""
    from tests.conftest import make_view_data
    from tests.render.test_modes import shot
    from viewer.render.renderer import Renderer

    meta, arrays = small_bake
    other = json.loads(json.dumps(meta))
    other["lighting"]["sun_rgb"] = [0.5 * c for c in meta["lighting"]["sun_rgb"]]
    other["lighting"]["sky_rgb"] = [0.3, 0.0, 0.0]
    images = []
    for m in (meta, other):
        r = Renderer(gl_context, make_view_data(m, arrays, keep=8))
        try:
            images.append(shot(r, "shadowmap", ctx, phase=0.5, light_only=True)[0].astype(np.float64))
        finally:
            r.release()
    base, dimmed = images
    lit = base.mean(axis=2) > np.percentile(base.mean(axis=2), 80)  # sunlit pixels
    assert dimmed[lit][:, 1].mean() < base[lit][:, 1].mean() - 20  # half the sun: far darker in green
    shade = base.mean(axis=2) < np.percentile(base.mean(axis=2), 20)  # sky-lit pixels
    assert (dimmed[shade][:, 0] - dimmed[shade][:, 2]).mean() > (base[shade][:, 0] - base[shade][:, 2]).mean() + 5
