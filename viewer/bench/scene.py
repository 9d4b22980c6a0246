"""`dynlight bench-scene`: what a level from a file costs, next to the default scene, in one run.

* **load**: the file read, parsed and cleaned (the first load, then the median of the next five);
* **atlas**: at 1024^2 and 2048^2: charts, texels per metre, coverage (the share of the atlas's
  texels on a surface, by the bake's conservative rasterization), seconds;
* **frame**: ``lerp`` at 1920x1080 with the sun moving, the level and thesis-room alternating
  (each scene's full-screen top-down view, where it covers every pixel, and its opening view),
  and the geometry reference (the mesh with its albedo alone), which bounds the ratio from below;
* **albedo textures**: one draw per texture (what the viewer does) against one draw from a
  texture array, on a full screen of quads with a texture each, for 1 .. 256 textures.

Every time is a wall clock (time.perf_counter) around the work and, for frames, ``ctx.finish()``.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from viewer import __version__
from viewer.assets import atomic_write_bytes

GOALS = {"load_s_max": 2.0, "lerp_vs_builtin_max": 1.5}
ATLAS_RESOLUTIONS = (1024, 2048)
TEXTURE_COUNTS = (1, 16, 64, 256)


def timed_loads(spec: str, up: str, repeats: int = 5) -> dict:
    from viewer.scene import load_scene

    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        scene = load_scene(spec, up=up, warn=lambda line: None)
        times.append(time.perf_counter() - t0)
    return {"first_s": times[0], "median_s": statistics.median(times[1:]), "triangles": int(len(scene.faces)),
            "load": scene.report.as_dict()}, scene


def atlas_coverage(uv: np.ndarray, resolution: int) -> float:
    """Share of the atlas's texels that some triangle touches (the bake's conservative coverage)."""
    from viewer.bake.gbuffer import _candidates

    texels, _, _ = _candidates(uv.astype(np.float64) * resolution, resolution, resolution)
    return len(np.unique(texels)) / float(resolution * resolution)


def atlas_figures(scene, settings, resolutions=ATLAS_RESOLUTIONS) -> list[dict]:
    from viewer.bake.atlas import build_atlas

    out = []
    for r in resolutions:
        t0 = time.perf_counter()
        atlas = build_atlas(scene, r, lightmap_uv=settings.lightmap_uv, scale_patterns=settings.lightmap_scale)
        seconds = time.perf_counter() - t0
        out.append({"resolution": r, "seconds": seconds, "charts": atlas.chart_count,
                    "texels_per_metre": atlas.texels_per_unit, "coverage": atlas_coverage(atlas.uv, r),
                    "objects_file_uv": atlas.uv_source.count("file")})
    return out


def lerp_frames(ctx, datas: dict, size, seconds: float, rounds: int = 3) -> dict:
    """Median wall ms of lerp frames per (scene, view), the scenes alternating ``rounds`` times, and
    of the geometry reference (the same mesh with its albedo alone, no light: what drawing the
    polygons costs whatever lights them, viewer/bench/runner.py)."""
    from viewer.bench import GEOMETRY, Runner, full_screen_camera, summarize
    from viewer.render.camera import camera_for_scene
    from viewer.render.renderer import Renderer

    renderers = {name: Renderer(ctx, data) for name, data in datas.items()}
    rows = {}
    try:
        for _ in range(rounds):
            for name, renderer in renderers.items():
                scene = renderer.data.scene
                for view, camera in (("full screen", full_screen_camera(scene, size[0] / size[1])),
                                     ("opening view", camera_for_scene(scene, aspect=size[0] / size[1]))):
                    runner = Runner(renderer, size, [], "bench-scene", 64.0)
                    for mode in ("lerp", GEOMETRY):
                        rows.setdefault((name, view, mode), []).extend(
                            runner.run(mode, camera, seconds=seconds / rounds / (2 if mode == "lerp" else 4),
                                       warmup=2))
                    runner.release()
    finally:
        for renderer in renderers.values():
            renderer.release()
    return {f"{name} / {view} / {mode}": {"wall_ms_median": summarize(r)["wall_ms_median"], "frames": len(r)}
            for (name, view, mode), r in rows.items()}


def albedo_draws_vs_array(ctx, size=(1920, 1080), counts=TEXTURE_COUNTS, texture_px=256, frames=12) -> list[dict]:
    """Frame ms of a screen of n quads with a texture each: n draws of 2D textures vs one draw from a
    texture array (shaders/bench_albedo.glsl), alternating, median wall clock."""
    from viewer.headless import Offscreen
    from viewer.render.gl import load_program

    rng = np.random.default_rng(1)
    most = max(counts)
    i = np.arange(texture_px) // 16
    checker = ((i[:, None] + i[None, :]) % 2).astype(np.float32)[..., None]
    colours = rng.integers(40, 255, size=(most, 2, 4)).astype(np.float32)
    images = (colours[:, None, None, 0] * checker + colours[:, None, None, 1] * (1 - checker)).astype(np.uint8)
    images[..., 3] = 255
    lightmap = ctx.texture((1024, 1024), 4, rng.integers(60, 255, (1024, 1024, 4), dtype=np.uint8).tobytes())
    textures = []
    for img in images:
        tex = ctx.texture((texture_px, texture_px), 4, img.tobytes())
        tex.build_mipmaps()
        tex.filter = (ctx.LINEAR_MIPMAP_LINEAR, ctx.LINEAR)
        textures.append(tex)
    array = ctx.texture_array((texture_px, texture_px, most), 4, images.tobytes())
    array.build_mipmaps()
    array.filter = (ctx.LINEAR_MIPMAP_LINEAR, ctx.LINEAR)
    progs = {False: load_program(ctx, "bench_albedo"), True: load_program(ctx, "bench_albedo", {"ARRAY": 1})}
    target = Offscreen(ctx, size)
    out = []
    try:
        for n in counts:
            g = int(round(np.sqrt(n)))
            cells = []
            for k in range(n):
                x0, y0 = (k % g) / g * 2 - 1, (k // g) / g * 2 - 1
                x1, y1 = x0 + 2 / g, y0 + 2 / g
                quad = [(x0, y0, 0, 0), (x1, y0, 4, 0), (x1, y1, 4, 4), (x0, y0, 0, 0), (x1, y1, 4, 4), (x0, y1, 0, 4)]
                cells += [(*v, k) for v in quad]
            vbo = ctx.buffer(np.asarray(cells, dtype="f4").tobytes())
            vaos = {a: ctx.vertex_array(p, [(vbo, "2f 2f 1f", "in_position", "in_uv", "in_layer")]
                                        if "in_layer" in p else [(vbo, "2f 2f 4x", "in_position", "in_uv")])
                    for a, p in progs.items()}
            for p in progs.values():
                p["u_lightmap"].value = 0
                p["u_albedo"].value = 1

            def frame(use_array: bool) -> float:
                t0 = time.perf_counter()
                target.fbo.use()
                target.fbo.clear(0.0, 0.0, 0.0, 1.0)
                lightmap.use(0)
                if use_array:
                    array.use(1)
                    vaos[True].render(vertices=6 * n)
                else:
                    for k in range(n):
                        textures[k].use(1)
                        vaos[False].render(vertices=6, first=6 * k)
                ctx.finish()
                return (time.perf_counter() - t0) * 1e3

            for _ in range(2):
                frame(False), frame(True)
            times = {False: [], True: []}
            for _ in range(frames):
                for use_array in (False, True):
                    times[use_array].append(frame(use_array))
            out.append({"textures": n, "draws_ms": statistics.median(times[False]),
                        "array_ms": statistics.median(times[True])})
            for vao in vaos.values():
                vao.release()
            vbo.release()
    finally:
        target.release()
        for tex in textures + [array, lightmap]:
            tex.release()
        for prog in progs.values():
            prog.release()
    return out


def run_scene_benchmark(scene_spec: str, up: str, settings, json_path: Path | None, size=(1920, 1080),
                        seconds: float = 3.0, progress: bool = True, log=print) -> dict:
    from viewer.bake import BakeSettings
    from viewer.headless import create_context
    from viewer.pipeline import load_view_data

    load, scene = timed_loads(scene_spec, up)
    log(f"bench-scene: loaded {scene.name} ({load['triangles']:,} triangles) in {load['first_s']:.2f} s "
        f"(then {load['median_s']:.2f} s)")
    atlas = atlas_figures(scene, settings)
    for a in atlas:
        log(f"bench-scene: atlas {a['resolution']}^2: {a['charts']:,} charts, {a['texels_per_metre']:.2f} texels/m, "
            f"coverage {a['coverage']:.1%} ({a['seconds']:.1f} s)")
    datas = {"thesis-room": load_view_data("thesis-room", BakeSettings(), progress=progress, log=log),
             scene.name: load_view_data(scene_spec, settings, progress=progress, log=log, up=up)}
    ctx = create_context()
    frames = lerp_frames(ctx, datas, size, seconds)
    textures = albedo_draws_vs_array(ctx, size)
    renderer_name = ctx.info.get("GL_RENDERER")
    ctx.release()
    ms = lambda name, mode: frames[f"{name} / full screen / {mode}"]["wall_ms_median"]  # noqa: E731
    full_level, full_room = ms(scene.name, "lerp"), ms("thesis-room", "lerp")
    # the least ratio any lighting could give here: the level's polygons alone, plus the default
    # scene's light (its lerp frame minus its own geometry)
    floor = (ms(scene.name, "geometry") + full_room - ms("thesis-room", "geometry")) / full_room
    report = {
        "scene": scene.name, "scene_spec": scene_spec, "renderer": renderer_name, "size": list(size),
        "clock": "wall (time.perf_counter; frames around ctx.finish())",
        "load": load, "atlas": atlas, "lerp": frames,
        "lerp_vs_builtin": full_level / full_room,
        "lerp_vs_builtin_floor_from_geometry": floor,
        "albedo_textures": textures,
        "goals": GOALS,
        "met": {"load": load["median_s"] <= GOALS["load_s_max"],
                "lerp_vs_builtin": full_level / full_room <= GOALS["lerp_vs_builtin_max"]},
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "dynlight": __version__},
    }
    print(format_report(report))
    if json_path:
        atomic_write_bytes(json_path, json.dumps(report, indent=2).encode())
        log(f"bench-scene: wrote {json_path}")
    return report


def format_report(r: dict) -> str:
    ok = lambda met: "met" if met else "MISSED"  # noqa: E731
    lines = [f"scene {r['scene']} on {r['renderer']} ({r['clock']})",
             f"load: {r['load']['first_s']:.2f} s first, {r['load']['median_s']:.2f} s median of 5 "
             f"(goal <= {r['goals']['load_s_max']:g} s: {ok(r['met']['load'])})"]
    for a in r["atlas"]:
        lines.append(f"atlas {a['resolution']}^2: {a['charts']:,} charts, {a['texels_per_metre']:.2f} texels/m, "
                     f"coverage {a['coverage']:.1%}, {a['seconds']:.1f} s")
    lines.append(f"lerp at {r['size'][0]}x{r['size'][1]}, sun moving, median wall ms:")
    for key, v in r["lerp"].items():
        lines.append(f"  {key:<42} {v['wall_ms_median']:7.1f}  ({v['frames']} frames)")
    lines.append(f"  full screen, {r['scene']} / thesis-room = {r['lerp_vs_builtin']:.2f} "
                 f"(goal <= {r['goals']['lerp_vs_builtin_max']:g}: {ok(r['met']['lerp_vs_builtin'])}); the least any "
                 f"light could give, from the geometry alone: {r['lerp_vs_builtin_floor_from_geometry']:.2f}")
    lines.append("albedo textures, full screen of quads, median wall ms: one draw per texture | one texture array")
    for t in r["albedo_textures"]:
        lines.append(f"  {t['textures']:>4} textures: {t['draws_ms']:7.1f} | {t['array_ms']:7.1f}")
    return "\n".join(lines)
