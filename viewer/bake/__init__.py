"""The bake: one lightmap per sample of the sun's cycle, ray-traced over a UV atlas.

Lifecycle (as in ands/lightmapper): atlas -> texel G-buffer (and the per-texel albedo) -> sky
term (once) -> per sample: sun visibility, lighting, sRGB encoding, dilation -> file.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from viewer import __version__, constants
from viewer.assets import BAKE_MAX_SAMPLES, BAKE_MAX_SIDE, write_npz
from viewer.bake.atlas import LIGHTMAP_UV_MODES, build_atlas
from viewer.dilate import nearest_covered
from viewer.bake.gbuffer import rasterize
from viewer.bake.parallel import POOL_MIN_RAYS, TracePool, cores
from viewer.bake.raytrace import sky_frames, sky_visibility
from viewer.color import ENCODE_LUT_SIZE, encode_index_u8
from viewer.errors import UserError
from viewer.progress import progress_bar
from viewer.scene import Scene
from viewer.sun import sample_phases, sky_scale, toward_sun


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


def texel_emission(scene: Scene, g, lightmap_uv: np.ndarray, resolution: int, scale: float) -> np.ndarray | None:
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


def texel_albedo(scene: Scene, g, lightmap_uv: np.ndarray, resolution: int) -> np.ndarray:
    """(T,) texels -> (T, 3) float32 linear albedo: the mean over each texel's jittered points of
    baseColorFactor x COLOR_0 x baseColorTexture, the texture read at the mip level of the
    point's footprint (viewer/scene/texture.py)."""
    from viewer.scene import texture

    m = g.point_face.shape[0]
    footprint = texture.texture_footprint(scene, lightmap_uv, resolution, m) if scene.textured else None
    return texture.texel_albedo(scene, g.point_face, g.point_bary, footprint)


CALIBRATION_SAMPLES = 8  # sun samples traced again back to back for Embree's raw throughput (bench-bake)


def _calibrate(tracer, stats: BakeStats, suns, normal_sorted, group_starts, ends, frame) -> None:
    """Embree's raw throughput on the bake's own rays and cores: a few samples' sun rays and one
    chunk of sky rays traced again, one after the other, with nothing else to do in between (wall
    clock, the same tracer and helper processes)."""
    from viewer.bake.raytrace import sky_directions

    rays0 = tracer.rays
    t0 = time.perf_counter()
    for i in np.linspace(0, len(suns) - 1, CALIBRATION_SAMPLES).astype(int):
        sun = suns[i].astype(np.float32)
        facing = np.maximum.reduceat(normal_sorted @ sun, group_starts) > 0.0
        tracer.sun_visibility(zip(group_starts[facing], ends[facing]), sun)
    stats.raw_sun_s, stats.raw_sun_rays = time.perf_counter() - t0, tracer.rays - rays0
    rays0 = tracer.rays
    t0 = time.perf_counter()
    tracer.sky_free_count(frame, sky_directions(8))
    stats.raw_sky_s, stats.raw_sky_rays = time.perf_counter() - t0, tracer.rays - rays0


