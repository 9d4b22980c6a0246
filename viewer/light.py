"""The lights of a bake and their lighting model: one class per kind of light (after pyrender's
``Light`` classes), the only place that knows what a light is.

A light kind is a frozen dataclass with

* ``kind``: its name in files (``"sun"``);
* ``to_meta()`` / ``from_meta(meta)``: what the bake writes into its file and every reader (codecs,
  render modes, quality, bench) takes back from it, so a bake made with other constants renders
  with its own;
* ``identity()``: the JSON-able facts that change a bake's bytes, for cache keys.

Today the one kind is :class:`SunLight`, the sun on its looping path plus the sky it lights.
A new kind is one new class here registered in ``LIGHT_KINDS`` (docs/extending.md).

The cycle (docs/formats.md, "The sun path"): a phase ``p`` in [0, 1) names a moment of it. The sun
rises at p = 0 (on the horizon, toward -y before the yaw), is at the zenith at p = 0.5 and sets
toward +y as p -> 1; then the cycle wraps to sunrise, as the thesis's 128 lightmaps did.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from viewer import constants
from viewer.errors import UserError


def sample_phases(count: int = constants.SAMPLES) -> np.ndarray:
    """Phase of sample i of ``count``: i / count. (count,) float64."""
    return np.arange(count, dtype=np.float64) / count


def hour(phase):
    """Hour of day of a phase: 6 + 12 p (6 am .. 6 pm), as the sigmoid of eq. 4.2 reads it."""
    return 6.0 + 12.0 * np.asarray(phase, dtype=np.float64)


def _rgb(values) -> tuple:
    return tuple(float(v) for v in values)


@dataclass(frozen=True)
class SunLight:
    """The sun, a directional light on a half-circle arc from sunrise to sunset, and the sky.

    Lighting model (linear light before the receiver's albedo; 1.0 is the brightest storable):
        L(texel, p) = sun_rgb * max(N . direction(p), 0) * V_sun(texel, p)
                    + sky_strength * sky_rgb * V_sky(texel) * sky_scale(p)
    """

    yaw_deg: float = constants.SUN_YAW_DEG  # rotation of the arc about +z, degrees
    sun_rgb: tuple = field(default=constants.SUN_RGB)  # linear radiance factor at normal incidence
    sky_rgb: tuple = field(default=constants.SKY_RGB)  # linear sky light on an open upward texel at noon
    sky_night_fraction: float = constants.SKY_NIGHT_FRACTION  # sky_scale at the horizon
    sky_strength: float = constants.SKY_STRENGTH  # multiplier of the sky term (--sky-strength)

    kind = "sun"

    def __post_init__(self):
        object.__setattr__(self, "sun_rgb", _rgb(self.sun_rgb))
        object.__setattr__(self, "sky_rgb", _rgb(self.sky_rgb))
        for name in ("yaw_deg", "sky_night_fraction", "sky_strength"):
            object.__setattr__(self, name, float(getattr(self, name)))

    # --- the path -------------------------------------------------------------------------------
    @staticmethod
    def elevation_param(phase):
        """theta(p) = (1 - 2p) * pi / 2, radians (the sun's elevation is pi/2 - |theta|)."""
        return (1.0 - 2.0 * np.asarray(phase, dtype=np.float64)) * np.pi / 2.0

    def direction(self, phase) -> np.ndarray:
        """Unit direction toward the sun: Rz(yaw) @ (0, -sin theta, cos theta).

        ``phase`` scalar or (N,) -> (3,) or (N, 3) float64."""
        theta = self.elevation_param(phase)
        yaw = np.deg2rad(self.yaw_deg)
        x0 = np.zeros_like(theta)
        y0 = -np.sin(theta)
        z0 = np.cos(theta)
        c, s = np.cos(yaw), np.sin(yaw)
        return np.stack([c * x0 - s * y0, s * x0 + c * y0, z0], axis=-1)

    def directions_f32(self, phase: np.ndarray) -> np.ndarray:
        """(K, 3) float32 ``direction`` for many phases at once, written as
        Rz(yaw) (0, -cos(pi p), sin(pi p)) (theta = pi/2 - pi p) with float32 sines: within 2e-7 rad
        of ``direction`` (1e-5 of a sample interval at N = 128, far below the transition search's
        precision), and a tenth of its time (float64 sines cost more than the shadow rays there)."""
        angle = (np.pi * np.asarray(phase, dtype=np.float64)).astype(np.float32)
        c = np.cos(angle)
        yaw = np.deg2rad(self.yaw_deg)
        d = np.empty((len(angle), 3), dtype=np.float32)
        np.multiply(c, np.float32(np.sin(yaw)), out=d[:, 0])
        np.multiply(c, np.float32(-np.cos(yaw)), out=d[:, 1])
        np.sin(angle, out=d[:, 2])
        return d

    # --- the sky --------------------------------------------------------------------------------
    def sky_scale(self, phase):
        """Brightness of the sky relative to noon: sky_night_fraction at the horizon, 1 at noon,
        following sin(elevation) = cos(theta) >= 0. Array-friendly float64."""
        f = self.sky_night_fraction
        return f + (1.0 - f) * np.maximum(np.cos(self.elevation_param(phase)), 0.0)

    def sky_factor(self, phase: float) -> np.ndarray:
        """(3,) float32 sky_strength x sky_rgb x sky_scale(phase): the factor in front of V_sky."""
        return np.float32(self.sky_strength * float(self.sky_scale(float(phase)))) * self.sky_rgb_f32

    @property
    def sun_rgb_f32(self) -> np.ndarray:
        return np.asarray(self.sun_rgb, dtype=np.float32)

    @property
    def sky_rgb_f32(self) -> np.ndarray:
        return np.asarray(self.sky_rgb, dtype=np.float32)

    # --- files and caches -----------------------------------------------------------------------
    def model(self, plain: bool) -> str:
        """The lighting model as the bake's meta states it. ``plain``: no gather (no bounce light, no
        emission) and sky strength 1."""
        if plain:
            return "sun_rgb*max(N.s,0)*V_sun + sky_rgb*V_sky*sky_scale(p)"
        return ("E0 = sun_rgb*max(N.s,0)*V_sun + sky_strength*sky_rgb*V_sky*sky_scale(p) + G_emit; "
                "E = E0 + sum_{b=1..bounces} T^b (albedo*E0)")

    def to_meta(self) -> dict:
        """The entries of the bake meta's ``lighting`` object this light owns (the yaw and the sky
        strength are bake settings at the meta's top level)."""
        meta = {"sun_rgb": list(self.sun_rgb), "sky_rgb": list(self.sky_rgb),
                "sky_night_fraction": self.sky_night_fraction}
        if self.kind != SunLight.kind:  # files without a kind are the sun's (every bake so far)
            meta["kind"] = self.kind
        return meta

    def file_meta(self) -> dict:
        """The whole of what ``from_meta`` reads, for a file that carries the light on (an encoding)."""
        return {"lighting": self.to_meta(), "yaw_deg": self.yaw_deg, "sky_strength": self.sky_strength}

    @classmethod
    def from_meta(cls, meta: dict) -> SunLight:
        """The sun of a bake file's meta; defaults for entries older files lack."""
        light = meta.get("lighting", {})
        return cls(yaw_deg=float(meta.get("yaw_deg", constants.SUN_YAW_DEG)),
                   sun_rgb=light.get("sun_rgb", constants.SUN_RGB),
                   sky_rgb=light.get("sky_rgb", constants.SKY_RGB),
                   sky_night_fraction=float(light.get("sky_night_fraction", constants.SKY_NIGHT_FRACTION)),
                   sky_strength=float(meta.get("sky_strength", 1.0)))

    def identity(self) -> dict:
        """Everything of this light that changes a bake's bytes (JSON-able, for cache keys)."""
        return {"kind": self.kind, "yaw_deg": self.yaw_deg, "sun_rgb": list(self.sun_rgb),
                "sky_rgb": list(self.sky_rgb), "sky_night_fraction": self.sky_night_fraction,
                "sky_strength": self.sky_strength}


LIGHT_KINDS = {SunLight.kind: SunLight}  # kind name -> class


def light_from_meta(meta: dict):
    """The light of a bake file's meta, of the kind its ``lighting.kind`` names (none: the sun); a
    one-line error for a kind this dynlight does not know."""
    kind = meta.get("lighting", {}).get("kind", SunLight.kind)
    cls = LIGHT_KINDS.get(kind)
    if cls is None:
        raise UserError(f"the bake's light is of kind {kind!r}, which this dynlight does not know "
                        f"(it knows {', '.join(LIGHT_KINDS)}): update dynlight or bake it again")
    return cls.from_meta(meta)

DEFAULT_SUN = SunLight()


def toward_sun(phase, yaw_deg: float = constants.SUN_YAW_DEG) -> np.ndarray:
    """``SunLight(yaw_deg).direction(phase)``: the default sun's direction, for scripts and tests."""
    return SunLight(yaw_deg=yaw_deg).direction(phase)


def sky_scale(phase):
    """``DEFAULT_SUN.sky_scale(phase)``: the default sky's brightness relative to noon."""
    return DEFAULT_SUN.sky_scale(phase)
