"""The sun's path over one looping cycle (docs/formats.md, "The sun path").

A phase ``p`` in [0, 1) names a moment of the cycle. The sun rises at p = 0 (on the
horizon, toward -y before the yaw), is at the zenith at p = 0.5 and sets toward +y as
p -> 1; then the cycle wraps to sunrise, as the thesis's 128 lightmaps did.
"""

from __future__ import annotations

import numpy as np

from viewer import constants


def elevation_param(phase):
    """theta(p) = (1 - 2p) * pi / 2, radians; array-friendly."""
    return (1.0 - 2.0 * np.asarray(phase, dtype=np.float64)) * np.pi / 2.0


def toward_sun(phase, yaw_deg: float = constants.SUN_YAW_DEG) -> np.ndarray:
    """Unit direction toward the sun: Rz(yaw) @ (0, -sin theta, cos theta).

    ``phase`` scalar or (N,) -> (3,) or (N, 3) float64.
    """
    theta = elevation_param(phase)
    yaw = np.deg2rad(yaw_deg)
    x0 = np.zeros_like(theta)
    y0 = -np.sin(theta)
    z0 = np.cos(theta)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * x0 - s * y0, s * x0 + c * y0, z0], axis=-1)


def sample_phases(count: int = constants.SAMPLES) -> np.ndarray:
    """Phase of sample i of ``count``: i / count. (count,) float64."""
    return np.arange(count, dtype=np.float64) / count


def hour(phase):
    """Hour of day used by the sigmoid of eq. 4.2: 6 + 12 p (6 am .. 6 pm)."""
    return 6.0 + 12.0 * np.asarray(phase, dtype=np.float64)


def sky_scale(phase):
    """Brightness of the sky relative to noon: SKY_NIGHT_FRACTION at the horizon, 1 at noon.

    Follows the sun's elevation, sin(elevation) = cos(theta) >= 0 over the cycle.
    """
    f = constants.SKY_NIGHT_FRACTION
    return f + (1.0 - f) * np.maximum(np.cos(elevation_param(phase)), 0.0)
