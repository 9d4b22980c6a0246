"""Direct tracing of a bake's texels at any phase, for the sun-visibility tests and measurements
(docs/sunvis_stats.py): the bake's own jittered points rebuilt from its scene and settings."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viewer import constants
from viewer.bake.transitions import bit_bytes, sun_visibility_bits
from viewer.light import SunLight


@dataclass
class TexelRays:
    """A bake's texels and their jittered shadow-ray origins, rebuilt from its scene and settings
    (the bake's own atlas and G-buffer steps: the same points, bit for bit)."""

    texels: np.ndarray  # (T,) flat atlas index, increasing
    normals: np.ndarray  # (T, 3) float32 centre normals
    origins: np.ndarray  # (T, M, 3) float32
    mask: np.ndarray  # (H, W)
    triangles: np.ndarray


def texel_rays(scene, settings) -> TexelRays:
    from viewer.bake.atlas import build_atlas
    from viewer.bake.gbuffer import rasterize

    res = settings.resolution
    atlas = build_atlas(scene, res, lightmap_uv=settings.lightmap_uv, scale_patterns=settings.lightmap_scale)
    offset = constants.RAY_OFFSET_REL * scene.diagonal
    g = rasterize(atlas.uv, scene.triangles, scene.normals[scene.faces].astype(np.float64), scene.face_normals,
                  atlas.chart, res, settings.shadow_rays, inset=offset)
    origins = (g.points + g.point_normals * np.float32(offset)).transpose(1, 0, 2)
    normals = np.ascontiguousarray(g.normal.reshape(-1, 3)[g.texels], dtype=np.float32)
    return TexelRays(texels=g.texels, normals=normals, origins=np.ascontiguousarray(origins, dtype=np.float32),
                     mask=g.mask, triangles=scene.triangles)


def traced_visibility(rays: TexelRays, phases, yaw_deg: float, tracer=None) -> np.ndarray:
    """(P, T) float32: V_sun of every covered texel traced directly at each phase (every point's
    shadow ray, whichever way the texel faces), and (P, T, B) uint8 the bits."""
    from viewer.bake.raytrace import OcclusionTracer

    tracer = tracer or OcclusionTracer(rays.triangles)
    phases = np.atleast_1d(np.asarray(phases, dtype=np.float64))
    t, m = rays.origins.shape[:2]
    out = np.empty((len(phases), t), dtype=np.float32)
    bits = np.empty((len(phases), t, bit_bytes(m)), dtype=np.uint8)
    for k, p in enumerate(phases):
        sun = SunLight(yaw_deg=yaw_deg).direction(p).astype(np.float32)
        out[k] = sun_visibility_bits(tracer, rays.origins, sun, bits[k])
    return out, bits