def _trace(tracer, settings: BakeSettings, normal_sorted, frame, group_starts, order, g, nearest, phases, suns,
           stats: BakeStats, progress, calibrate: bool = False, keep_direct: bool = False, finder=None):
    """The sky term (once) and every sample's sun light, encoded and dilated. ``order``: texels
    (g.texels order) in the tracer's (normal group) order; ``nearest`` (H*W,) each atlas texel's
    nearest covered texel. Returns (samples (N, H*W, 3) uint8, sky (T,) in g.texels order,
    sky seconds, sun seconds). ``keep_direct``: instead of samples, return the direct sun scalar
    max(N.s, 0) V_sun of every sample, (N, T) float32 in group order (for the bounce light).
    ``finder``: a transitions.FlipFinder that is shown every sample's visibility bits."""
    res, n = settings.resolution, settings.samples
    origins = tracer.origins
    t0 = time.perf_counter()
    # with bounce light the sky rays are closest-hit rays that record the gather too
    with progress_bar(settings.sky_rays, "sky + gather" if tracer.gathering else "sky", progress, unit="ray") as bar:
        sky = sky_visibility(tracer, origins, normal_sorted, settings.sky_rays, progress=bar.update, frame=frame)
    sky_s = time.perf_counter() - t0
    stats.sky_rays, stats.sky_embree_s = tracer.rays, tracer.embree_s
    if tracer.gathering:  # the sky rays were closest-hit rays: they were the bounce light's gather too
        stats.gather_rays, stats.gather_embree_s = tracer.rays, tracer.embree_s
        tracer.gathering = False
    tracer.rays, tracer.embree_s = 0, 0.0

    # Every atlas texel -> its nearest covered texel (dilation), as an index in group order.
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    source = rank[np.searchsorted(g.texels, nearest)]

    lut_size = np.float32(ENCODE_LUT_SIZE * (1.0 - 1e-6))
    sun_index = np.asarray(constants.SUN_RGB, dtype=np.float32) * lut_size
    sky_index = sky[source][:, None] * (np.asarray(constants.SKY_RGB, dtype=np.float32) * lut_size)
    if keep_direct:
        samples = np.empty((n, len(order)), dtype=np.float32)
    else:
        samples = np.empty((n, res * res, 3), dtype=np.uint8)
    index = np.empty((res * res, 3), dtype=np.float32)
    ends = np.append(group_starts[1:], len(order))

    def submit(i):  # the texel runs whose normals face the sun at sample i, traced in slot i % 2
        sun = suns[i].astype(np.float32)
        facing = np.maximum.reduceat(normal_sorted @ sun, group_starts) > 0.0
        tracer.submit_sun(zip(group_starts[facing], ends[facing]), sun, i % 2)

    t0 = time.perf_counter()
    with progress_bar(n, "bake", progress, unit="sample") as bar:
        submit(0)
        for i in range(n):
            if i + 1 < n:
                submit(i + 1)  # traced by the helper processes while this one encodes sample i
            direct = tracer.collect(i % 2)
            ndotl = normal_sorted @ suns[i].astype(np.float32)
            np.maximum(ndotl, 0.0, out=ndotl)
            if finder is not None:  # the points whose bits changed since the texel last faced the sun
                finder.add(i, tracer.sun_bits[i % 2], ndotl > 0.0)
            direct *= ndotl
            if keep_direct:
                samples[i] = direct
                bar.update(1)
                continue
            # linear light, pre-scaled to the sRGB table's index
            np.multiply(direct[source][:, None], sun_index, out=index)
            index += sky_index * np.float32(sky_scale(phases[i]))
            encode_index_u8(index.astype(np.int32), out=samples[i])
            bar.update(1)
    sun_s = time.perf_counter() - t0
    stats.sun_rays, stats.sun_embree_s = tracer.rays, tracer.embree_s
    if calibrate:
        _calibrate(tracer, stats, suns, normal_sorted, group_starts, ends, frame)
    sky = sky[rank]  # back to g.texels order
    return samples, sky, sky_s, sun_s


