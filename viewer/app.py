"""The interactive viewer: a moderngl-window WindowConfig.

Hotkeys (each shows a short on-screen message and logs one line on stdout):

    1..7        mode: 1 nearest, 2 lerp, 3 cpu-idct, 4 gpu-idct, 5 shadowmap, 6 split, 7 difference
    Space       pause / resume the sun
    Left/Right  scrub the phase by a quarter of a sample interval (also while paused)
    + / -       sun speed x2 / /2 (0.25x .. 16x of one cycle per 64 s)
    B           5x5 blur on/off (cpu-idct, gpu-idct)
    G           sigmoid contrast curve (eq. 4.2) on/off (cpu-idct, gpu-idct)
    I           gpu-idct implementation: fast / thesis
    L           light only (albedo 1) on/off
    C           split/difference: cycle the right-hand mode
    P           screenshot (PNG in the current folder)
    H           help on/off
    Esc         quit

Mouse: drag to orbit, wheel to zoom; W/A/S/D move the orbit's centre.
"""

from __future__ import annotations

import csv
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import glfw
import moderngl_window as mglw

from viewer import constants
from viewer.assets import commit_temp, temp_beside
from viewer.codec.sigmoid import contrast_a
from viewer.render.camera import camera_for_scene
from viewer.render.gl import PASS_NAMES, is_software_renderer
from viewer.render.modes import MODE_ORDER, FrameState
from viewer.sun import hour

PASS_WALL_EVERY = 8  # frames between frames whose passes are timed with the wall clock
HELP_LINES = [line.strip() for line in __doc__.split("Hotkeys")[1].splitlines()[2:] if line.strip()]


@dataclass
class ViewOptions:
    data: object = None  # viewer.pipeline.ViewData
    mode: str = "gpu-idct"
    phase: float = 0.3
    implementation: str = "fast"
    blur: bool = True
    sigmoid: bool = True
    paused: bool = False
    speed: float = 1.0
    frames: int = 0  # stop after this many frames (0: run until closed)
    log_frames: Path | None = None
    hud: bool = True
    screenshot_dir: Path = Path(".")
    cycle_s: float = constants.CYCLE_S


class FrameLog:
    """CSV, one row per frame; written to a temporary file and renamed into place at close."""

    COLUMNS = (["frame", "mode", "phase"] + [f"gpu_{p}_ms" for p in PASS_NAMES]
               + [f"wall_{p}_ms" for p in PASS_NAMES] + ["gpu_ms", "wall_ms", "pass_wall"])

    def __init__(self, path: Path):
        self.path = Path(path)
        self.tmp = temp_beside(self.path)
        self.fh = open(self.tmp, "w", newline="")
        self.writer = csv.writer(self.fh)
        self.writer.writerow(self.COLUMNS)

    def row(self, frame, mode, phase, times, wall_ms, pass_wall: bool):
        gpu = [times.gpu_ms.get(p, "") for p in PASS_NAMES]
        wall = [times.wall_ms.get(p, "") for p in PASS_NAMES]
        fmt = lambda v: f"{v:.3f}" if isinstance(v, float) else v  # noqa: E731
        self.writer.writerow([frame, mode, f"{phase:.6f}", *map(fmt, gpu), *map(fmt, wall),
                              f"{sum(times.gpu_ms.values()):.3f}", f"{wall_ms:.3f}", int(pass_wall)])

    def close(self):
        """Commit the log (fsync, usual permissions, rename into place)."""
        if self.fh.closed:
            return
        self.fh.close()
        commit_temp(self.tmp, self.path)

    def abort(self):
        """Drop the log of a run that failed or was interrupted: nothing under the target name."""
        if not self.fh.closed:
            self.fh.close()
        if os.path.exists(self.tmp):
            os.unlink(self.tmp)


