"""The interactive viewer: a moderngl-window WindowConfig.

The hotkeys are one declarative table, ``key_table()`` (key codes, label, help text, action):
it drives ``DynlightApp.on_key_event``, the on-screen help (H) and the README's hotkey table
(``markdown_key_table()``; tests/test_app.py checks that the README holds it exactly). Each key
shows a short on-screen message and logs one line on stdout (``mode: gpu-idct/fast``), so
scripted runs can follow.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import glfw
import moderngl_window as mglw

from viewer import constants
from viewer.errors import UserError, first_line
from viewer.framelog import FrameLog  # noqa: F401 (viewer.app.FrameLog, as before)
from viewer.codec.sigmoid import DEFAULT_CURVE, contrast_a
from viewer.render.camera import camera_for_scene
from viewer.render.gl import PASS_NAMES, is_software_renderer
from viewer.render.modes import MODES, SIGMOID_CURVES, FrameState, compare_candidates, mode_order
from viewer.light import hour

PASS_WALL_EVERY = 8  # frames between frames whose passes are timed with the wall clock


@dataclass(frozen=True)
class Key:
    """One row of the hotkey table."""

    label: str  # how the help and the README name the key(s)
    help: str  # what it does (`code` in backticks for the README; the on-screen help drops them)
    action: str | None  # the DynlightApp method called as method(key_code); None: not a key (the mouse)
    codes: tuple[int, ...] = ()  # GLFW key codes


def _mode_keys() -> Key:
    keyed = [(MODES[m].hotkey, m) for m in mode_order()]
    numbers = [n for n, _ in keyed]
    contiguous = numbers == list(range(numbers[0], numbers[-1] + 1))
    label = f"{numbers[0]} .. {numbers[-1]}" if contiguous and len(numbers) > 2 else " / ".join(map(str, numbers))
    codes = tuple(glfw.KEY_0 + n for n in numbers) + tuple(glfw.KEY_KP_0 + n for n in numbers)
    return Key(label, "mode: " + ", ".join(f"{n} `{m}`" for n, m in keyed), "switch_mode", codes)


def key_table() -> tuple[Key, ...]:
    """Every hotkey, in the order of the help (built from the mode registry, so a new mode has a key)."""
    steps = constants.SPEED_STEPS
    impls = " / ".join(MODES["gpu-idct"].implementations)
    return (
        _mode_keys(),
        Key("Space", "pause / resume the sun", "toggle_pause", (glfw.KEY_SPACE,)),
        Key("Left / Right", "scrub the phase by a quarter of a sample interval (also while paused)", "scrub",
            (glfw.KEY_LEFT, glfw.KEY_RIGHT)),
        Key("+ / -", f"sun speed x2 / /2 ({min(steps):g}x .. {max(steps):g}x; 1x is one cycle in "
                     f"{constants.CYCLE_S:g} s)", "change_speed",
            (glfw.KEY_EQUAL, glfw.KEY_KP_ADD, glfw.KEY_MINUS, glfw.KEY_KP_SUBTRACT)),
        Key("B", "5x5 blur on / off (`cpu-idct`, `gpu-idct`)", "toggle_blur", (glfw.KEY_B,)),
        Key("G", "sigmoid of eq. 4.2 (`cpu-idct`, `gpu-idct`): " + " -> ".join(SIGMOID_CURVES) + ", cycled",
            "cycle_sigmoid", (glfw.KEY_G,)),
        Key("I", f"`gpu-idct` implementation: {impls}", "cycle_implementation", (glfw.KEY_I,)),
        Key("L", "light only (albedo 1) on / off", "toggle_light_only", (glfw.KEY_L,)),
        Key("C", "`split` / `difference`: cycle the right-hand mode", "cycle_compare", (glfw.KEY_C,)),
        Key("P", "screenshot (`dynlight-<mode>-<frame>.png` in the current folder)", "request_screenshot",
            (glfw.KEY_P,)),
        Key("H", "help on / off", "toggle_help", (glfw.KEY_H,)),
        Key("Esc", "quit", "quit", (glfw.KEY_ESCAPE,)),
        Key("W / A / S / D", "move the orbit's centre", "move_camera",
            (glfw.KEY_W, glfw.KEY_A, glfw.KEY_S, glfw.KEY_D)),
        Key("mouse", "drag to orbit, wheel to zoom", None),
    )


def help_lines(keys=None) -> list[str]:
    """The on-screen help: one line per key."""
    return [f"{k.label:<14}{k.help.replace('`', '')}" for k in (keys or key_table())]


def markdown_key_table(keys=None) -> str:
    """The README's hotkey table."""
    rows = ["| key | action |", "|---|---|"]
    rows += [f"| {k.label} | {k.help} |" for k in (keys or key_table())]
    return "\n".join(rows)