def bake(scene: Scene, settings: BakeSettings, progress: bool = True, calibrate: bool = False) -> BakeResult:
    """Bake ``settings.samples`` lightmaps of ``scene``. Pure function of its inputs. ``calibrate``:
    also measure Embree's raw throughput on the bake's rays (stats.raw_*; bench-bake)."""
    settings.validate()
    for m in scene.materials:
        e = np.asarray(m.emissive, dtype=np.float64)
        if not np.all(np.isfinite(e)):
            raise UserError(f"material {m.name!r} of scene {scene.name!r}: emissive {tuple(m.emissive)} "
                            "(emissiveFactor x KHR_materials_emissive_strength) is not finite")
        if np.any(e < 0):
            raise UserError(f"material {m.name!r} of scene {scene.name!r}: emissive {tuple(m.emissive)} "
                            "(emissiveFactor x KHR_materials_emissive_strength) is negative")
    settings.check_memory()
    stats = BakeStats()
    res, n = settings.resolution, settings.samples

    report = scene.report
    stats.dropped_degenerate, stats.dropped_nonfinite = report.dropped_degenerate, report.dropped_nonfinite
    stats.skipped_primitives = int(sum(report.skipped_primitives.values()))
    t0 = time.perf_counter()
    atlas = build_atlas(scene, res, lightmap_uv=settings.lightmap_uv, scale_patterns=settings.lightmap_scale)
    stats.atlas_s = time.perf_counter() - t0
    stats.texels_per_metre, stats.charts = atlas.texels_per_unit, atlas.chart_count
    for note in atlas.notes:
        print(f"dynlight: warning: {note}", file=sys.stderr)

    t0 = time.perf_counter()
    triangles = scene.triangles
    corner_normals = scene.normals[scene.faces].astype(np.float64)
    face_normals = scene.face_normals
    offset = constants.RAY_OFFSET_REL * scene.diagonal  # metres
    g = rasterize(atlas.uv, triangles, corner_normals, face_normals, atlas.chart, res, settings.shadow_rays,
                  inset=offset)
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
    exitance = texel_emission(scene, g, atlas.uv, res, settings.emission_scale)  # None: nothing emits
    stats.emission_s = time.perf_counter() - t0

    centre_normal = g.normal.reshape(-1, 3)[g.texels]
    # Texels sorted by the direction of their normal, so that the texels that face the sun
    # at a sample are a few contiguous runs: each run is traced in place, with no copy.
    order, group_starts = _group_by_normal(centre_normal)
    normal_sorted = np.ascontiguousarray(centre_normal[order], dtype=np.float32)
    # (T, M, 3): a texel's jittered points side by side, in group order
    origins = (g.points[:, order] + g.point_normals[:, order] * np.float32(offset)).transpose(1, 0, 2)
    origins = np.ascontiguousarray(origins, dtype=np.float32)
    # helper processes trace on the other cores where the bake is big enough to pay their start
    expected_rays = len(order) * (settings.shadow_rays * n / 2 + settings.sky_rays)
    workers = cores() if expected_rays >= POOL_MIN_RAYS and cores() > 1 else 0
    nearest = nearest_covered(g.mask)  # (H*W,) flat index of each texel's nearest covered texel
    phases = sample_phases(n)
    suns = toward_sun(phases, settings.yaw_deg)
    frame = sky_frames(normal_sorted)
    from viewer.bake import bounce

    texel_chart = np.full(res * res, -1, dtype=np.int32)
    texel_chart[g.texels] = atlas.chart[g.face.reshape(-1)[g.texels]]
    emits = exitance is not None
    gather = settings.bounces > 0 or emits  # bounce light or emission: the sky rays find what they hit
    plain = not gather and float(settings.sky_strength) == 1.0  # today's bake, byte for byte
    tables = links = None
    if gather:
        rank = np.empty(len(order), dtype=np.int64)
        rank[order] = np.arange(len(order))
        row_of_texel = rank[np.searchsorted(g.texels, nearest)]  # atlas texel -> nearest covered row
        tables = bounce.gather_tables(scene, atlas.uv, res, row_of_texel, settings.sky_rays)
        if settings.bounces > 0:  # walls standing on charts, at texel scale: the denoise's links, straddlers
            from viewer.bake.raytrace import OcclusionTracer

            charts = bounce.face_charts(atlas.chart, tables["face_twin"])
            links = bounce.texel_links(OcclusionTracer(triangles), g, charts, face_normals, triangles, offset, res)
            stats.links_s, stats.links_rays = links.seconds, links.rays
            tables.update(bounce.resolve_tables(links, g, rank, res, charts, offset, tables["row_of_texel"]))
    operator = guide = None
    with TracePool(triangles, origins, frame, workers=workers, gather=tables,
                   sun_bits=settings.sun_transitions) as tracer:
        del origins  # the pool holds them (in shared memory when it has helpers)
        stats.gather_warm_s = tracer.warm_s
        if tracer.note:
            print(f"dynlight: warning: {tracer.note}", file=sys.stderr)
        finder = None
        if settings.sun_transitions:
            from viewer.bake import transitions

            finder = transitions.FlipFinder(len(order), settings.shadow_rays)
        samples, sky, stats.sky_s, stats.sun_s = _trace(tracer, settings, normal_sorted, frame, group_starts, order,
                                                      g, nearest, phases, suns, stats, progress, calibrate,
                                                      keep_direct=not plain, finder=finder)
        if settings.sun_transitions:
            sunvis_arrays, search = transitions.search(tracer, finder, normal_sorted, group_starts, suns,
                                                       g.texels[order], nearest, res, settings.yaw_deg)
            del finder
            stats.sunvis_s, stats.sunvis_rays = search.seconds, search.rays
            stats.sunvis_end_s, stats.sunvis_find_s = search.end_seconds, search.find_seconds
            stats.sunvis_bisect_s, stats.sunvis_ramp_s = search.bisect_seconds, search.ramp_seconds
            stats.sunvis_flips, stats.sunvis_transitions = search.flips, search.ramps
        if gather:
            t0 = time.perf_counter()
            traced = tracer.gather_result(copy=False)  # the operator is built before the pool closes
            operator = bounce.build_operator(traced, settings.sky_rays, g.texels[order], texel_chart[g.texels][order],
                                             res, tables["row_of_texel"])
            del traced
            stats.gather_s = time.perf_counter() - t0
            if links is not None:  # the denoise averages neither across walls nor straddling or invalid texels
                invalid = np.empty(len(order), dtype=bool)
                invalid[order] = operator.invalid
                guide = bounce.denoise_guide(links, g, invalid, res)
            if emits:
                operator.emission, emission_info = _emission(tracer, operator, scene, atlas, g, exitance, order,
                                                             normal_sorted, settings, offset, stats, progress)
    indirect_meta = indirect_mean = None
    emission_image = None
    if emits:
        rank_of = np.empty(len(order), dtype=np.int64)
        rank_of[order] = np.arange(len(order))
        emission_image = operator.emission[rank_of[np.searchsorted(g.texels, nearest)]].reshape(res, res, 3)
    if not plain:
        samples, indirect_meta, indirect_mean = _light(settings, g, samples, sky, albedo, order, nearest, phases,
                                                       texel_chart, operator, guide, stats, progress)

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
        "lighting": {
            "model": ("sun_rgb*max(N.s,0)*V_sun + sky_rgb*V_sky*sky_scale(p)" if plain else
                      "E0 = sun_rgb*max(N.s,0)*V_sun + sky_strength*sky_rgb*V_sky*sky_scale(p) + G_emit; "
                      "E = E0 + sum_{b=1..bounces} T^b (albedo*E0)"),
            "sun_rgb": list(constants.SUN_RGB),
            "sky_rgb": list(constants.SKY_RGB),
            "sky_night_fraction": constants.SKY_NIGHT_FRACTION,
            "ray_offset_m": float(offset),
        },
        "uv_convention": "texel (y, x) centre at ((x+0.5)/W, (y+0.5)/H); row 0 is v = 0",
        "atlas": {**atlas.meta(), "coverage": stats.coverage, "notes": atlas.notes},
        "dynlight": __version__,
    }
    if indirect_meta is not None:
        meta["indirect"] = indirect_meta
        if emits:
            meta["indirect"]["emission_sampling"] = {k: v for k, v in emission_info.items() if not k.endswith("_s")}
    if settings.sun_transitions:
        meta["sunvis"] = search.meta(n, settings.shadow_rays)
    sky_image = np.zeros(res * res, dtype=np.float32)
    sky_image[g.texels] = sky
    # per-texel albedo and chart, dilated like the samples (from the nearest covered texel)
    full = np.zeros((res * res, 3), dtype=np.float32)
    full[g.texels] = albedo
    arrays = {
        "samples": samples.reshape(n, res, res, 3),
        "phase": phases.astype(np.float32),
        "toward_sun": suns.astype(np.float32),
        "position": g.position,
        "normal": g.normal,
        "mask": g.mask,
        "sky_visibility": sky_image.reshape(res, res),
        "albedo": full[nearest].reshape(res, res, 3),
        "chart": texel_chart[nearest].reshape(res, res),
        "uv": atlas.uv,
    }
    if settings.sun_transitions:
        arrays.update(sunvis_arrays)
    return BakeResult(meta=meta, arrays=arrays, stats=stats, indirect_mean=indirect_mean, emission=emission_image)


