"""The bake's settings (with their checks and memory estimate), its stats and its result."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viewer import constants
from viewer.bake.atlas import LIGHTMAP_UV_MODES
from viewer.bake.bakefile import BAKE_MAX_SAMPLES, BAKE_MAX_SIDE
from viewer.errors import UserError
from viewer.light import SunLight


@dataclass
class BakeSettings:
    resolution: int = constants.RESOLUTION  # texels per side
    samples: int = constants.SAMPLES  # sun positions over the cycle
    shadow_rays: int = constants.SHADOW_RAYS  # per texel and sample
    sky_rays: int = constants.SKY_RAYS  # per texel, once
    yaw_deg: float = constants.SUN_YAW_DEG
    lightmap_uv: str = "auto"  # auto, file or generate (viewer/bake/atlas.py)
    lightmap_scale: tuple = ()  # ((glob pattern, texel-density multiplier), ...), later ones win
    bounces: int = constants.BOUNCES  # diffuse bounces of the sun's, the sky's and emitted light
    sky_strength: float = constants.SKY_STRENGTH  # multiplier of the sky term
    sun_transitions: bool = constants.SUN_TRANSITIONS  # search where V_sun changes (viewer/bake/transitions.py)
    emission_scale: float = constants.EMISSION_SCALE  # multiplier of the scene's emission

    def validate(self) -> None:
        if not isinstance(self.resolution, int) or self.resolution < 8 or self.resolution > BAKE_MAX_SIDE:
            raise UserError(f"--resolution must be an integer in [8, {BAKE_MAX_SIDE}], got {self.resolution}")
        if not isinstance(self.samples, int) or self.samples < 2 or self.samples > BAKE_MAX_SAMPLES:
            raise UserError(f"--samples must be an integer in [2, {BAKE_MAX_SAMPLES}], got {self.samples}")
        if self.shadow_rays < 1 or self.shadow_rays > 256:
            raise UserError(f"--shadow-rays must be in [1, 256], got {self.shadow_rays}")
        if self.sky_rays < 1 or self.sky_rays > 4096:
            raise UserError(f"--sky-rays must be in [1, 4096], got {self.sky_rays}")
        if not np.isfinite(self.yaw_deg):
            raise UserError("--yaw-deg must be a finite number")
        if isinstance(self.bounces, bool) or not isinstance(self.bounces, (int, np.integer)) \
                or not 0 <= self.bounces <= constants.BOUNCES_MAX:
            raise UserError(f"--bounces must be an integer in [0, {constants.BOUNCES_MAX}], got {self.bounces}")
        try:
            strength = float(self.sky_strength)
        except (TypeError, ValueError):
            raise UserError(f"--sky-strength must be a finite number >= 0, got {self.sky_strength!r}") from None
        if not np.isfinite(strength) or strength < 0:
            raise UserError(f"--sky-strength must be a finite number >= 0, got {self.sky_strength}")
        if not isinstance(self.sun_transitions, (bool, np.bool_)):
            raise UserError(f"sun_transitions must be True or False, got {self.sun_transitions!r}")
        try:
            scale = float(self.emission_scale)
        except (TypeError, ValueError):
            raise UserError(f"--emission-scale must be a finite number >= 0, got {self.emission_scale!r}") from None
        if not np.isfinite(scale) or scale < 0:
            raise UserError(f"--emission-scale must be a finite number >= 0, got {self.emission_scale}")
        if self.lightmap_uv not in LIGHTMAP_UV_MODES:
            raise UserError(f"--lightmap-uv must be one of {', '.join(LIGHTMAP_UV_MODES)}, got {self.lightmap_uv!r}")

    def memory_bytes(self) -> int:
        """Peak memory of the bake, estimated from the settings: per atlas texel the samples
        (3 bytes each), the jittered points of the G-buffer and the ray origins (~64 bytes per
        shadow ray) and the per-texel images and work arrays (~320 bytes), plus the interpreter.
        Measured (thesis-room, 8 shadow rays, peak RSS): 0.28 GB at 512^2 x 16, 0.48 GB at
        512^2 x 256, 0.92 GB at 1024^2 x 16; this gives 0.36, 0.55 and 1.06 GB."""
        texels = self.resolution * self.resolution
        gi = 0
        if self.bounces > 0:  # the direct light of every sample (4 bytes), the gather's hits and the
            #                   operator (~12 bytes per ray), the coefficient layers (~4 copies)
            gi = 4 * self.samples + 12 * self.sky_rays + 4 * 3 * 4 * min(constants.BOUNCE_COEFFS, self.samples)
        sunvis = 0
        if self.sun_transitions:  # the points' bits (two slots and the last facing ones, ~4 bytes per
            #                       shadow ray) and the switches found (~25 bytes each, held until the
            #                       bisection; measured per shadow ray: 0.5 on thesis-room, 1.0 on
            #                       zdm2; allow 2)
            sunvis = 4 * self.shadow_rays + 50 * self.shadow_rays
        return 128 * 2**20 + texels * (3 * self.samples + 64 * self.shadow_rays + 320 + gi + sunvis)

    def check_memory(self) -> None:
        """A one-line UserError, before any work, where the bake cannot fit the memory budget."""
        from viewer.budget import check_memory

        check_memory(self.memory_bytes(), f"a bake at --resolution {self.resolution} --samples {self.samples}",
                     "lower --resolution or --samples")

    def light(self) -> SunLight:
        """The sun these settings bake (its colours are the lighting model's defaults)."""
        return SunLight(yaw_deg=float(self.yaw_deg), sky_strength=float(self.sky_strength))

    def as_meta(self) -> dict:
        return {"resolution": self.resolution, "N": self.samples, "shadow_rays": self.shadow_rays,
                "sky_rays": self.sky_rays, "yaw_deg": float(self.yaw_deg), "lightmap_uv": self.lightmap_uv,
                "lightmap_scale": [[p, float(v)] for p, v in self.lightmap_scale],
                "bounces": int(self.bounces), "sky_strength": float(self.sky_strength),
                "sun_transitions": bool(self.sun_transitions),
                "emission_scale": float(self.emission_scale)}


@dataclass
class BakeStats:
    """Where the time went (wall-clock seconds, time.perf_counter)."""

    atlas_s: float = 0.0
    gbuffer_s: float = 0.0
    sky_s: float = 0.0
    sun_s: float = 0.0  # the per-sample loop: rays, lighting, encoding, dilation
    sun_rays: int = 0
    sun_embree_s: float = 0.0  # of sun_s, inside Embree's occlusion queries
    sky_rays: int = 0
    sky_embree_s: float = 0.0
    covered_texels: int = 0
    shared_texels: int = 0
    albedo_s: float = 0.0  # per-texel albedo (base-colour textures sampled at the jittered points)
    coverage: float = 0.0  # share of the atlas's texels on a surface
    texels_per_metre: float = 0.0  # along each axis, at lightmap scale 1
    charts: int = 0
    dropped_degenerate: int = 0  # zero-area triangles the loader dropped
    dropped_nonfinite: int = 0
    skipped_primitives: int = 0  # primitives that are not triangles (points, lines)
    raw_sun_rays: int = 0  # calibration (bake(..., calibrate=True)): rays traced back to back ...
    raw_sun_s: float = 0.0  # ... and their wall time
    raw_sky_rays: int = 0
    raw_sky_s: float = 0.0
    gather_s: float = 0.0  # the bounce light's operator built from the gather's hits (their rays: sky_s)
    gather_rays: int = 0
    gather_embree_s: float = 0.0  # of sky_s, inside Embree's closest-hit queries
    gather_warm_s: float = 0.0  # the gather's compiled loops loaded (or compiled) as the pool started
    bounce_s: float = 0.0  # the bounces on the coefficient layers, the denoise and the fill
    links_s: float = 0.0  # the links between texels and the straddling texels (bounce.texel_links)
    links_rays: int = 0
    encode_s: float = 0.0  # with bounce light: the samples encoded after the bounces
    sunvis_s: float = 0.0  # the transition search (viewer/bake/transitions.py), after the sun stage
    sunvis_end_s: float = 0.0  # of sunvis_s: the sun direction at p = 1 (the cycle's end)
    sunvis_find_s: float = 0.0  # the switches found in the points' bits
    sunvis_bisect_s: float = 0.0  # the bisection rounds
    sunvis_ramp_s: float = 0.0  # the ramps and the keys
    sunvis_rays: int = 0
    sunvis_flips: int = 0  # point switches found between grid phases
    sunvis_transitions: int = 0  # ramps stored
    emission_s: float = 0.0  # the emission: its texel map and areas, the gather's MIS weights, the light samples
    light_rays: int = 0  # the emission's light samples (occlusion rays toward emitter points)
    light_s: float = 0.0  # of emission_s, the light samples (set up, traced, added)
    light_embree_s: float = 0.0  # of light_s, inside Embree's occlusion queries
    write_s: float = 0.0  # the bake file written (bake(..., out=PATH)); 0: not written by bake()

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["sun_rays_per_s"] = self.sun_rays / self.sun_s if self.sun_s else 0.0
        d["sun_embree_rays_per_s"] = self.sun_rays / self.sun_embree_s if self.sun_embree_s else 0.0
        d["sun_throughput_ratio"] = (d["sun_rays_per_s"] / d["sun_embree_rays_per_s"]
                                     if d["sun_embree_rays_per_s"] else 0.0)
        return d


@dataclass
class BakeResult:
    meta: dict
    arrays: dict[str, np.ndarray]
    stats: BakeStats
    indirect_mean: np.ndarray | None = None  # (H, W, 3) float32 the bounce light's mean over the cycle
    #                                          (linear, dilated; not written to the file); None: no bounces
    emission: np.ndarray | None = None  # (H, W, 3) float32 G_emit, the irradiance from emitters before
    #                                     bounces (linear, dilated; not written); None: nothing emits
