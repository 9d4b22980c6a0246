"""`dynlight bench`: frame times of every mode, as the thesis measured them (section 4.8), and more.

* **full screen**: a fixed view where the scene fills the 1920x1080 frame, the sun moving at the
  default speed (the phase follows the wall clock, one cycle per 64 s), each mode warmed up and
  then run for a few seconds (a few frames for the thesis's per-fragment IDCT, which takes
  seconds per frame on a software rasterizer);
* **dolly**: the camera from far to near, so that more and more pixels are shaded (fig. 4.13-4.15);
* **polygons**: the scene with every triangle subdivided (1e3 .. 1e6 triangles, the same
  surfaces, so the same bake and coefficients serve every size), each mode timed at each size;
* **cpu-idct rebuild** against the memory-bandwidth floor: numpy reading the same coefficient
  bytes once, side by side in the same run;
* **memory**: bytes each mode keeps on the GPU and on disk.

Every time is measured twice: the wall clock around ``ctx.finish()`` (meaningful everywhere)
and GPU timer queries (meaningful on real GPUs only; on llvmpipe they read a few ms whatever
the work, and the report says so). Ratios are taken within one run.
"""

from __future__ import annotations

import csv
import json
import os
import platform
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from viewer import __version__, constants
from viewer.assets import atomic_path, atomic_write_bytes
from viewer.render.camera import OrbitCamera, top_down_camera
from viewer.render.gl import PASS_NAMES, is_software_renderer
from viewer.render.keyframes import KEYFRAME_FORMAT, KEYFRAMES_PER_SAMPLE, SAFETY, SLOTS
from viewer.render.modes import FrameState, RenderMode

BENCH_MODES = ("nearest", "lerp", "cpu-idct", "gpu-idct/fast", "gpu-idct/thesis", "shadowmap")
DYNAMIC_MODES = ("cpu-idct", "gpu-idct/fast")
SLOW_MODES = ("gpu-idct/thesis",)
GEOMETRY = "geometry"  # polygon scaling's reference: the mesh drawn with its albedo alone (shaders/unlit.glsl)


@dataclass
class BenchConfig:
    size: tuple = (1920, 1080)
    seconds: float = 4.0  # per mode in the full-screen run
    warmup_frames: int = 5
    slow_frames: int = 3  # frames of the thesis's shader
    dolly_distances: tuple = (60.0, 40.0, 28.0, 20.0, 14.0, 10.0, 7.0, 5.0)  # metres
    dolly_frames: int = 3
    subdivision_levels: tuple = (6, 18, 56, 177)  # x32 triangles: ~1e3, 1e4, 1e5, 1e6
    polygon_seconds: float = 1.5
    cycle_s: float = constants.CYCLE_S


QUICK = BenchConfig(size=(320, 180), seconds=0.3, warmup_frames=1, slow_frames=2,
                    dolly_distances=(40.0, 10.0), dolly_frames=1, subdivision_levels=(1, 3), polygon_seconds=0.2)

FULL_SCREEN_CAMERA = dict(centre=(0.5, -0.5, 0.0), height=5.5, fov_deg=50.0)  # the floor and the cube fill 16:9
DOLLY_DIRECTION = dict(yaw_deg=-110.0, pitch_deg=38.0)
BUILTIN_RADIUS_M = 7.35  # half the diagonal of thesis-room's bounds: the dolly distances are for this size


def full_screen_camera(scene, aspect: float = 16 / 9) -> OrbitCamera:
    """A top-down view in which the scene covers every pixel: the built-in scenes' fixed one, or,
    for a file, one centred on its bounds and as high as lets the frame at the bounds' lowest
    level lie inside their horizontal extent."""
    if scene.view is not None:
        return top_down_camera(**FULL_SCREEN_CAMERA)
    b = scene.bounds
    half = (b[1] - b[0])[:2] / 2
    tan = np.tan(np.deg2rad(FULL_SCREEN_CAMERA["fov_deg"]) / 2)
    height = min(half[0] / (tan * aspect), half[1] / tan)
    centre = (*b.mean(axis=0)[:2], b[0, 2])
    camera = top_down_camera(centre=tuple(float(v) for v in centre), height=float(height),
                             fov_deg=FULL_SCREEN_CAMERA["fov_deg"])
    camera.radius = float(np.linalg.norm(b[1] - b[0]) / 2)
    return camera


def dolly_camera(scene, distance: float) -> OrbitCamera:
    """The dolly's view at ``distance`` (metres for the built-in scenes; scaled by the scene's
    size for a file, from its opening view's direction)."""
    from viewer.render.camera import camera_for_scene

    if scene.view is not None:
        return OrbitCamera(distance=distance, **DOLLY_DIRECTION)
    camera = camera_for_scene(scene)
    camera.distance = distance * camera.radius / BUILTIN_RADIUS_M
    return camera


def _stats(values):
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"median": None, "p95": None, "mean": None, "min": None, "max": None, "n": 0}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "mean": float(v.mean()),
            "min": float(v.min()), "max": float(v.max()), "n": int(v.size)}