class DynlightApp(mglw.WindowConfig):
    __doc__ = __doc__
    gl_version = (3, 3)
    log_level = logging.WARNING  # moderngl-window's INFO lines would drown the one-line key logs
    title = "dynlight"
    window_size = constants.WINDOW_SIZE
    aspect_ratio = None
    resizable = True
    vsync = True
    options: ViewOptions = ViewOptions()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        from viewer.hud import Hud
        from viewer.render.renderer import Renderer

        o = self.options
        self.renderer = Renderer(self.ctx, o.data)
        self.camera = camera_for_scene(o.data.scene)
        self.state = FrameState(phase=o.phase % 1.0, blur=o.blur, sigmoid=o.sigmoid, implementation=o.implementation)
        self.mode_name = o.mode
        self.paused = o.paused
        self.speed = o.speed
        self.hud = Hud(self.ctx) if o.hud else None
        self.frame_log = FrameLog(o.log_frames) if o.log_frames else None
        self.frame = 0
        self.want_screenshot = False  # taken at the end of the next frame, before the buffer swap
        self.last_wall_ms = 0.0
        self.last_pass_times: tuple[dict, dict] = ({}, {})  # (wall, gpu) ms of the last sampled frame
        self.software = is_software_renderer(self.ctx)
        self._title_at = 0.0
        self.log(f"mode: {self.label()}")

    # --- helpers ---------------------------------------------------------------------------
    def label(self) -> str:
        return self.renderer.mode(self.mode_name).label(self.state)

    def log(self, text: str) -> None:
        print(text, flush=True)
        if self.hud is not None:
            self.hud.say(text)

    def status_lines(self) -> list[str]:
        s, d = self.state, self.renderer.data
        h = float(hour(s.phase))
        lines = [
            f"{self.label()}   (H: help)",
            f"phase {s.phase:.4f}  sample {s.phase * d.samples:6.2f}/{d.samples}  "
            f"{int(h):02d}:{int(h % 1 * 60):02d}  {'paused' if self.paused else f'speed x{self.speed:g}'}",
            f"K = {d.keep} of N = {d.samples} ({d.quantizer})  blur {'on' if s.blur else 'off'}  "
            f"sigmoid {'on' if s.sigmoid else 'off'} (a = {contrast_a(h):+.2f})  impl {s.implementation}",
        ]
        wall, gpu = self.last_pass_times
        passes = "  ".join(f"{p} {wall[p]:.1f}/{gpu.get(p, 0.0):.1f}" for p in PASS_NAMES if p in wall)
        lines.append(f"passes, ms wall/gpu (every {PASS_WALL_EVERY} frames): {passes}")
        lines.append(f"last frame {self.last_wall_ms:.1f} ms wall"
                     + (" (timer queries are meaningless on llvmpipe)" if self.software else ""))
        return lines

    # --- the loop -----------------------------------------------------------------------------
    def on_render(self, time_s: float, frame_time: float):
        start = time.perf_counter()
        if not self.paused:
            self.state.phase = (self.state.phase + frame_time * self.speed / self.options.cycle_s) % 1.0
        fbo = self.wnd.fbo
        aspect = fbo.size[0] / max(fbo.size[1], 1)
        # the per-pass wall clock drains the pipeline around each pass, which costs time of its
        # own (PassTimer): sampled every PASS_WALL_EVERY frames; timer queries on every frame
        sampled = self.frame % PASS_WALL_EVERY == 0
        self.renderer.timer.wall_passes = sampled
        times = self.renderer.frame(self.mode_name, self.state, self.camera.view_proj(aspect), fbo)
        if self.hud is not None:
            with self.renderer.timer.measure("hud"):
                self.hud.render(self.status_lines(), HELP_LINES, fbo)
        self.ctx.finish()
        wall_ms = (time.perf_counter() - start) * 1e3
        if times.wall_ms:
            self.last_pass_times = (dict(times.wall_ms), dict(times.gpu_ms))
        if self.want_screenshot:
            self.want_screenshot = False
            self.log(f"screenshot: {self.screenshot()}")
        if not sampled or self.frame == 0:  # the drains of sampled frames would spike the graph
            self.last_wall_ms = wall_ms
            if self.hud is not None:
                self.hud.history.append(wall_ms)
        if self.frame_log is not None:
            self.frame_log.row(self.frame, self.label(), self.state.phase, times, wall_ms, sampled)
        now = time.monotonic()
        if now - self._title_at > 0.5:
            self._title_at = now
            try:
                self.wnd.title = (f"dynlight - {self.label()} - phase {self.state.phase:.3f} - "
                                  f"{self.last_wall_ms:.1f} ms")
            except Exception:  # noqa: BLE001 - headless windows have no title
                pass
        self.frame += 1
        if self.options.frames and self.frame >= self.options.frames:
            self.wnd.close()

    def on_close(self):
        if self.frame_log is not None:
            self.frame_log.close()
        # the GL objects go with the window's context, but release them while it is current
        # (moderngl-window calls this before destroying it; run() may call it again: both are idempotent)
        if self.hud is not None:
            self.hud.release()
        self.renderer.release()

    # --- input --------------------------------------------------------------------------------
    def on_key_event(self, key, action, modifiers):
        if action != glfw.PRESS:
            return
        number_keys = [glfw.KEY_1 + i for i in range(len(MODE_ORDER))]
        keypad_keys = [glfw.KEY_KP_1 + i for i in range(len(MODE_ORDER))]
        s = self.state
        if key in number_keys or key in keypad_keys:
            index = (number_keys if key in number_keys else keypad_keys).index(key)
            self.mode_name = MODE_ORDER[index]
            self.log(f"mode: {self.label()}")
        elif key == glfw.KEY_SPACE:
            self.paused = not self.paused
            self.log("sun: paused" if self.paused else "sun: running")
        elif key in (glfw.KEY_LEFT, glfw.KEY_RIGHT):
            step = constants.SCRUB_SAMPLES / self.renderer.data.samples
            s.phase = (s.phase + (step if key == glfw.KEY_RIGHT else -step)) % 1.0
            self.log(f"phase: {s.phase:.4f}")
        elif key in (glfw.KEY_EQUAL, glfw.KEY_KP_ADD, glfw.KEY_MINUS, glfw.KEY_KP_SUBTRACT):
            steps = constants.SPEED_STEPS
            i = min(range(len(steps)), key=lambda j: abs(steps[j] - self.speed))
            i = min(i + 1, len(steps) - 1) if key in (glfw.KEY_EQUAL, glfw.KEY_KP_ADD) else max(i - 1, 0)
            self.speed = steps[i]
            self.log(f"speed: x{self.speed:g}")
        elif key == glfw.KEY_B:
            s.blur = not s.blur
            self.log(f"blur: {'on' if s.blur else 'off'}")
        elif key == glfw.KEY_G:
            s.sigmoid = not s.sigmoid
            self.log(f"sigmoid: {'on' if s.sigmoid else 'off'}")
        elif key == glfw.KEY_I:
            s.implementation = "thesis" if s.implementation == "fast" else "fast"
            self.log(f"implementation: gpu-idct/{s.implementation}")
        elif key == glfw.KEY_L:
            s.light_only = not s.light_only
            self.log(f"light only: {'on' if s.light_only else 'off'}")
        elif key == glfw.KEY_C:
            candidates = [m for m in MODE_ORDER[:5] if m != s.compare[0]]
            right = candidates[(candidates.index(s.compare[1]) + 1) % len(candidates)] \
                if s.compare[1] in candidates else candidates[0]
            s.compare = (s.compare[0], right)
            self.log(f"compare: {s.compare[0]} | {s.compare[1]}")
        elif key == glfw.KEY_P:
            self.want_screenshot = True  # the back buffer is undefined after a swap: read it next frame
        elif key == glfw.KEY_H:
            if self.hud is not None:
                self.hud.show_help = not self.hud.show_help
            self.log("help: " + ("on" if self.hud is None or self.hud.show_help else "off"))
            if self.hud is None:
                for line in HELP_LINES:
                    print(line)
        elif key == glfw.KEY_ESCAPE:
            self.log("quit")
            self.wnd.close()
        elif key in (glfw.KEY_W, glfw.KEY_S):
            self.camera.move(self.camera.move_step if key == glfw.KEY_W else -self.camera.move_step, 0.0)
        elif key in (glfw.KEY_A, glfw.KEY_D):
            self.camera.move(0.0, self.camera.move_step if key == glfw.KEY_D else -self.camera.move_step)

    def on_mouse_drag_event(self, x, y, dx, dy):
        self.camera.rotate(dx, dy)

    def on_mouse_scroll_event(self, x_offset, y_offset):
        self.camera.zoom(y_offset)

    def screenshot(self) -> Path:
        from PIL import Image

        from viewer.contact import save_png

        fbo = self.wnd.fbo
        w, h = fbo.size
        image = Image.frombytes("RGB", (w, h), fbo.read(components=3)).transpose(Image.Transpose.FLIP_TOP_BOTTOM)
        path = Path(self.options.screenshot_dir) / f"dynlight-{self.mode_name}-{self.frame:06d}.png"
        save_png(image, path)
        return path


def run(options: ViewOptions, window_args: list[str]) -> None:
    """Open the window (``window_args`` for moderngl-window, e.g. ['--window', 'headless'])."""
    from viewer.errors import UserError

    import warnings

    DynlightApp.options = options
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", glfw.GLFWError)  # reported below in one line
            config = mglw.create_window_config_instance(DynlightApp, args=window_args)
    except UserError:
        raise
    except Exception as exc:  # noqa: BLE001 - no display, no GL 3.3, no EGL: one line, exit 2
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise UserError(f"cannot open an OpenGL {DynlightApp.gl_version[0]}.{DynlightApp.gl_version[1]} core "
                        f"window ({type(exc).__name__}: {first})") from None
    try:
        mglw.run_window_config_instance(config)
    except BaseException:
        if config.frame_log is not None:
            config.frame_log.abort()
        raise
    config.on_close()