def _emission(tracer, operator, scene, atlas, g, exitance, order, normal_sorted, settings, offset, stats, progress):
    """G_emit in the tracer's row order, (T, 3) float32: the gather's hits on emitter texels and the
    light samples toward them, combined by MIS (viewer/bake/emission.py)."""
    from viewer.bake import emission

    t0 = time.perf_counter()
    emitters = emission.find_emitters(scene, atlas.uv, atlas.chart, settings.resolution, g, exitance)
    if emitters is None:
        stats.emission_s += time.perf_counter() - t0
        return np.zeros((len(order), 3), dtype=np.float32), {"light_samples": 0, "emitter_texels": 0}
    samples = constants.EMISSION_LIGHT_SAMPLES
    receivers = int((~operator.invalid).sum())
    with progress_bar(receivers if samples > 0 else 0, "light samples", progress, unit="texel") as bar:
        total, info = emission.emission(tracer, operator, emitters, scene, atlas.uv, g, order, normal_sorted,
                                        settings.sky_rays, samples, offset, progress=bar.update)
    stats.emission_s += time.perf_counter() - t0
    stats.light_rays, stats.light_s, stats.light_embree_s = info["light_rays"], info["light_s"], info["light_embree_s"]
    return total, info


def _light(settings, g, direct, sky, albedo, order, nearest, phases, texel_chart, operator, guide, stats, progress):
    """The samples with bounce light, emission or a sky strength other than 1: the bounces on the
    DCT coefficient layers, denoised within charts, then each sample = E0 + indirect, sRGB-encoded
    and dilated. direct (N, T) the sun scalar in group order; sky (T,) and albedo (T, 3) in
    g.texels order; operator: bounce.Gather in group order (None: no gather)."""
    from viewer.bake import bounce
    from viewer.codec import dct
    from viewer.sun import sky_scale

    res, n = settings.resolution, settings.samples
    t = len(g.texels)
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    strength = float(settings.sky_strength)
    sky = sky[order]  # everything below in group order
    emission = np.zeros((t, 3), dtype=np.float32) if operator is None else operator.emission
    indirect = None
    info = {"gather_rays": 0, "gather": "the sky rays, traced as closest-hit rays from the jittered points",
            "bounce_coeffs": 0, "seed": constants.JITTER_SEED + 1, "denoise_box": 0,
            "invalid_share": 0.0, "backface_invalid": constants.BACKFACE_INVALID, "energy_fractions": []}
    if operator is not None:
        info.update(gather_rays=settings.sky_rays, invalid_share=float(operator.invalid.mean()),
                    emission=bool(np.any(emission > 0)))
        if settings.bounces > 0:
            t0 = time.perf_counter()
            keep = min(constants.BOUNCE_COEFFS, n)
            c0 = bounce.direct_coefficients(direct, sky, emission, phases, strength, keep)
            with progress_bar(settings.bounces, "bounces", progress, unit="bounce") as bar:
                indirect, energy = bounce.bounce_coefficients(operator, c0, albedo[order], settings.bounces,
                                                              progress=bar.update)
            direct_energy = float(c0[:, :, 0].sum(dtype=np.float64))
            total = direct_energy + sum(energy)
            info.update(bounce_coeffs=keep, denoise_box=constants.BOUNCE_BLUR,
                        straddling_texels=guide.straddling,
                        closed_links=guide.closed_links,
                        energy_fractions=[e / total if total > 0 else 0.0 for e in energy],
                        direct_fraction=direct_energy / total if total > 0 else 1.0)
            del c0
            indirect = bounce.denoise(indirect, g.texels[order], texel_chart.reshape(res, res), constants.BOUNCE_BLUR,
                                      guide)
            if guide is not None and operator.invalid.any():  # left out of the denoise: filled after it
                bad = np.flatnonzero(operator.invalid)
                indirect[bad] = indirect[operator.fill[bad]]
            stats.bounce_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    source = rank[np.searchsorted(g.texels, nearest)]  # atlas texel -> covered texel, in group order
    lut_size = np.float32(ENCODE_LUT_SIZE * (1.0 - 1e-6))
    sun_index = np.asarray(constants.SUN_RGB, dtype=np.float32) * lut_size
    # the rest of E0 and the indirect light are a few layers per texel and colour times weights per
    # sample: one matrix product per block of samples
    layers = [(sky[:, None] * (np.float32(strength) * np.asarray(constants.SKY_RGB, dtype=np.float32)))[:, :, None]]
    if np.any(emission > 0):
        layers.append(emission[:, :, None])
    if indirect is not None:
        layers.append(indirect)
    layers = (np.concatenate(layers, axis=2) * lut_size).astype(np.float32).reshape(t * 3, -1)
    samples = np.empty((n, res * res, 3), dtype=np.uint8)
    encoded = np.empty((t, 3), dtype=np.uint8)
    block = 8
    with progress_bar(n, "encode", progress, unit="sample") as bar:
        for i0 in range(0, n, block):
            idx = np.arange(i0, min(i0 + block, n))
            w = [sky_scale(phases[idx]).astype(np.float32)[:, None]]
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
                np.take(encoded, source, axis=0, out=samples[i])
                bar.update(1)
    stats.encode_s = time.perf_counter() - t0
    mean = None
    if indirect is not None:
        mean = (indirect[:, :, 0] * np.float32(1.0 / np.sqrt(n)))[source].reshape(res, res, 3)
    return samples, info, mean


def write_bake(path: Path, result: BakeResult) -> None:
    """Write a bake file (docs/formats.md), atomically."""
    write_npz(Path(path), result.arrays, result.meta)