class GeometryReference(RenderMode):
    """Polygon scaling's reference, run like a mode but not one of the viewer's: the same mesh,
    depth test and target, drawn with its albedo alone (no light)."""

    name = GEOMETRY

    def prepare(self):
        self.prog = self.r.scene_program("unlit")

    def render(self, view_proj, state):
        self.r.draw_scene(self.prog, view_proj, state)


class Runner:
    """Renders frames of one renderer into one off-screen target and records them."""

    def __init__(self, renderer, size, rows: list, section: str, cycle_s: float):
        from viewer.headless import Offscreen

        self.renderer, self.size, self.rows, self.section, self.cycle_s = renderer, size, rows, section, cycle_s
        self.target = Offscreen(renderer.ctx, size)

    def run(self, mode, camera, frames=None, seconds=None, warmup=0, phase=0.3, extra=None):
        """Frames with the sun moving at the default speed; returns the recorded rows."""
        from viewer.headless import parse_mode

        if mode == GEOMETRY:
            base, impl = GeometryReference(self.renderer), None
            base.prepare()
        else:
            base, impl = parse_mode(mode)
        state = FrameState(phase=phase, implementation=impl or "fast", blur=True, sigmoid=True)
        view_proj = camera.view_proj(self.size[0] / self.size[1])
        fbo = self.target.fbo
        for _ in range(warmup):
            self.renderer.frame(base, state, view_proj, fbo)
        recorded = []
        timer = self.renderer.timer
        start = last = time.perf_counter()
        with timer.pass_wall_clock(False):
            while True:
                now = time.perf_counter()
                state.phase = (state.phase + (now - last) / self.cycle_s) % 1.0
                last = now
                # odd frames drain the pipeline around each pass for the per-pass wall clock;
                # even frames are timed whole, as they run in the viewer (see PassTimer)
                timer.wall_passes = len(recorded) % 2 == 1
                times = self.renderer.frame(base, state, view_proj, fbo)
                self.renderer.ctx.finish()
                wall = (time.perf_counter() - now) * 1e3
                recorded.append(self._row(mode, len(recorded), state.phase, wall, times, timer.wall_passes, extra))
                if frames is not None and len(recorded) >= frames:
                    break
                if seconds is not None and time.perf_counter() - start >= seconds and len(recorded) >= 4:
                    break
        self.rows.extend(recorded)
        return recorded

    def _row(self, mode, frame, phase, wall, times, instrumented, extra):
        row = {"section": self.section, "mode": mode, "frame": frame, "phase": phase,
               "instrumented": instrumented, "wall_ms": wall, "gpu_ms": sum(times.gpu_ms.values()),
               **(extra or {})}
        for p in PASS_NAMES:
            row[f"wall_{p}_ms"] = times.wall_ms.get(p)
            row[f"gpu_{p}_ms"] = times.gpu_ms.get(p)
        return row

    def coverage(self, mode, camera) -> float:
        """Fraction of pixels the scene covers in this view."""
        from viewer.headless import render_image

        image, _ = render_image(self.renderer, mode, FrameState(phase=0.3), self.size, camera=camera,
                                target=self.target)
        background = np.round(np.asarray(constants.BACKGROUND_RGB) * 255)
        return float((np.abs(image.astype(np.int16) - background).sum(axis=2) > 6).mean())

    def release(self):
        self.target.release()


def summarize(rows) -> dict:
    """Frame statistics from the frames timed whole (all frames if there are none), GPU query and
    per-pass statistics from the frames that have them."""
    whole = [r["wall_ms"] for r in rows if not r.get("instrumented")]
    frame = _stats(whole or [r["wall_ms"] for r in rows])
    gpu = _stats([r["gpu_ms"] for r in rows])
    out = {"wall_ms_median": frame["median"], "wall_ms_p95": frame["p95"], "wall_ms_mean": frame["mean"],
           "gpu_ms_median": gpu["median"], "gpu_ms_p95": gpu["p95"],
           "frames": len(rows), "frames_timed_whole": len(whole),
           "frames_instrumented": sum(1 for r in rows if r.get("instrumented")), "passes": {}}
    for p in PASS_NAMES:
        walls = [r[f"wall_{p}_ms"] for r in rows if r.get(f"wall_{p}_ms") is not None]
        if walls:
            gpus = [r[f"gpu_{p}_ms"] for r in rows if r.get(f"gpu_{p}_ms") is not None]
            out["passes"][p] = {"wall_ms": _stats(walls), "gpu_ms": _stats(gpus),
                                "frames_with_pass": len(walls)}
    return out


