"""Bake benchmark: the bake's rays per second next to Embree's own throughput on the same rays.

Embree's raw throughput is measured on the bake's own rays, cores and processes: after the
bake, a few samples' sun rays and a chunk of its sky rays are traced again back to back, with
nothing else to do in between (wall clock, ``time.perf_counter``). The bake's own rate divides
all its rays by the wall time of the whole tracing stages (ray setup, lighting, encoding,
dilation included). The time inside ``EmbreeScene.run`` of every tracing process is reported too.

The gather (bounce light) has a ratio of its own, ``gather.throughput_ratio``: its closest-hit
rays over the wall time of the sky + gather stage (the rays' directions, the tests, the map of
each hit to its texel, the straddling texels' hits taken to the hit's side and their segments,
the pool's hand-outs) plus the operator's build (the CSR arrays, the rows of the hit texels, the
fill of the texels inside geometry), against the same rays over the time inside ``run()``
(averaged over the processes: a stricter yardstick than the calibration, which times the ray
setup with the rays). Not in it: the pool's start, where the compiled loops of the gather are
loaded from numba's cache, or compiled on a first run (``gather.warm_s``, reported apart), as the
processes build their Embree scenes.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path

from viewer.assets import atomic_write_bytes


def run_bake_benchmark(scene_spec: str, settings, json_path: Path | None, progress: bool = True,
                       up: str = "auto") -> dict:
    from viewer.bake import bake, write_bake
    from viewer.scene import load_scene

    start = time.perf_counter()
    scene = load_scene(scene_spec, up=up)
    load_s = time.perf_counter() - start
    start = time.perf_counter()
    result = bake(scene, settings, progress=progress, calibrate=True)
    bake_s = time.perf_counter() - start - result.stats.raw_sun_s - result.stats.raw_sky_s  # less the calibration
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        target = Path(tmp) / "bench.npz"
        write_bake(target, result)
        write_s = time.perf_counter() - t0
        file_bytes = os.path.getsize(target)
    s = result.stats
    traced_s = s.sun_s + s.sky_s
    rays = s.sun_rays + s.sky_rays
    embree_s = s.sun_embree_s + s.sky_embree_s
    raw_sun, raw_sky = s.raw_sun_rays / s.raw_sun_s, s.raw_sky_rays / s.raw_sky_s
    raw = rays / (s.sun_rays / raw_sun + s.sky_rays / raw_sky)  # the same mix of rays at the raw rates
    report = {
        "clock": "wall (time.perf_counter)",
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                    "processor": platform.processor()},
        "scene": scene.name,
        "settings": settings.as_meta(),
        "stages_s": {"atlas": s.atlas_s, "gbuffer": s.gbuffer_s, "links": s.links_s, "sky": s.sky_s, "sun": s.sun_s,
                     "gather": s.gather_s, "emission": s.emission_s, "bounce": s.bounce_s, "encode": s.encode_s,
                     "sun_transitions": s.sunvis_s, "write": write_s},
        # with bounces the sky rays are closest-hit rays that are the gather too (their stage is "sky";
        # "gather" is the operator built from their hits)
        "gather": {"rays": s.gather_rays, "stage_s": s.sky_s + s.gather_s if s.gather_rays else 0.0,
                   "inside_run_s": s.gather_embree_s,
                   "rays_per_s": s.gather_rays / (s.sky_s + s.gather_s) if s.gather_rays else 0.0,
                   "inside_run_rays_per_s": s.gather_rays / s.gather_embree_s if s.gather_embree_s else 0.0,
                   # the stage's rate over the rate inside run(): Embree's share of the stage's wall time
                   "throughput_ratio": s.gather_embree_s / (s.sky_s + s.gather_s) if s.gather_rays else 0.0,
                   "operator_s": s.gather_s, "warm_s": s.gather_warm_s},
        "bounces": settings.bounces,
        # the emission's light samples: occlusion rays toward emitter points (none without emitters)
        "emission": {"stage_s": s.emission_s, "light_rays": s.light_rays, "light_s": s.light_s,
                     "light_inside_run_s": s.light_embree_s},
        "energy_fractions": result.meta.get("indirect", {}).get("energy_fractions", []),
        "load_s": load_s,
        "bake_s": bake_s,
        "bake_and_write_s": bake_s + write_s,
        "file_bytes": file_bytes,
        "covered_texels": s.covered_texels,
        "rays": {"sun": s.sun_rays, "sky": s.sky_rays, "total": rays},
        "bake_rays_per_s": rays / traced_s,
        "embree_raw_rays_per_s": raw,
        "throughput_ratio": (rays / traced_s) / raw,
        "sun_rays_per_s": s.sun_rays / s.sun_s,
        "sun_embree_raw_rays_per_s": raw_sun,
        "sun_throughput_ratio": s.sun_rays / s.sun_s / raw_sun,
        "sky_throughput_ratio": s.sky_rays / s.sky_s / raw_sky,
        "calibration": {"sun_rays": s.raw_sun_rays, "sun_s": s.raw_sun_s, "sky_rays": s.raw_sky_rays, "sky_s": s.raw_sky_s},
        "inside_run_rays_per_s": rays / embree_s,  # time inside EmbreeScene.run, averaged over the processes
        # the default scene's bake in a minute; a level from a file (zdm2: 58k triangles) in 90 s
        "goals": {"throughput_ratio_min": 0.70, "bake_s_max": 60.0 if scene.source.startswith("builtin:") else 90.0},
        "atlas": {"coverage": s.coverage, "texels_per_metre": s.texels_per_metre, "charts": s.charts},
    }
    rows = [
        ("scene", f"{scene.name}, {settings.resolution}x{settings.resolution}, {settings.samples} samples, "
                  f"{settings.shadow_rays} shadow rays, {settings.sky_rays} sky rays"),
        ("load", f"loaded in {load_s:.2f} s, {len(scene.faces):,} triangles"),
        ("covered texels", f"{s.covered_texels:,}"),
        ("stages (s)", ", ".join(f"{k} {v:.2f}" for k, v in report["stages_s"].items())),
        ("atlas", f"{s.charts:,} charts, {s.texels_per_metre:.2f} texels/m, coverage {s.coverage:.1%}"),
        ("bake time", f"{bake_s:.1f} s (+ {write_s:.1f} s to write {file_bytes / 2**20:.0f} MiB); goal "
                      f"< {report['goals']['bake_s_max']:g} s"),
        ("rays traced", f"{rays / 1e6:.1f} M ({s.sun_rays / 1e6:.1f} M sun, {s.sky_rays / 1e6:.1f} M sky)"),
        ("bake rays/s", f"{report['bake_rays_per_s'] / 1e6:.1f} M/s (tracing stages, wall clock)"),
        ("embreex raw rays/s", f"{report['embree_raw_rays_per_s'] / 1e6:.1f} M/s (the bake's rays traced again back "
                               f"to back on the same processes; {report['inside_run_rays_per_s'] / 1e6:.1f} M/s by "
                               "the time inside run())"),
        ("gather", (f"{s.gather_rays / 1e6:.1f} M closest-hit rays (the sky rays), "
                    f"{report['gather']['rays_per_s'] / 1e6:.1f} M/s with the operator "
                    f"({s.gather_s:.2f} s), {report['gather']['inside_run_rays_per_s'] / 1e6:.1f} M/s inside "
                    f"run(): {report['gather']['throughput_ratio']:.0%} (goal >= 70%; compiled loops loaded in "
                    f"{s.gather_warm_s:.2f} s as the pool started); bounces "
                    f"{settings.bounces} in {s.bounce_s:.1f} s, encode {s.encode_s:.1f} s; links "
                    f"{s.links_rays / 1e6:.1f} M segments in {s.links_s:.1f} s")
                   if s.gather_rays else "none (--bounces 0, no emission)"),
        ("emission", (f"{s.light_rays / 1e6:.1f} M light-sample rays in {s.light_s:.1f} s "
                      f"({s.light_embree_s:.1f} s inside run()); the stage {s.emission_s:.1f} s")
                     if s.emission_s > 0.01 or s.light_rays else "none (no emitters)"),
        ("ratio", f"{report['throughput_ratio']:.0%} (sun {report['sun_throughput_ratio']:.0%}, "
                  f"sky {report['sky_throughput_ratio']:.0%}); goal >= 70%"),
    ]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    if json_path:
        atomic_write_bytes(json_path, json.dumps(report, indent=2).encode())
        print(f"bench-bake: wrote {json_path}")
    return report
