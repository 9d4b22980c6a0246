"""The bake's stages, each a function with its inputs and outputs named (after ands/lightmapper's
lifecycle):

    atlas -> texels (G-buffer, albedo, emission) -> order (texel order, computed once)
          -> links (walls on charts; with bounces) -> tracers (the ray-tracing processes) -> sky (+ the gather's rays) -> sun (direct light of
          every sample) -> transitions -> gather (the transfer operator) -> light samples (emission)
          -> bounces -> encode (to samples) -> file (meta and arrays)

The ray-tracing stages hand the tracer (viewer/bake/parallel.py's TracePool) row ranges of the
texel order, its blocks of texels; every other stage is plain numpy over arrays in that order.
``STAGE_NAMES`` is the order of the bake-wide progress line; ``stage_costs`` its estimate of each
stage's seconds, from the bake's size (measured on thesis-room, 2 cores; only the shares matter).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

from viewer import __version__, constants
from viewer.bake.atlas import build_atlas
from viewer.bake.gbuffer import rasterize
from viewer.bake.raytrace import sky_frames, sky_visibility
from viewer.bake.settings import BakeSettings, BakeStats
from viewer.color import ENCODE_LUT_SIZE, encode_index_u8
from viewer.dilate import nearest_covered
from viewer.errors import UserError
from viewer.light import SunLight

STAGE_NAMES = ("atlas", "texels", "order", "links", "tracers", "sky", "sun", "transitions", "gather", "light samples",
               "bounces", "encode", "file", "write")


def stage_costs(settings: BakeSettings, faces: int, covered: int | None = None, emits: bool = False) -> dict:
    """Expected seconds of each stage (zero for the stages these settings skip), from the atlas's
    texels, the samples, the rays and, once known, the covered texels (else 80 % of the atlas)."""
    texels = settings.resolution ** 2
    t = covered if covered is not None else 0.8 * texels
    n, m = settings.samples, settings.shadow_rays
    gather = settings.bounces > 0 or emits
    plain = not gather and float(settings.sky_strength) == 1.0  # samples encoded as they are traced
    return {
        "atlas": 0.1 + 2e-5 * faces,
        "texels": 1.2e-6 * texels * m,
        "order": 5e-7 * texels,
        "links": 1e-6 * texels if settings.bounces > 0 else 0.0,
        "tracers": 2.0,  # the helper processes start: their Embree scenes, the gather's compiled loops
        "sky": 1.4e-7 * t * settings.sky_rays,
        "sun": 6e-8 * t * m * n,
        "transitions": 6e-9 * t * m * n if settings.sun_transitions else 0.0,
        "gather": 3e-8 * t * settings.sky_rays if gather else 0.0,
        "light samples": 3e-7 * t * constants.EMISSION_LIGHT_SAMPLES if emits else 0.0,
        "bounces": 1.6e-7 * t * settings.sky_rays * settings.bounces,
        "encode": 0.0 if plain else 5e-8 * n * texels,
        "file": 1e-9 * n * texels,
        "write": 1.6e-8 * 3 * n * texels,
    }


# --- atlas, texels, order ---------------------------------------------------------------------------

def atlas_stage(scene, settings: BakeSettings, stats: BakeStats):
    """The lightmap atlas (viewer/bake/atlas.py's Atlas); its notes printed as warnings."""
    t0 = time.perf_counter()
    atlas = build_atlas(scene, settings.resolution, lightmap_uv=settings.lightmap_uv,
                        scale_patterns=settings.lightmap_scale)
    stats.atlas_s = time.perf_counter() - t0
    stats.texels_per_metre, stats.charts = atlas.texels_per_unit, atlas.chart_count
    for note in atlas.notes:
        print(f"dynlight: warning: {note}", file=sys.stderr)
    return atlas


@dataclass
class Surface:
    """What the texels stage knows of each texel: its G-buffer (viewer/bake/gbuffer.py), material and
    chart, and its nearest covered texel (the dilation)."""

    atlas: object
    g: object  # gbuffer.GBuffer
    offset: float  # metres: the rays' origin offset along the normal
    albedo: np.ndarray  # (T, 3) float32 linear, g.texels order
    exitance: np.ndarray | None  # (T, 3) float32 linear emission, g.texels order; None: nothing emits
    texel_chart: np.ndarray  # (H*W,) int32 chart of each covered texel, -1 elsewhere
    nearest: np.ndarray  # (H*W,) flat index of each atlas texel's nearest covered texel


def texel_emission(scene, g, lightmap_uv: np.ndarray, resolution: int, scale: float) -> np.ndarray | None:
    """(T,) texels -> (T, 3) float32 linear exitance: the mean over each texel's jittered points of
    emissiveFactor x KHR_materials_emissive_strength x emissiveTexture (sRGB-decoded, at the mip
    level of the point's footprint) x ``scale``; None where nothing emits (no work then)."""
    from viewer.scene import texture

    factor = texture.emissive_factors(scene, scale)
    if not np.any(factor > 0):
        return None
    m = g.point_face.shape[0]
    footprint = None
    if any(mat.emissive_texture is not None for mat in scene.materials):
        footprint = texture.texture_footprint(scene, lightmap_uv, resolution, m, which="emissive")
    emission = texture.texel_emission(scene, g.point_face, g.point_bary, footprint, scale)
    if not np.all(np.isfinite(emission)) or emission.max(initial=0.0) > np.finfo(np.float32).max:
        raise UserError(f"scene {scene.name!r}: the emission (emissive x strength x --emission-scale "
                        f"{float(scale):g}) overflows a float32")
    return emission.astype(np.float32) if np.any(emission > 0) else None


def texel_albedo(scene, g, lightmap_uv: np.ndarray, resolution: int) -> np.ndarray:
    """(T,) texels -> (T, 3) float32 linear albedo: the mean over each texel's jittered points of
    baseColorFactor x COLOR_0 x baseColorTexture, the texture read at the mip level of the
    point's footprint (viewer/scene/texture.py)."""
    from viewer.scene import texture

    m = g.point_face.shape[0]
    footprint = texture.texture_footprint(scene, lightmap_uv, resolution, m) if scene.textured else None
    return texture.texel_albedo(scene, g.point_face, g.point_bary, footprint)


def texels_stage(scene, settings: BakeSettings, atlas, stats: BakeStats) -> Surface:
    """The texel G-buffer (jittered points, normals, mask), the texels' albedo and emission."""
    res = settings.resolution
    t0 = time.perf_counter()
    offset = constants.RAY_OFFSET_REL * scene.diagonal  # metres
    corner_normals = scene.normals[scene.faces].astype(np.float64)
    g = rasterize(atlas.uv, scene.triangles, corner_normals, scene.face_normals, atlas.chart, res,
                  settings.shadow_rays, inset=offset)
    stats.gbuffer_s = time.perf_counter() - t0
    stats.covered_texels = int(len(g.texels))
    stats.shared_texels = g.shared_texels
    stats.coverage = len(g.texels) / float(res * res)
    if len(g.texels) == 0:
        raise UserError(f"scene {scene.name!r} covers no texel of a {res}x{res} atlas")
    t0 = time.perf_counter()
    albedo = texel_albedo(scene, g, atlas.uv, res)
    stats.albedo_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    exitance = texel_emission(scene, g, atlas.uv, res, settings.emission_scale)
    stats.emission_s = time.perf_counter() - t0
    texel_chart = np.full(res * res, -1, dtype=np.int32)
    texel_chart[g.texels] = atlas.chart[g.face.reshape(-1)[g.texels]]
    return Surface(atlas=atlas, g=g, offset=offset, albedo=albedo, exitance=exitance, texel_chart=texel_chart,
                   nearest=nearest_covered(g.mask))


_NORMAL_CELLS = 16  # octahedral cells per side for grouping texels by normal (~11 deg each)


def _group_by_normal(normals: np.ndarray):
    """Sort texels by an octahedral cell of their normal. (T, 3) -> (order (T,), group starts (G,))."""
    n = normals.astype(np.float64)
    n = n / np.maximum(np.abs(n).sum(axis=1, keepdims=True), 1e-30)
    u, v = n[:, 0], n[:, 1]
    lower = n[:, 2] < 0
    u2 = np.where(lower, (1 - np.abs(v)) * np.sign(u + 1e-300), u)
    v2 = np.where(lower, (1 - np.abs(u)) * np.sign(v + 1e-300), v)
    cells = _NORMAL_CELLS
    cu = np.clip(((u2 + 1) * 0.5 * cells).astype(np.int64), 0, cells - 1)
    cv = np.clip(((v2 + 1) * 0.5 * cells).astype(np.int64), 0, cells - 1)
    key = cu * cells + cv
    order = np.argsort(key, kind="stable")
    _, starts = np.unique(key[order], return_index=True)
    return order, starts


@dataclass
class TexelOrder:
    """The order the tracing stages work in, computed once: covered texels sorted by the direction of
    their normal, so that the texels facing the sun at a sample are a few contiguous runs (each
    traced in place, with no copy). "Rows" below are positions in this order."""

    order: np.ndarray  # (T,) row -> index into g.texels
    rank: np.ndarray  # (T,) index into g.texels -> row (the inverse permutation)
    group_starts: np.ndarray  # (G,) first row of each normal group
    ends: np.ndarray  # (G,) one past the last row of each group
    normals: np.ndarray  # (T, 3) float32 centre normal of each row
    frame: np.ndarray  # (3T, 3) float32 each row's tangent frame for hemisphere rays
    texel_index: np.ndarray  # (T,) flat atlas index of each row
    source: np.ndarray  # (H*W,) each atlas texel -> the row of its nearest covered texel (dilation)

    def rows_facing(self, direction: np.ndarray):
        """The row ranges [(a, b), ...] of the groups with a normal facing ``direction`` (3,) float32."""
        facing = np.maximum.reduceat(self.normals @ direction, self.group_starts) > 0.0
        return zip(self.group_starts[facing], self.ends[facing])


def order_stage(surface: Surface) -> TexelOrder:
    g = surface.g
    centre_normal = g.normal.reshape(-1, 3)[g.texels]
    order, group_starts = _group_by_normal(centre_normal)
    normals = np.ascontiguousarray(centre_normal[order], dtype=np.float32)
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    return TexelOrder(order=order, rank=rank, group_starts=group_starts, ends=np.append(group_starts[1:], len(order)),
                      normals=normals, frame=sky_frames(normals), texel_index=g.texels[order],
                      source=rank[np.searchsorted(g.texels, surface.nearest)])


def ray_origins(surface: Surface, order: TexelOrder) -> np.ndarray:
    """(T, M, 3) float32: each row's jittered points offset along their normals, side by side."""
    g = surface.g
    origins = (g.points[:, order.order] + g.point_normals[:, order.order] * np.float32(surface.offset)).transpose(1, 0, 2)
    return np.ascontiguousarray(origins, dtype=np.float32)


# --- links and the gather's tables (bounce light) --------------------------------------------------

def gather_tables_stage(scene, settings: BakeSettings, surface: Surface, order: TexelOrder, stats: BakeStats):
    """What the gather's rays need to map a hit to a texel (bounce.gather_tables) and, with bounces,
    the walls standing on charts at texel scale: the denoise's links and the straddling texels.
    Returns (tables, links or None)."""
    from viewer.bake import bounce

    atlas, res = surface.atlas, settings.resolution
    tables = bounce.gather_tables(scene, atlas.uv, res, order.source, settings.sky_rays)
    links = None
    if settings.bounces > 0:
        from viewer.bake.raytrace import OcclusionTracer

        charts = bounce.face_charts(atlas.chart, tables["face_twin"])
        links = bounce.texel_links(OcclusionTracer(scene.triangles), surface.g, charts, scene.face_normals,
                                   scene.triangles, surface.offset, res)
        stats.links_s, stats.links_rays = links.seconds, links.rays
        tables.update(bounce.resolve_tables(links, surface.g, order.rank, res, charts, surface.offset,
                                            tables["row_of_texel"]))
    return tables, links


# --- the tracing stages -----------------------------------------------------------------------------

def sky_stage(tracer, settings: BakeSettings, order: TexelOrder, stats: BakeStats, bar) -> np.ndarray:
    """V_sky of every row, (T,) float32 (with bounce light the sky rays are closest-hit rays that
    record the gather too)."""
    t0 = time.perf_counter()
    sky = sky_visibility(tracer, tracer.origins, order.normals, settings.sky_rays, progress=bar.update,
                         frame=order.frame)
    stats.sky_s = time.perf_counter() - t0
    stats.sky_rays, stats.sky_embree_s = tracer.rays, tracer.embree_s
    if tracer.gathering:  # the sky rays were closest-hit rays: they were the bounce light's gather too
        stats.gather_rays, stats.gather_embree_s = tracer.rays, tracer.embree_s
        tracer.gathering = False
    tracer.rays, tracer.embree_s = 0, 0.0
    return sky


def sun_stage(tracer, settings: BakeSettings, light: SunLight, order: TexelOrder, sky: np.ndarray,
              suns: np.ndarray, phases: np.ndarray, stats: BakeStats, bar, keep_direct: bool, finder=None):
    """Every sample's sun visibility. ``keep_direct``: return the direct sun scalar max(N.s, 0) V_sun
    of every sample, (N, T) float32 by row (the bounce light adds to it and encodes later); else the
    samples themselves, (N, H*W, 3) uint8 sRGB, dilated (E = sun + sky: nothing else to add).
    ``finder``: a transitions.FlipFinder that is shown every sample's visibility bits."""
    res, n = settings.resolution, settings.samples
    t = len(order.order)
    lut_size = np.float32(ENCODE_LUT_SIZE * (1.0 - 1e-6))
    sun_index = light.sun_rgb_f32 * lut_size
    sky_index = sky[order.source][:, None] * (light.sky_rgb_f32 * lut_size)
    if keep_direct:
        samples = np.empty((n, t), dtype=np.float32)
    else:
        samples = np.empty((n, res * res, 3), dtype=np.uint8)
    index = np.empty((res * res, 3), dtype=np.float32)

    def submit(i):  # the rows whose normals face the sun at sample i, traced in slot i % 2
        sun = suns[i].astype(np.float32)
        tracer.submit_sun(order.rows_facing(sun), sun, i % 2)

    t0 = time.perf_counter()
    submit(0)
    for i in range(n):
        if i + 1 < n:
            submit(i + 1)  # traced by the helper processes while this one encodes sample i
        direct = tracer.collect(i % 2)
        ndotl = order.normals @ suns[i].astype(np.float32)
        np.maximum(ndotl, 0.0, out=ndotl)
        if finder is not None:  # the points whose bits changed since the texel last faced the sun
            finder.add(i, tracer.sun_bits[i % 2], ndotl > 0.0)
        direct *= ndotl
        if keep_direct:
            samples[i] = direct
            bar.update(1)
            continue
        # linear light, pre-scaled to the sRGB table's index
        np.multiply(direct[order.source][:, None], sun_index, out=index)
        index += sky_index * np.float32(light.sky_scale(phases[i]))
        encode_index_u8(index.astype(np.int32), out=samples[i])
        bar.update(1)
    stats.sun_s = time.perf_counter() - t0
    stats.sun_rays, stats.sun_embree_s = tracer.rays, tracer.embree_s
    return samples


CALIBRATION_SAMPLES = 8  # sun samples traced again back to back for Embree's raw throughput (bench-bake)


def calibrate(tracer, stats: BakeStats, suns, order: TexelOrder) -> None:
    """Embree's raw throughput on the bake's own rays and cores: a few samples' sun rays and one
    chunk of sky rays traced again, one after the other, with nothing else to do in between (wall
    clock, the same tracer and helper processes)."""
    from viewer.bake.raytrace import sky_directions

    rays0 = tracer.rays
    t0 = time.perf_counter()
    for i in np.linspace(0, len(suns) - 1, CALIBRATION_SAMPLES).astype(int):
        sun = suns[i].astype(np.float32)
        tracer.sun_visibility(order.rows_facing(sun), sun)
    stats.raw_sun_s, stats.raw_sun_rays = time.perf_counter() - t0, tracer.rays - rays0
    rays0 = tracer.rays
    t0 = time.perf_counter()
    tracer.sky_free_count(order.frame, sky_directions(8))
    stats.raw_sky_s, stats.raw_sky_rays = time.perf_counter() - t0, tracer.rays - rays0


def transitions_stage(tracer, finder, settings: BakeSettings, order: TexelOrder, surface: Surface, suns,
                      stats: BakeStats):
    """The phases where each texel's sun visibility changes (viewer/bake/transitions.py): the file's
    sunvis arrays and its meta entry's search info."""
    from viewer.bake import transitions

    arrays, search = transitions.search(tracer, finder, order.normals, order.group_starts, suns, order.texel_index,
                                        surface.nearest, settings.resolution, settings.yaw_deg)
    stats.sunvis_s, stats.sunvis_rays = search.seconds, search.rays
    stats.sunvis_end_s, stats.sunvis_find_s = search.end_seconds, search.find_seconds
    stats.sunvis_bisect_s, stats.sunvis_ramp_s = search.bisect_seconds, search.ramp_seconds
    stats.sunvis_flips, stats.sunvis_transitions = search.flips, search.ramps
    return arrays, search


def gather_stage(tracer, settings: BakeSettings, surface: Surface, order: TexelOrder, tables, links,
                 stats: BakeStats):
    """The transfer operator from the gather's hits (bounce.build_operator) and, with bounces, the
    denoise's guide (which averages neither across walls nor over straddling or invalid texels).
    Returns (operator, guide or None)."""
    from viewer.bake import bounce

    t0 = time.perf_counter()
    traced = tracer.gather_result(copy=False)  # the operator is built before the pool closes
    operator = bounce.build_operator(traced, settings.sky_rays, order.texel_index,
                                     surface.texel_chart[surface.g.texels][order.order], settings.resolution,
                                     tables["row_of_texel"])
    del traced
    stats.gather_s = time.perf_counter() - t0
    guide = None
    if links is not None:
        invalid = np.empty(len(order.order), dtype=bool)
        invalid[order.order] = operator.invalid
        guide = bounce.denoise_guide(links, surface.g, invalid, settings.resolution)
    return operator, guide


def emission_stage(tracer, operator, scene, settings: BakeSettings, surface: Surface, order: TexelOrder,
                   stats: BakeStats, bar):
    """G_emit by row, (T, 3) float32: the gather's hits on emitter texels and the light samples
    toward them, combined by MIS (viewer/bake/emission.py); and what the sampling did."""
    from viewer.bake import emission

    t0 = time.perf_counter()
    atlas, g = surface.atlas, surface.g
    emitters = emission.find_emitters(scene, atlas.uv, atlas.chart, settings.resolution, g, surface.exitance)
    if emitters is None:
        stats.emission_s += time.perf_counter() - t0
        return np.zeros((len(order.order), 3), dtype=np.float32), {"light_samples": 0, "emitter_texels": 0}
    samples = constants.EMISSION_LIGHT_SAMPLES
    receivers = int((~operator.invalid).sum())
    bar.total = max(receivers if samples > 0 else 0, 1e-12)
    total, info = emission.emission(tracer, operator, emitters, scene, atlas.uv, g, order.order, order.normals,
                                    settings.sky_rays, samples, surface.offset, progress=bar.update)
    stats.emission_s += time.perf_counter() - t0
    stats.light_rays, stats.light_s, stats.light_embree_s = info["light_rays"], info["light_s"], info["light_embree_s"]
    return total, info


# --- the light: bounces and the samples ---------------------------------------------------------------

def bounces_stage(settings: BakeSettings, light: SunLight, surface: Surface, order: TexelOrder, direct, sky_rows,
                  emission, phases, operator, guide, stats: BakeStats, bar):
    """The bounces on the DCT coefficient layers of E0, denoised within charts: (indirect (T, 3, K)
    float32 by row, info for the meta). direct (N, T) the sun scalar by row; sky_rows (T,) V_sky by
    row; emission (T, 3) by row."""
    from viewer.bake import bounce

    res, n = settings.resolution, settings.samples
    t0 = time.perf_counter()
    keep = min(constants.BOUNCE_COEFFS, n)
    bar.total = settings.bounces
    # C0 passed without a name here, so that it is let go after the first bounce
    indirect, energy, direct_energy = bounce.bounce_coefficients(
        operator, bounce.direct_coefficients(direct, sky_rows, emission, phases, light, keep),
        surface.albedo[order.order], settings.bounces, progress=bar.update)
    total = direct_energy + sum(energy)
    info = {"bounce_coeffs": keep, "denoise_box": constants.BOUNCE_BLUR, "straddling_texels": guide.straddling,
            "closed_links": guide.closed_links,
            "energy_fractions": [e / total if total > 0 else 0.0 for e in energy],
            "direct_fraction": direct_energy / total if total > 0 else 1.0}
    indirect = bounce.denoise(indirect, order.texel_index, surface.texel_chart.reshape(res, res), constants.BOUNCE_BLUR,
                              guide)
    if guide is not None and operator.invalid.any():  # left out of the denoise: filled after it
        bad = np.flatnonzero(operator.invalid)
        indirect[bad] = indirect[operator.fill[bad]]
    stats.bounce_s = time.perf_counter() - t0
    return indirect, info


def encode_stage(settings: BakeSettings, light: SunLight, order: TexelOrder, direct, sky_rows, emission, indirect,
                 phases, stats: BakeStats, bar):
    """The samples, (N, H*W, 3) uint8 sRGB, dilated: each = E0 + indirect at the sample's phase. The
    rest of E0 and the indirect light are a few layers per texel and colour times weights per sample:
    one matrix product per block of samples. Returns (samples, the indirect light's mean over the
    cycle (H, W, 3) float32 or None)."""
    from viewer.signal import dct

    res, n = settings.resolution, settings.samples
    t = len(order.order)
    t0 = time.perf_counter()
    lut_size = np.float32(ENCODE_LUT_SIZE * (1.0 - 1e-6))
    sun_index = light.sun_rgb_f32 * lut_size
    layers = [(sky_rows[:, None] * (np.float32(light.sky_strength) * light.sky_rgb_f32))[:, :, None]]
    if np.any(emission > 0):
        layers.append(emission[:, :, None])
    if indirect is not None:
        layers.append(indirect)
    layers = (np.concatenate(layers, axis=2) * lut_size).astype(np.float32).reshape(t * 3, -1)
    samples = np.empty((n, res * res, 3), dtype=np.uint8)
    encoded = np.empty((t, 3), dtype=np.uint8)
    block = 8
    for i0 in range(0, n, block):
        idx = np.arange(i0, min(i0 + block, n))
        w = [light.sky_scale(phases[idx]).astype(np.float32)[:, None]]
        if np.any(emission > 0):
            w.append(np.ones((len(idx), 1), dtype=np.float32))
        if indirect is not None:
            w.append(dct.weights(idx, n, indirect.shape[2]).astype(np.float32))
        rest = (np.concatenate(w, axis=1) @ layers.T).reshape(len(idx), t, 3)  # (b, T, 3)
        for j, i in enumerate(idx):
            index = rest[j]
            index += direct[i][:, None] * sun_index
            np.clip(index, 0, ENCODE_LUT_SIZE - 1, out=index)
            encode_index_u8(index.astype(np.int32), out=encoded)
            np.take(encoded, order.source, axis=0, out=samples[i])
            bar.update(1)
    stats.encode_s = time.perf_counter() - t0
    mean = None
    if indirect is not None:
        mean = (indirect[:, :, 0] * np.float32(1.0 / np.sqrt(n)))[order.source].reshape(res, res, 3)
    return samples, mean


def indirect_info(settings: BakeSettings, operator, emission) -> dict:
    """The meta's ``indirect`` entry before the bounces add theirs."""
    info = {"gather_rays": 0, "gather": "the sky rays, traced as closest-hit rays from the jittered points",
            "bounce_coeffs": 0, "seed": constants.JITTER_SEED + 1, "denoise_box": 0,
            "invalid_share": 0.0, "backface_invalid": constants.BACKFACE_INVALID, "energy_fractions": []}
    if operator is not None:
        info.update(gather_rays=settings.sky_rays, invalid_share=float(operator.invalid.mean()),
                    emission=bool(np.any(emission > 0)))
    return info


# --- the file --------------------------------------------------------------------------------------

def file_stage(scene, settings: BakeSettings, light: SunLight, surface: Surface, plain: bool, samples, sky,
               phases, suns, stats: BakeStats, indirect_meta=None, emission_info=None, sunvis=None):
    """The bake file's meta and arrays (docs/formats.md, "Bake files"). ``sky`` (T,) V_sky in g.texels
    order; ``sunvis``: (arrays, search info) of the transitions stage, or None."""
    res, n = settings.resolution, settings.samples
    g, atlas = surface.g, surface.atlas
    meta = {
        "format": constants.BAKE_FORMAT,
        "version": constants.BAKE_VERSION,
        "encoding": constants.SAMPLE_ENCODING,
        "scene": scene.name,
        "scene_source": scene.source,
        "scene_identity": scene.identity,
        "scene_summary": scene.summary(),
        "faces": int(len(scene.faces)),
        **settings.as_meta(),
        "H": res,
        "W": res,
        "lighting": {"model": light.model(plain), **light.to_meta(), "ray_offset_m": float(surface.offset)},
        "uv_convention": "texel (y, x) centre at ((x+0.5)/W, (y+0.5)/H); row 0 is v = 0",
        "atlas": {**atlas.meta(), "coverage": stats.coverage, "notes": atlas.notes},
        "dynlight": __version__,
    }
    if indirect_meta is not None:
        meta["indirect"] = indirect_meta
        if emission_info is not None:
            meta["indirect"]["emission_sampling"] = {k: v for k, v in emission_info.items() if not k.endswith("_s")}
    if sunvis is not None:
        meta["sunvis"] = sunvis[1].meta(n, settings.shadow_rays)
    sky_image = np.zeros(res * res, dtype=np.float32)
    sky_image[g.texels] = sky
    # per-texel albedo and chart, dilated like the samples (from the nearest covered texel)
    full = np.zeros((res * res, 3), dtype=np.float32)
    full[g.texels] = surface.albedo
    arrays = {
        "samples": samples.reshape(n, res, res, 3),
        "phase": phases.astype(np.float32),
        "toward_sun": suns.astype(np.float32),
        "position": g.position,
        "normal": g.normal,
        "mask": g.mask,
        "sky_visibility": sky_image.reshape(res, res),
        "albedo": full[surface.nearest].reshape(res, res, 3),
        "chart": surface.texel_chart[surface.nearest].reshape(res, res),
        "uv": atlas.uv,
    }
    if sunvis is not None:
        arrays.update(sunvis[0])
    return meta, arrays