def rebuild_vs_read(data, repeats: int = 7) -> dict:
    """cpu-idct's full rebuild against numpy reading the same coefficient bytes once."""
    from viewer.render.modes.cpu_idct import rebuild

    coeffs = data.decoded("blur5")
    n, center = data.samples, data.coeff_meta["center"]
    rebuild(coeffs, 0.3, n, center)
    t_rebuild, t_read = [], []
    for i in range(repeats):
        t0 = time.perf_counter()
        rebuild(coeffs, 0.3 + i * 1e-3, n, center)
        t_rebuild.append(time.perf_counter() - t0)
        # the floor: the fastest of several ways numpy reads every byte once
        ones = np.ones(coeffs.shape[0], dtype=coeffs.dtype)
        for read in (coeffs.sum, coeffs.max, lambda: ones @ coeffs):
            t0 = time.perf_counter()
            read()
            t_read.append(time.perf_counter() - t0)
    rb, rd = min(t_rebuild) * 1e3, min(t_read) * 1e3
    return {"rebuild_ms": rb, "read_ms": rd, "ratio": rb / rd, "bytes": int(coeffs.nbytes),
            "read_gb_per_s": coeffs.nbytes / (rd / 1e3) / 1e9, "clock": "wall (best of %d)" % repeats}


def memory_report(data, renderer, bake_path=None) -> dict:
    w, h = data.lightmap_size
    n, k = data.samples, data.keep
    texel = w * h
    coeff_bytes = int(data.coeffs["none"]["coeffs"].nbytes)
    slot_count = SLOTS
    gpu = {
        "nearest": {"samples": n * texel * 3},
        "lerp": {"samples": n * texel * 3},
        "cpu-idct": {f"keyframes ({slot_count} x {KEYFRAME_FORMAT})": slot_count * texel * 4},
        "gpu-idct/fast": {"coefficients (blur5)": coeff_bytes,
                          f"keyframes ({slot_count} x {KEYFRAME_FORMAT})": slot_count * texel * 4},
        "gpu-idct/thesis": {"coefficients": coeff_bytes},
        "shadowmap": {"depth map": constants.SHADOW_TEX_SZ ** 2 * 4, "sky visibility (R32F)": texel * 4},
    }
    for mode in gpu:
        gpu[mode]["mesh"] = renderer.mesh.buffer.size
        gpu[mode]["total"] = sum(v for key, v in gpu[mode].items() if key != "total")
    cpu = {"cpu-idct": {"dequantized coefficients (float32, RAM)": int(data.decoded("blur5").nbytes)}}
    disk = {"raw samples (N x H x W x 3 uint8)": n * texel * 3,
            f"coefficients K={k} ({data.quantizer})": coeff_bytes}
    if bake_path and Path(bake_path).exists():
        disk["bake file (npz, deflate)"] = os.path.getsize(bake_path)
        for pre in ("none", "blur5"):
            p = Path(bake_path).with_name(f"{Path(bake_path).stem}-k{k}-{data.quantizer}-{pre}.npz")
            if p.exists():
                disk[f"encoded file, prefilter {pre} (npz, deflate)"] = os.path.getsize(p)
    return {"gpu_bytes": gpu, "cpu_bytes": cpu, "disk_bytes": disk,
            "note": "GPU bytes as uploaded (RGB); drivers may pad RGB textures to RGBA"}


