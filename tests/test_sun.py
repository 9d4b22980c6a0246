import numpy as np
import pytest

from viewer import sun


def test_thesis_sample_angles():
    # The thesis bakes sample i of 128 at theta_i = (64 - i) / 64 * pi / 2 (ERRATA 6).
    i = np.arange(128)
    assert np.allclose(sun.elevation_param(sun.sample_phases(128)), (64 - i) / 64 * np.pi / 2)


def test_toward_sun_is_unit_and_follows_the_arc():
    p = np.linspace(0, 1, 97, endpoint=False)
    d = sun.toward_sun(p, yaw_deg=0.0)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.allclose(d[:, 0], 0.0)  # without yaw the arc lies in the y-z plane
    assert np.allclose(sun.toward_sun(0.0, 0.0), (0, -1, 0))  # sunrise on the -y horizon
    assert np.allclose(sun.toward_sun(0.5, 0.0), (0, 0, 1))  # noon at the zenith
    assert (d[:, 2] >= -1e-12).all()  # never below the horizon


def test_yaw_rotates_about_z():
    yaw = 30.0
    a, b = sun.toward_sun(0.2, 0.0), sun.toward_sun(0.2, yaw)
    c, s = np.cos(np.deg2rad(yaw)), np.sin(np.deg2rad(yaw))
    assert np.allclose(b, [c * a[0] - s * a[1], s * a[0] + c * a[1], a[2]])


@pytest.mark.parametrize("p, h", [(0.0, 6.0), (0.5, 12.0), (0.75, 15.0)])
def test_hour(p, h):
    assert sun.hour(p) == pytest.approx(h)


def test_sky_scale_is_dimmest_at_the_horizon():
    assert sun.sky_scale(0.5) == pytest.approx(1.0)
    assert sun.sky_scale(0.0) == pytest.approx(sun.sky_scale(1.0))
    assert sun.sky_scale(0.0) < sun.sky_scale(0.25) < 1.0
