"""`dynlight bench`'s measurements: frame times of every mode, as the thesis measured them
(section 4.8), and more. (viewer/bench/targets.py holds the targets, report.py the outputs.)

* **full screen**: a fixed view where the scene fills the 1920x1080 frame, the sun moving at the
  default speed (the phase follows the wall clock, one cycle per 64 s), each mode warmed up and
  then run for a few seconds (a few frames for the thesis's per-fragment IDCT, which takes
  seconds per frame on a software rasterizer);
* **dolly**: the camera from far to near, so that more and more pixels are shaded (fig. 4.13-4.15);
* **polygons**: the scene with every triangle subdivided (1e3 .. 1e6 triangles, the same
  surfaces, so the same bake and coefficients serve every size), each mode timed at each size;
* **cpu-idct rebuild** against the memory-bandwidth floor: numpy reading the same coefficient
  bytes once, side by side in the same run;
* **memory** (memory.py): bytes each mode keeps on the GPU and on disk, and the process's resident
  memory right after each mode's first full-screen run.

Every time is measured twice: the wall clock around ``ctx.finish()`` (meaningful everywhere)
and GPU timer queries (meaningful on real GPUs only; on llvmpipe they read a few ms whatever
the work, and the report says so). Ratios are taken within one run.
"""

from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass

import numpy as np

from viewer import __version__, constants
from viewer.codec.sigmoid import DEFAULT_CURVE as SIGMOID_DEFAULT
from viewer.render.camera import OrbitCamera, top_down_camera
from viewer.render.gl import PASS_NAMES, is_software_renderer
from viewer.render.keyframes import KEYFRAMES_PER_SAMPLE
from viewer.render.modes import FrameState, RenderMode
from viewer.bench.modes import BENCH_MODES, GEOMETRY, SLOW_MODES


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
        state = FrameState(phase=phase, implementation=impl or "fast", blur=True, sigmoid=SIGMOID_DEFAULT)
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




def run_bench(data, config: BenchConfig, ctx, bake_path=None, progress=True, log=print) -> tuple[dict, list]:
    """Every measurement, then the targets evaluated on them: (report, one row per frame)."""
    from viewer.bench.memory import RESIDENT_BEFORE, memory_report, resident_bytes
    from viewer.bench.targets import evaluate, polygon_analysis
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

    # --- full screen, sun moving; resident memory after each mode's first run ------------------
    full = Runner(renderer, config.size, rows, "fullscreen", config.cycle_s)
    camera = full_screen_camera(data.scene, config.size[0] / config.size[1])
    resident = {RESIDENT_BEFORE: resident_bytes()}
    coverage = full.coverage("lerp", camera)
    modes = {}
    for mode in BENCH_MODES:
        slow = mode in SLOW_MODES
        recorded = full.run(mode, camera, frames=config.slow_frames if slow else None,
                            seconds=None if slow else config.seconds,
                            warmup=1 if slow else config.warmup_frames)
        resident[mode] = resident_bytes()
        modes[mode] = summarize(recorded)
        bar.update(2)
    full.release()
    memory = memory_report(data, renderer, resident, bake_path)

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

    # --- polygon scaling: the same renderer, textures and modes, each subdivided mesh in turn ------
    polygons = {m: [] for m in (GEOMETRY,) + BENCH_MODES}
    runner = Runner(renderer, config.size, rows, "polygons", config.cycle_s)
    for level in config.subdivision_levels:
        scene, uv = subdivide(data.scene, data.bake["uv"], level)
        renderer.replace_mesh(scene, uv)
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
        log(f"bench: {triangles:,} triangles done")
    runner.release()
    bar.close()

    cpu = rebuild_vs_read(data)
    renderer.release()

    report = {
        "renderer": info["GL_RENDERER"],
        "gl": info,
        "software_rasterizer": software,
        "warning": ("software rasterizer: GPU timer queries are meaningless here (a few ms whatever the work); "
                    "use the wall-clock numbers") if software else None,
        "size": list(config.size),
        "clock": "wall_ms: time.perf_counter around the frame and ctx.finish(); gpu_ms: GL timer queries",
        "settings": {"K": data.keep, "N": data.samples, "quantizer": data.quantizer,
                     "lightmap": list(data.lightmap_size), "blur": True, "sigmoid": SIGMOID_DEFAULT,
                     "cycle_s": config.cycle_s, "sun_speed": f"one cycle per {config.cycle_s:g} s (wall clock)",
                     "keyframes_per_sample": KEYFRAMES_PER_SAMPLE},
        "fullscreen_coverage": coverage,
        "modes": modes,
        "dolly": dolly_out,
        "polygons": polygons,
        "cpu_rebuild": cpu,
        "memory": memory,
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "processor": platform.processor(),
                    "python": platform.python_version(), "dynlight": __version__},
    }
    report["targets"] = evaluate(report)
    report["polygon_analysis"] = polygon_analysis(polygons)
    return report, rows