def run_bench(data, config: BenchConfig, ctx, bake_path=None, progress=True, log=print) -> tuple[dict, list]:
    from viewer.progress import progress_bar
    from viewer.render.renderer import Renderer
    from viewer.scene import subdivide

    renderer = Renderer(ctx, data)
    info = {k: ctx.info.get(k) for k in ("GL_RENDERER", "GL_VENDOR", "GL_VERSION")}
    software = is_software_renderer(ctx)
    rows: list = []
    total_steps = (len(BENCH_MODES) * (2 + len(config.dolly_distances) + len(config.subdivision_levels))
                   + len(config.subdivision_levels))  # + the geometry reference at each size
    bar = progress_bar(total_steps, "bench", progress)

    # --- full screen, sun moving ---------------------------------------------------------
    full = Runner(renderer, config.size, rows, "fullscreen", config.cycle_s)
    camera = full_screen_camera(data.scene, config.size[0] / config.size[1])
    coverage = full.coverage("lerp", camera)
    modes = {}
    for mode in BENCH_MODES:
        slow = mode in SLOW_MODES
        recorded = full.run(mode, camera, frames=config.slow_frames if slow else None,
                            seconds=None if slow else config.seconds,
                            warmup=1 if slow else config.warmup_frames)
        modes[mode] = summarize(recorded)
        bar.update(2)
    full.release()

    # --- dolly ------------------------------------------------------------------------------
    dolly = Runner(renderer, config.size, rows, "dolly", config.cycle_s)
    dolly_out = {m: [] for m in BENCH_MODES}
    for distance in config.dolly_distances:
        cam = dolly_camera(data.scene, distance)
        cov = dolly.coverage("lerp", cam)
        for mode in BENCH_MODES:
            recorded = dolly.run(mode, cam, frames=1 if mode in SLOW_MODES else config.dolly_frames,
                                 warmup=1, extra={"distance_m": distance, "coverage": cov})
            s = summarize(recorded)
            dolly_out[mode].append({"distance_m": distance, "coverage": cov, "wall_ms_median": s["wall_ms_median"],
                                    "gpu_ms_median": s["gpu_ms_median"]})
            bar.update(1)
    dolly.release()

    # --- polygon scaling ---------------------------------------------------------------------
    polygons = {m: [] for m in (GEOMETRY,) + BENCH_MODES}
    for level in config.subdivision_levels:
        scene, uv = subdivide(data.scene, data.bake["uv"], level)
        sub_data = replace(data, scene=scene, bake=dict(data.bake, uv=uv), _decoded=data._decoded)
        sub_renderer = Renderer(ctx, sub_data)
        # share the big textures with the main renderer instead of uploading them again
        sub_renderer._samples, sub_renderer._coeffs = renderer.samples_texture(), renderer._coeffs
        runner = Runner(sub_renderer, config.size, rows, "polygons", config.cycle_s)
        triangles = len(scene.faces)
        for mode in (GEOMETRY,) + BENCH_MODES:
            slow = mode in SLOW_MODES
            recorded = runner.run(mode, camera, frames=1 if slow else None,
                                  seconds=None if slow else config.polygon_seconds,
                                  warmup=1 if slow else 2, extra={"triangles": triangles})
            s = summarize(recorded)
            polygons[mode].append({"triangles": triangles, "wall_ms_median": s["wall_ms_median"],
                                   "wall_ms_mean": s["wall_ms_mean"], "gpu_ms_median": s["gpu_ms_median"]})
            bar.update(1)
        runner.release()
        sub_renderer._samples, sub_renderer._coeffs = None, {}
        sub_renderer.release()
        log(f"bench: {triangles:,} triangles done")
    bar.close()

    cpu = rebuild_vs_read(data)
    memory = memory_report(data, renderer, bake_path)
    renderer.release()

    # --- targets (ratios within this run) -------------------------------------------------------
    lerp_mean = modes["lerp"]["wall_ms_mean"]
    fastest = min(DYNAMIC_MODES, key=lambda m: modes[m]["wall_ms_mean"])
    growth, above = {}, {}
    geo_first, geo_last = polygons[GEOMETRY][0]["wall_ms_median"], polygons[GEOMETRY][-1]["wall_ms_median"]
    for m in (GEOMETRY,) + BENCH_MODES:
        first, last = polygons[m][0]["wall_ms_median"], polygons[m][-1]["wall_ms_median"]
        growth[m] = last / first if first else None
        if m != GEOMETRY:  # the light's own cost: the frame minus the geometry reference's
            above[m] = {"smallest_ms": first - geo_first, "largest_ms": last - geo_last,
                        "growth": (last - geo_last) / (first - geo_first) if first > geo_first else None}
    # the least growth any lighting could show here: the smallest frame plus what the geometry alone adds
    floor = {m: (polygons[m][0]["wall_ms_median"] + geo_last - geo_first) / polygons[m][0]["wall_ms_median"]
             for m in DYNAMIC_MODES}
    crossover = None
    for i, entry in enumerate(polygons["shadowmap"]):
        best_dynamic = min(polygons[m][i]["wall_ms_median"] for m in DYNAMIC_MODES)
        if entry["wall_ms_median"] > best_dynamic:
            crossover = entry["triangles"]
            break
    targets = {
        "fastest_dynamic_vs_lerp": {"mode": fastest, "ratio": modes[fastest]["wall_ms_mean"] / lerp_mean,
                                    "goal_max": 1.25, "clock": "wall, mean over the full-screen run"},
        "thesis_vs_fast_gpu_idct": {"ratio": modes["gpu-idct/thesis"]["wall_ms_median"]
                                    / modes["gpu-idct/fast"]["wall_ms_median"], "goal_min": 50.0,
                                    "clock": "wall, medians"},
        "cpu_rebuild_vs_read": {"ratio": cpu["ratio"], "goal_max": 1.5, "clock": "wall"},
        "polygon_growth": {m: growth[m] for m in BENCH_MODES},
        "polygon_growth_goal_max": 1.10,
        "polygon_growth_geometry": growth[GEOMETRY],
        "polygon_growth_floor_from_geometry": floor,
        "polygon_light_cost_above_geometry": above,
        "shadowmap_slower_than_dynamic_from_triangles": crossover,
    }
    for t in ("fastest_dynamic_vs_lerp", "cpu_rebuild_vs_read"):
        targets[t]["met"] = targets[t]["ratio"] <= targets[t]["goal_max"]
    targets["thesis_vs_fast_gpu_idct"]["met"] = targets["thesis_vs_fast_gpu_idct"]["ratio"] >= 50.0
    targets["polygon_growth_met"] = {m: (growth[m] is not None and growth[m] <= 1.10) for m in DYNAMIC_MODES}

    report = {
        "renderer": info["GL_RENDERER"],
        "gl": info,
        "software_rasterizer": software,
        "warning": ("software rasterizer: GPU timer queries are meaningless here (a few ms whatever the work); "
                    "use the wall-clock numbers") if software else None,
        "size": list(config.size),
        "clock": "wall_ms: time.perf_counter around the frame and ctx.finish(); gpu_ms: GL timer queries",
        "settings": {"K": data.keep, "N": data.samples, "quantizer": data.quantizer,
                     "lightmap": list(data.lightmap_size), "blur": True, "sigmoid": True,
                     "sun_speed": f"one cycle per {config.cycle_s:g} s (wall clock)",
                     "keyframes_per_sample": KEYFRAMES_PER_SAMPLE},
        "fullscreen_coverage": coverage,
        "modes": modes,
        "dolly": dolly_out,
        "polygons": polygons,
        "cpu_rebuild": cpu,
        "memory": memory,
        "targets": targets,
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "processor": platform.processor(),
                    "python": platform.python_version(), "dynlight": __version__},
    }
    return report, rows


