"""The bake: one lightmap per sample of the sun's cycle, ray-traced over a UV atlas.

``bake(scene, settings)`` runs the stages of viewer/bake/stages.py in order (atlas -> texels ->
order -> links -> tracers -> sky -> sun -> transitions -> gather -> light samples -> bounces -> encode -> file),
with one progress line for the whole bake that names the stage at work and estimates the time left;
``write_bake`` (viewer/bake/bakefile.py) writes the result. docs/bake.md explains each stage.
"""

from __future__ import annotations

import sys
import time
import numpy as np

from viewer.bake import stages
from viewer.bake.bakefile import write_bake  # noqa: F401 (the package's face)
from viewer.bake.parallel import POOL_MIN_RAYS, TracePool
from viewer.bake.settings import BakeResult, BakeSettings, BakeStats  # noqa: F401 (the package's face)
from viewer.errors import UserError
from viewer.light import sample_phases
from viewer.progress import StagedProgress
from viewer.threads import cores


def _check_materials(scene) -> None:
    for m in scene.materials:
        e = np.asarray(m.emissive, dtype=np.float64)
        if not np.all(np.isfinite(e)):
            raise UserError(f"material {m.name!r} of scene {scene.name!r}: emissive {tuple(m.emissive)} "
                            "(emissiveFactor x KHR_materials_emissive_strength) is not finite")
        if np.any(e < 0):
            raise UserError(f"material {m.name!r} of scene {scene.name!r}: emissive {tuple(m.emissive)} "
                            "(emissiveFactor x KHR_materials_emissive_strength) is negative")


def bake(scene, settings: BakeSettings, progress: bool = True, calibrate: bool = False, out=None) -> BakeResult:
    """Bake ``settings.samples`` lightmaps of ``scene``. Pure function of its inputs. ``calibrate``:
    also measure Embree's raw throughput on the bake's rays (stats.raw_*; bench-bake). ``out``: also
    write the bake file there (atomically), as the progress line's last stage."""
    settings.validate()
    _check_materials(scene)
    settings.check_memory()
    stats = BakeStats()
    report = scene.report
    stats.dropped_degenerate, stats.dropped_nonfinite = report.dropped_degenerate, report.dropped_nonfinite
    stats.skipped_primitives = int(sum(report.skipped_primitives.values()))
    n = settings.samples
    light = settings.light()
    phases = sample_phases(n)
    suns = light.direction(phases)
    costs = stages.stage_costs(settings, len(scene.faces))
    if out is None:
        costs["write"] = 0.0
    with StagedProgress(costs, enabled=progress) as line:
        with line.stage("atlas"):
            atlas = stages.atlas_stage(scene, settings, stats)
        with line.stage("texels"):
            surface = stages.texels_stage(scene, settings, atlas, stats)
        emits = surface.exitance is not None
        gather = settings.bounces > 0 or emits  # bounce light or emission: the sky rays find what they hit
        plain = not gather and float(settings.sky_strength) == 1.0  # E = sun + sky, encoded as it is traced
        revised = stages.stage_costs(settings, len(scene.faces), covered=len(surface.g.texels), emits=emits)
        line.revise({k: v for k, v in revised.items() if k not in ("atlas", "texels", "tracers", "write")})
        with line.stage("order"):
            order = stages.order_stage(surface)
            origins = stages.ray_origins(surface, order)
        tables = links = None
        with line.stage("links"):
            if gather:
                tables, links = stages.gather_tables_stage(scene, settings, surface, order, stats)
        # helper processes trace on the other cores where the bake is big enough to pay their start
        expected_rays = len(order.order) * (settings.shadow_rays * n / 2 + settings.sky_rays)
        workers = cores() if expected_rays >= POOL_MIN_RAYS and cores() > 1 else 0
        operator = guide = emission_info = sunvis = None
        with line.stage("tracers"):
            pool = TracePool(scene.triangles, origins, order.frame, workers=workers, gather=tables,
                             sun_bits=settings.sun_transitions)
        with pool as tracer:
            del origins  # the pool holds them (in shared memory when it has helpers)
            stats.gather_warm_s = tracer.warm_s
            if tracer.note:
                print(f"dynlight: warning: {tracer.note}", file=sys.stderr)
            finder = None
            if settings.sun_transitions:
                from viewer.bake import transitions

                finder = transitions.FlipFinder(len(order.order), settings.shadow_rays)
            with line.stage("sky", total=settings.sky_rays) as bar:
                sky_rows = stages.sky_stage(tracer, settings, order, stats, bar)
            with line.stage("sun", total=n) as bar:
                direct = stages.sun_stage(tracer, settings, light, order, sky_rows, suns, phases, stats, bar,
                                          keep_direct=not plain, finder=finder)
            if calibrate:
                stages.calibrate(tracer, stats, suns, order)
            with line.stage("transitions"):
                if settings.sun_transitions:
                    sunvis = stages.transitions_stage(tracer, finder, settings, order, surface, suns, stats)
                    del finder
            with line.stage("gather"):
                if gather:
                    operator, guide = stages.gather_stage(tracer, settings, surface, order, tables, links, stats)
            with line.stage("light samples") as bar:
                if emits:
                    operator.emission, emission_info = stages.emission_stage(tracer, operator, scene, settings,
                                                                             surface, order, stats, bar)
        sky = sky_rows[order.rank]  # g.texels order
        indirect_meta = indirect_mean = emission_image = None
        if emits:
            emission_image = operator.emission[order.source].reshape(settings.resolution, settings.resolution, 3)
        if plain:
            samples = direct
        else:
            emission = np.zeros((len(order.order), 3), dtype=np.float32) if operator is None else operator.emission
            indirect_meta = stages.indirect_info(settings, operator, emission)
            indirect = None
            with line.stage("bounces") as bar:
                if operator is not None and settings.bounces > 0:
                    indirect, info = stages.bounces_stage(settings, light, surface, order, direct, sky_rows, emission,
                                                          phases, operator, guide, stats, bar)
                    indirect_meta.update(info)
            with line.stage("encode", total=n) as bar:
                samples, indirect_mean = stages.encode_stage(settings, light, order, direct, sky_rows, emission,
                                                             indirect, phases, stats, bar)
            del direct
        with line.stage("file"):
            meta, arrays = stages.file_stage(scene, settings, light, surface, plain, samples, sky, phases, suns, stats,
                                             indirect_meta=indirect_meta,
                                             emission_info=emission_info if emits else None, sunvis=sunvis)
        result = BakeResult(meta=meta, arrays=arrays, stats=stats, indirect_mean=indirect_mean, emission=emission_image)
        if out is not None:
            with line.stage("write"):
                t0 = time.perf_counter()
                write_bake(out, result)
                stats.write_s = time.perf_counter() - t0
    return result