@dataclass
class ViewOptions:
    data: object = None  # viewer.pipeline.ViewData
    mode: str = "sunvis"  # viewer.render.modes.DEFAULT_MODE (the command line falls back where it cannot apply)
    phase: float = 0.3
    implementation: str = "fast"
    blur: bool = True
    sigmoid: str = DEFAULT_CURVE  # one of SIGMOID_CURVES
    light_only: bool = False
    paused: bool = False
    speed: float = 1.0
    frames: int = 0  # stop after this many frames (0: run until closed)
    log_frames: Path | None = None
    hud: bool = True
    screenshot_dir: Path = Path(".")
    cycle_s: float = constants.CYCLE_S


def _next(choices, current):
    """The choice after ``current`` in ``choices``, cyclically (the first where ``current`` is none)."""
    choices = list(choices)
    return choices[(choices.index(current) + 1) % len(choices)] if current in choices else choices[0]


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
        self.renderer = self.hud = self.frame_log = None
        try:
            self._start()
        except BaseException as exc:
            self._release_started()  # nothing left behind: no GL objects, no frame-log temp file
            if isinstance(exc, Exception) and not isinstance(exc, UserError):
                first = first_line(exc)
                raise UserError(f"cannot start the viewer in mode {self.options.mode} "
                                f"({type(exc).__name__}: {first})") from None
            raise

    def _start(self):
        from viewer.hud import Hud
        from viewer.render.renderer import Renderer

        o = self.options
        self.renderer = Renderer(self.ctx, o.data)
        self.camera = camera_for_scene(o.data.scene)
        self.state = FrameState(phase=o.phase % 1.0, blur=o.blur, sigmoid=o.sigmoid, implementation=o.implementation,
                                light_only=o.light_only)
        self.mode_name = o.mode
        self.preparing = None  # the thread making the other modes' encodings (after the first frame)
        self.paused = o.paused
        self.speed = o.speed
        self.keys = key_table()
        self.help_lines = help_lines(self.keys)
        self.hud = Hud(self.ctx) if o.hud else None
        self.frame = 0
        self.want_screenshot = False  # taken at the end of the next frame, before the buffer swap
        self.last_wall_ms = 0.0
        self.last_pass_times: tuple[dict, dict] = ({}, {})  # (wall, gpu) ms of the last sampled frame
        self.software = is_software_renderer(self.ctx)
        self._title_at = 0.0
        self.log(f"mode: {self.label()}")  # prepares the first mode
        self.frame_log = FrameLog(o.log_frames) if o.log_frames else None  # last: nothing can fail after it

    def _release_started(self):
        """Free what a failed ``_start`` made, and the window no caller will get back."""
        if self.frame_log is not None:
            self.frame_log.abort()
        for release in (getattr(self.hud, "release", None), getattr(self.renderer, "release", None),
                        self.wnd.destroy):
            if release is not None:
                try:
                    release()
                except Exception:  # noqa: BLE001 - the first error is the one to report
                    pass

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
            f"sigmoid {s.sigmoid}"
            + (f" (a = {float(contrast_a(h, s.sigmoid)):+.2f})" if s.sigmoid != "off" else "")
            + f"  impl {s.implementation}"
            + ("  light only" if s.light_only else ""),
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
                self.hud.render(self.status_lines(), self.help_lines, fbo)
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
            self.frame_log.row(self.frame, self.label(), self.state.phase, times, wall_ms, sampled, self.state.sigmoid)
        now = time.monotonic()
        if now - self._title_at > 0.5:
            self._title_at = now
            try:
                self.wnd.title = (f"dynlight - {self.label()} - phase {self.state.phase:.3f} - "
                                  f"{self.last_wall_ms:.1f} ms")
            except Exception:  # noqa: BLE001 - headless windows have no title
                pass
        if self.frame == 0:  # the first frame is up: the other modes' encodings, in the background
            from viewer.render.modes import encodings_of, mode_order

            others = [m for m in mode_order() if m != self.mode_name.split("/", 1)[0]]
            self.preparing = self.renderer.data.prepare(encodings_of(others, self.renderer.data), log=print)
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

    # --- input: key_table() names one of the methods below for each key ----------------------
    def on_key_event(self, key, action, modifiers):
        if action != glfw.PRESS:
            return
        for entry in self.keys:
            if key in entry.codes:
                getattr(self, entry.action)(key)
                return

    def switch_mode(self, key):
        number = key - (glfw.KEY_KP_0 if glfw.KEY_KP_0 <= key <= glfw.KEY_KP_9 else glfw.KEY_0)
        self.mode_name = next(m for m in mode_order() if MODES[m].hotkey == number)
        self.log(f"mode: {self.label()}")

    def toggle_pause(self, key):
        self.paused = not self.paused
        self.log("sun: paused" if self.paused else "sun: running")

    def scrub(self, key):
        s = self.state
        step = constants.SCRUB_SAMPLES / self.renderer.data.samples
        s.phase = (s.phase + (step if key == glfw.KEY_RIGHT else -step)) % 1.0
        self.log(f"phase: {s.phase:.4f}")

    def change_speed(self, key):
        steps = constants.SPEED_STEPS
        i = min(range(len(steps)), key=lambda j: abs(steps[j] - self.speed))
        i = min(i + 1, len(steps) - 1) if key in (glfw.KEY_EQUAL, glfw.KEY_KP_ADD) else max(i - 1, 0)
        self.speed = steps[i]
        self.log(f"speed: x{self.speed:g}")

    def toggle_blur(self, key):
        self.state.blur = not self.state.blur
        self.log(f"blur: {'on' if self.state.blur else 'off'}")

    def cycle_sigmoid(self, key):
        s = self.state
        s.sigmoid = _next(SIGMOID_CURVES, s.sigmoid)
        self.log(f"sigmoid: {s.sigmoid}")

    def cycle_implementation(self, key):
        s = self.state
        s.implementation = _next(MODES["gpu-idct"].implementations, s.implementation)
        self.log(f"implementation: gpu-idct/{s.implementation}")

    def toggle_light_only(self, key):
        self.state.light_only = not self.state.light_only
        self.log(f"light only: {'on' if self.state.light_only else 'off'}")

    def cycle_compare(self, key):
        s = self.state
        s.compare = (s.compare[0], _next([m for m in compare_candidates() if m != s.compare[0]], s.compare[1]))
        self.log(f"compare: {s.compare[0]} | {s.compare[1]}")

    def request_screenshot(self, key):
        self.want_screenshot = True  # the back buffer is undefined after a swap: read it next frame

    def toggle_help(self, key):
        if self.hud is not None:
            self.hud.show_help = not self.hud.show_help
        self.log("help: " + ("on" if self.hud is None or self.hud.show_help else "off"))
        if self.hud is None:
            for line in self.help_lines:
                print(line)

    def quit(self, key):
        self.log("quit")
        self.wnd.close()

    def move_camera(self, key):
        step = self.camera.move_step
        if key in (glfw.KEY_W, glfw.KEY_S):
            self.camera.move(step if key == glfw.KEY_W else -step, 0.0)
        else:
            self.camera.move(0.0, step if key == glfw.KEY_D else -step)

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
    import warnings

    DynlightApp.options = options
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", glfw.GLFWError)  # reported below in one line
            config = mglw.create_window_config_instance(DynlightApp, args=window_args)
    except UserError:
        raise
    except Exception as exc:  # noqa: BLE001 - no display, no GL 3.3, no EGL: one line, exit 2
        first = first_line(exc)
        raise UserError(f"cannot open an OpenGL {DynlightApp.gl_version[0]}.{DynlightApp.gl_version[1]} core "
                        f"window ({type(exc).__name__}: {first})") from None
    try:
        mglw.run_window_config_instance(config)
    except BaseException:
        if config.frame_log is not None:
            config.frame_log.abort()
        raise
    config.on_close()