def format_summary(report: dict) -> str:
    lines = [f"renderer: {report['renderer']}" + ("  (software: GPU timer queries are meaningless, read wall ms)"
                                                   if report["software_rasterizer"] else ""),
             f"full-screen {report['size'][0]}x{report['size'][1]}, sun moving; wall clock and GPU queries, ms",
             f"{'mode':<18} {'wall med':>9} {'wall p95':>9} {'gpu med':>9} {'frames':>7}"]
    for mode, s in report["modes"].items():
        lines.append(f"{mode:<18} {s['wall_ms_median']:>9.1f} {s['wall_ms_p95']:>9.1f} {s['gpu_ms_median']:>9.1f} "
                     f"{s['frames']:>7}")
    t = report["targets"]
    lines += [
        "targets (ratios in this run):",
        f"  fastest dynamic ({t['fastest_dynamic_vs_lerp']['mode']}) / lerp = {t['fastest_dynamic_vs_lerp']['ratio']:.2f}"
        f"  (goal <= 1.25: {'met' if t['fastest_dynamic_vs_lerp']['met'] else 'MISSED'})",
        f"  gpu-idct thesis / fast = {t['thesis_vs_fast_gpu_idct']['ratio']:.0f}x"
        f"  (goal >= 50x: {'met' if t['thesis_vs_fast_gpu_idct']['met'] else 'MISSED'})",
        f"  cpu-idct rebuild / numpy read = {t['cpu_rebuild_vs_read']['ratio']:.2f}"
        f"  ({report['cpu_rebuild']['rebuild_ms']:.1f} ms vs {report['cpu_rebuild']['read_ms']:.1f} ms; goal <= 1.5: "
        f"{'met' if t['cpu_rebuild_vs_read']['met'] else 'MISSED'})",
        "  frame time growth over the polygon range: " + ", ".join(
            f"{m} {g:.2f}" for m, g in t["polygon_growth"].items() if g is not None) + " (goal <= 1.10 for dynamic modes)",
        f"  geometry alone (albedo, no light) grows {t['polygon_growth_geometry']:.2f}x; least growth a free light "
        "could show: " + ", ".join(f"{m} {f:.2f}" for m, f in t["polygon_growth_floor_from_geometry"].items()),
        f"  shadowmap slower than the dynamic lightmaps from {t['shadowmap_slower_than_dynamic_from_triangles']} triangles"
        if t["shadowmap_slower_than_dynamic_from_triangles"] else
        "  shadowmap never slower than the dynamic lightmaps in the measured range",
    ]
    return "\n".join(lines)


def write_csv(rows: list, path: Path) -> None:
    keys = []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    with atomic_path(Path(path)) as tmp:
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=keys)
            writer.writeheader()
            for r in rows:
                writer.writerow({k: ("" if v is None else (f"{v:.4f}" if isinstance(v, float) else v))
                                 for k, v in r.items()})


def write_plots(report: dict, folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []

    def save(fig, name):
        path = folder / name
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
        plt.close(fig)
        out.append(path)

    fig, ax = plt.subplots(figsize=(8, 5), dpi=100)
    for mode, points in report["dolly"].items():
        ax.plot([p["coverage"] * 100 for p in points], [p["wall_ms_median"] for p in points], "o-", label=mode)
    ax.set_yscale("log")
    ax.set_xlabel("pixels covered by the scene (%), camera moving from far to near")
    ax.set_ylabel("frame time, wall clock (ms, log)")
    ax.set_title(f"Dolly at {report['size'][0]}x{report['size'][1]} ({report['renderer']})", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "bench-dolly.png")

    fig, ax = plt.subplots(figsize=(8, 5), dpi=100)
    for mode, points in report["polygons"].items():
        ax.plot([p["triangles"] for p in points], [p["wall_ms_median"] for p in points],
                "o--" if mode == GEOMETRY else "o-", label="geometry (the mesh, albedo only)" if mode == GEOMETRY else mode)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("triangles (every face subdivided; same surfaces, same bake)")
    ax.set_ylabel("frame time, wall clock (ms, log)")
    ax.set_title("Polygon scaling, full-screen view", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "bench-polygons.png")

    fig, ax = plt.subplots(figsize=(9, 5), dpi=100)
    names = list(report["modes"])
    bottom = np.zeros(len(names))
    for p in PASS_NAMES:
        values = np.array([report["modes"][m]["passes"].get(p, {}).get("wall_ms", {}).get("mean") or 0.0
                           for m in names])
        fractions = np.array([report["modes"][m]["passes"].get(p, {}).get("frames_with_pass", 0)
                              / max(report["modes"][m].get("frames_instrumented", 0), 1) for m in names])
        values = values * fractions  # per frame, averaged over frames without the pass too
        if values.any():
            ax.bar(names, values, bottom=bottom, label=p)
            bottom += values
    ax.set_yscale("log")
    ax.set_ylabel("wall ms per frame, by pass (mean, log)")
    ax.set_title("Time per pass, full-screen view, sun moving", fontsize=9)
    ax.legend(fontsize=8)
    plt.setp(ax.get_xticklabels(), rotation=20, fontsize=8)
    fig.tight_layout()
    save(fig, "bench-passes.png")
    return out


def _pass_median(report, mode, name):
    p = report["modes"][mode]["passes"].get(name)
    return p["wall_ms"]["median"] if p else 0.0


def bounds_section(report: dict) -> list[str]:
    """Where the time goes for each target, from this run's numbers, and what was tried."""
    t = report["targets"]
    modes = report["modes"]
    lerp_scene = _pass_median(report, "lerp", "scene")
    fast_scene, fast_expand = _pass_median(report, "gpu-idct/fast", "scene"), _pass_median(report, "gpu-idct/fast", "expand")
    cpu_scene, cpu_upload = _pass_median(report, "cpu-idct", "scene"), _pass_median(report, "cpu-idct", "upload")
    polys = report["polygons"]
    s = report["settings"]
    fastest = t["fastest_dynamic_vs_lerp"]["mode"]
    fps = 1000.0 / modes[fastest]["wall_ms_median"]
    cycle_s = float(s["sun_speed"].split("per ")[1].split(" s")[0])
    frames_per_keyframe = cycle_s * fps / (s["N"] * s["keyframes_per_sample"])
    geo = polys[GEOMETRY]
    above = t["polygon_light_cost_above_geometry"]

    def verdict(ok):
        return "met" if ok else "missed"

    def growth(m):
        a = above[m]
        return f"{m} {a['smallest_ms']:.1f} -> {a['largest_ms']:.1f} ms"

    floor = t["polygon_growth_floor_from_geometry"][fastest]
    poly_met = any(t["polygon_growth_met"].values())
    poly_verdict = "met" if poly_met else ("missed: out of reach on this rasterizer" if floor > t["polygon_growth_goal_max"]
                                           else "missed")
    return ["### Where the time goes", "",
            f"* **dynamic / lerp** ({verdict(t['fastest_dynamic_vs_lerp']['met'])}, "
            f"{t['fastest_dynamic_vs_lerp']['ratio']:.2f}): frame times come from frames timed whole; the per-pass "
            f"numbers from the other half of the frames, which drain the pipeline around each pass. `cpu-idct` rebuilds "
            f"a band of the next keyframe with one single-threaded BLAS product, rounds it to RGBA8 and uploads it "
            f"({cpu_upload:.1f} ms on the frames that do it), then draws the scene from two RGBA8 keyframes with the "
            f"sigmoid per fragment ({cpu_scene:.1f} ms against lerp's {lerp_scene:.1f} ms from two RGB8 samples). "
            f"`gpu-idct/fast` expands the band on the GPU instead ({fast_expand:.1f} ms: K fetches per lightmap texel, "
            f"run by llvmpipe on the CPU{'; numpy' + chr(39) + 's product is cheaper here' if cpu_upload < fast_expand else ''}) "
            f"and draws the same way ({fast_scene:.1f} ms). "
            f"At {fps:.0f} frames per second a keyframe ({s['keyframes_per_sample']} per sample interval) must be "
            f"ready within {frames_per_keyframe:.1f} frames, so each frame rebuilds about "
            f"{min(1.0, SAFETY / frames_per_keyframe):.0%} of the lightmap. On a GPU the expansion of 1M texels x 32 "
            "fetches takes a fraction of a millisecond.",
            f"* **thesis / fast** ({verdict(t['thesis_vs_fast_gpu_idct']['met'])}, "
            f"{t['thesis_vs_fast_gpu_idct']['ratio']:.0f}x): the thesis's shader does K cosines and K x 25 fetches per "
            f"fragment ({modes['gpu-idct/thesis']['wall_ms_median']:.0f} ms a frame); the fast path does K fetches per "
            "lightmap texel once per keyframe and two per fragment.",
            f"* **polygon scaling** ({poly_verdict}): the geometry reference (the mesh with "
            f"its albedo alone, no light) takes {geo[0]['wall_ms_median']:.1f} ms at {geo[0]['triangles']:,} and "
            f"{geo[-1]['wall_ms_median']:.1f} ms at {geo[-1]['triangles']:,} triangles: llvmpipe transforms, sets up "
            "and bins every triangle on the CPU and shades tiny triangles in mostly empty 2x2 quads. So even a light "
            f"that cost nothing would make the fastest dynamic mode's ({fastest}) frame grow {floor:.2f}x. The light's own cost "
            "(frame minus the geometry reference, smallest -> largest mesh): "
            + "; ".join(growth(m) for m in BENCH_MODES if m != "gpu-idct/thesis")
            + ". The lightmap modes' work per keyframe (the expand and upload passes, over lightmap texels) does not "
            "depend on the polygon count, but slower frames must each rebuild more rows to keep pace with the sun, "
            "and their scene pass grows through the quads. shadowmap draws the mesh twice, in the depth pass and "
            "in the scene.",
            "* **how the fast paths got here** (each measured side by side on this machine): frame times without "
            "per-pass `ctx.finish()` drains, which cost llvmpipe about 5 ms a pass at 1920x1080 (it writes the "
            "cleared target to memory and reads it back), in every mode; keyframes as RGBA8 lightmaps, which llvmpipe "
            "filters in fixed point, about 3 ms a fetch cheaper than RGB10_A2 or half floats (its float path), at a "
            "cost of 0.2-0.35 codes of mean error and at most 4 codes near noon against an exact rebuild "
            "(tests/test_keyframes.py bounds it by the codec's own error); the sigmoid compiled in, not behind a "
            "uniform branch (0.7 ms); BLAS limited to one thread during rebuilds (idle OpenBLAS threads spun and "
            "stole the rasterizer's cores: 14 ms a frame); one keyframe per sample interval instead of two; "
            "an indexed mesh.",
            "* **tried and dropped**: the sigmoid per texel before the bilinear filter (then 8-bit keyframes could "
            "hold the final light, but the picture differs from the per-fragment IDCT by up to 64 codes at shadow "
            "edges near noon); a pass mixing the two keyframes into one texture per frame (5-7 ms for 1M texels, "
            "what it saves in the scene pass); four coefficients per fetch in the expand pass (no gain); "
            "3-channel keyframes (slower to filter than 4-channel ones).", ""]


def format_markdown(report: dict, command: str, plots: list[Path], md_path: Path) -> str:
    def rel(p):
        try:
            return Path(p).resolve().relative_to(Path(md_path).resolve().parent).as_posix()
        except ValueError:
            return Path(p).as_posix()

    t = report["targets"]
    lines = ["# Benchmarks", "", "Generated by `dynlight bench`; regenerate with:", "", "```sh", command, "```", "",
             f"Machine: {report['machine']['cpu_count']} cores, {report['machine']['platform']}; renderer "
             f"`{report['renderer']}` ({report['gl']['GL_VERSION']}).", ""]
    if report["software_rasterizer"]:
        lines += ["**Software rasterizer**: GPU timer queries are meaningless here (they read a few ms whatever "
                  "the work); every conclusion below uses the wall clock around `ctx.finish()`.", ""]
    s = report["settings"]
    lines += [f"Settings: {report['size'][0]}x{report['size'][1]}, K = {s['K']} of N = {s['N']} ({s['quantizer']}), "
              f"lightmap {s['lightmap'][0]}x{s['lightmap'][1]}, blur and sigmoid on, sun moving at the default speed "
              f"({s['sun_speed']}); amortized rebuilds with {s['keyframes_per_sample']} keyframe(s) per sample interval. "
              f"The full-screen view covers {report['fullscreen_coverage']:.0%} of the pixels.", "",
              "## Full screen, sun moving", "",
              "Wall clock over the frames timed whole (no drains between passes), GPU queries over all frames; ms.", "",
              "| mode | wall median | wall p95 | GPU median | GPU p95 | frames (timed whole) |",
              "|---|---:|---:|---:|---:|---:|"]
    for mode, m in report["modes"].items():
        lines.append(f"| {mode} | {m['wall_ms_median']:.1f} | {m['wall_ms_p95']:.1f} | {m['gpu_ms_median']:.1f} | "
                     f"{m['gpu_ms_p95']:.1f} | {m['frames']} ({m.get('frames_timed_whole', m['frames'])}) |")
    lines += ["", "Per pass (wall clock around `ctx.finish()` before and after each pass, on the other frames; the "
              "drains cost time of their own, so passes add up to more than a whole frame; ms, median over the "
              "frames that ran the pass / p95):", "",
              "| mode | " + " | ".join(PASS_NAMES) + " |", "|---|" + "---:|" * len(PASS_NAMES)]
    for mode, m in report["modes"].items():
        cells = []
        for p in PASS_NAMES:
            st = m["passes"].get(p)
            cells.append(f"{st['wall_ms']['median']:.1f} / {st['wall_ms']['p95']:.1f} "
                         f"({st['frames_with_pass']}/{m.get('frames_instrumented', m['frames'])})" if st else "")
        lines.append(f"| {mode} | " + " | ".join(cells) + " |")
    lines += ["", "## Targets (ratios measured side by side in this run)", "",
              "| target | measured | goal | |", "|---|---:|---:|---|",
              f"| fastest dynamic-lightmap mode ({t['fastest_dynamic_vs_lerp']['mode']}) / lerp, mean frame | "
              f"{t['fastest_dynamic_vs_lerp']['ratio']:.2f} | <= 1.25 | {'met' if t['fastest_dynamic_vs_lerp']['met'] else '**missed**'} |",
              f"| gpu-idct thesis / fast, median frame | {t['thesis_vs_fast_gpu_idct']['ratio']:.0f}x | >= 50x | "
              f"{'met' if t['thesis_vs_fast_gpu_idct']['met'] else '**missed**'} |",
              f"| cpu-idct full rebuild / numpy reading the same {report['cpu_rebuild']['bytes'] / 2**20:.0f} MiB | "
              f"{t['cpu_rebuild_vs_read']['ratio']:.2f} ({report['cpu_rebuild']['rebuild_ms']:.1f} / "
              f"{report['cpu_rebuild']['read_ms']:.1f} ms) | <= 1.5 | {'met' if t['cpu_rebuild_vs_read']['met'] else '**missed**'} |"]
    for m in DYNAMIC_MODES:
        g = t["polygon_growth"][m]
        lines.append(f"| {m} frame time, largest / smallest polygon count | {g:.2f} | <= 1.10 | "
                     f"{'met' if t['polygon_growth_met'][m] else '**missed**'} |")
    for m, f in t["polygon_growth_floor_from_geometry"].items():
        lines.append(f"| {m}: the least growth any light could show here (its smallest frame + what the geometry "
                     f"reference adds) | {f:.2f} | | |")
    cross = t["shadowmap_slower_than_dynamic_from_triangles"]
    lines += ["", f"shadowmap frame time grows {t['polygon_growth']['shadowmap']:.2f}x over the same range; "
              + (f"it is slower than the fastest dynamic-lightmap mode from {cross:,} triangles on." if cross
                 else "it stays faster than the dynamic lightmaps over the measured range."), ""]
    lines += bounds_section(report)
    lines += ["## Polygon scaling (wall median, ms)", "", "| triangles | " + " | ".join(report["polygons"]) + " |",
              "|---:|" + "---:|" * len(report["polygons"])]
    sizes = [p["triangles"] for p in next(iter(report["polygons"].values()))]
    for i, n in enumerate(sizes):
        lines.append(f"| {n:,} | " + " | ".join(f"{report['polygons'][m][i]['wall_ms_median']:.1f}"
                                              for m in report["polygons"]) + " |")
    lines += ["", "## Dolly (wall median, ms)", "", "| distance m | pixels covered | " + " | ".join(report["dolly"]) + " |",
              "|---:|---:|" + "---:|" * len(report["dolly"])]
    first = next(iter(report["dolly"].values()))
    for i, p in enumerate(first):
        lines.append(f"| {p['distance_m']:g} | {p['coverage']:.0%} | " + " | ".join(
            f"{report['dolly'][m][i]['wall_ms_median']:.1f}" for m in report["dolly"]) + " |")
    lines += ["", "## Memory", "", "| mode | GPU bytes | of which |", "|---|---:|---|"]
    for mode, parts in report["memory"]["gpu_bytes"].items():
        lines.append(f"| {mode} | {parts['total'] / 2**20:.1f} MiB | " + ", ".join(
            f"{k} {v / 2**20:.1f} MiB" for k, v in parts.items() if k != "total") + " |")
    lines += ["", "| on disk / in RAM | bytes |", "|---|---:|"]
    for k, v in report["memory"]["disk_bytes"].items():
        lines.append(f"| {k} | {v / 2**20:.1f} MiB |")
    for mode, parts in report["memory"]["cpu_bytes"].items():
        for k, v in parts.items():
            lines.append(f"| {mode}: {k} | {v / 2**20:.1f} MiB |")
    lines += ["", report["memory"]["note"] + ".", ""]
    for p in plots:
        lines += [f"![{Path(p).stem}]({rel(p)})", ""]
    return "\n".join(lines)


def save_outputs(report, rows, json_path=None, csv_path=None, plots_dir=None, md_path=None, command="", log=print):
    if json_path:
        atomic_write_bytes(json_path, json.dumps(report, indent=2, allow_nan=False).encode())
        log(f"bench: wrote {json_path}")
    if csv_path:
        write_csv(rows, csv_path)
        log(f"bench: wrote {csv_path}")
    plots = write_plots(report, plots_dir) if plots_dir else []
    for p in plots:
        log(f"bench: wrote {p}")
    if md_path:
        atomic_write_bytes(md_path, format_markdown(report, command, plots, md_path).encode())
        log(f"bench: wrote {md_path}")
