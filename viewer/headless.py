"""Headless rendering (EGL): screenshots, the all-modes contact sheet and a frame-time table.

Used by `dynlight shot`, by the main job where no display exists, and by tests.
"""

from __future__ import annotations

import statistics
from pathlib import Path

import numpy as np

from viewer.errors import UserError, first_line
from viewer.render.camera import OrbitCamera, camera_for_scene
from viewer.render.gl import release_framebuffer
from viewer.render.modes import MODES, FrameState, contact_modes, shot_modes

# SHOT_MODES (the names a user may give: the SPEC's mode names, plus each mode's implementations
# spelled out) and CONTACT_MODES (the contact sheet's rows) are derived from the mode registry on
# each access (viewer/render/modes/__init__.py); see __getattr__ at the end of this module.


def parse_mode(name: str) -> tuple[str, str | None]:
    """'gpu-idct/thesis' -> ('gpu-idct', 'thesis'); 'lerp' -> ('lerp', None)."""
    base, _, impl = name.partition("/")
    if base not in MODES or (impl and impl not in MODES[base].implementations) or name.endswith("/"):
        raise UserError(f"unknown mode {name!r}: use one of {', '.join(shot_modes())}")
    return base, impl or None


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UserError(f"--size must look like 1920x1080, got {text!r}") from None
    if not (1 <= w <= 16384 and 1 <= h <= 16384):
        raise UserError(f"--size must be between 1x1 and 16384x16384, got {text}")
    return w, h


def create_context():
    """A headless OpenGL 3.3+ context through EGL, or a one-line UserError naming what is missing."""
    import moderngl

    try:
        return moderngl.create_standalone_context(require=330, backend="egl")
    except Exception as exc:  # noqa: BLE001 - any driver failure is reported in one line
        first = first_line(exc)
        raise UserError(f"cannot create a headless OpenGL 3.3 context through EGL ({first}); "
                        "install Mesa's EGL and GL drivers (libegl1, libgl1-mesa-dri)") from None


class Offscreen:
    """A colour + depth framebuffer of a given size."""

    def __init__(self, ctx, size):
        self.colour = ctx.texture(size, 4)
        self.depth = ctx.depth_renderbuffer(size)
        self.fbo = ctx.framebuffer([self.colour], self.depth)
        self.size = size

    def image(self) -> np.ndarray:
        """(H, W, 3) uint8, top row first."""
        w, h = self.size
        return np.frombuffer(self.fbo.read(components=3, alignment=1), np.uint8).reshape(h, w, 3)[::-1].copy()

    def release(self):
        release_framebuffer(self.fbo)
        self.depth.release()
        self.colour.release()


def render_image(renderer, mode: str, state: FrameState, size, camera: OrbitCamera | None = None,
                 target: Offscreen | None = None):
    """Render one frame; returns ((H, W, 3) uint8, PassTimes)."""
    base, impl = parse_mode(mode)
    if impl:
        state.implementation = impl
    own = target is None
    target = target or Offscreen(renderer.ctx, size)
    camera = camera or camera_for_scene(renderer.data.scene)
    times = renderer.frame(base, state, camera.view_proj(size[0] / size[1]), target.fbo)
    image = target.image()
    if own:
        target.release()
    return image, times


CONTACT_PHASES = (0.15, 0.35, 0.65, 0.85)


def tile_label(renderer, mode: str, state: FrameState) -> str:
    """'lerp   phase 0.35 (10:12)': the label of a contact sheet's or a strip's tile."""
    from viewer.light import hour

    h = float(hour(state.phase))
    name = renderer.mode(parse_mode(mode)[0]).label(state)
    return f"{name}   phase {state.phase:.2f} ({int(h):02d}:{int(h % 1 * 60):02d})"


def contact_sheet(renderer, tile=(480, 270), modes=None, phases=CONTACT_PHASES, progress=True,
                  state: FrameState | None = None):
    """A labelled PIL image: one row per mode (default: contact_modes()), one column per phase.
    ``state``: the toggles of every tile (blur, sigmoid, light only, ...; its phase is replaced)."""
    from dataclasses import replace

    from PIL import Image, ImageDraw

    from viewer.progress import progress_bar

    modes = contact_modes() if modes is None else tuple(modes)
    template = state or FrameState()
    label_h = 18
    sheet = Image.new("RGB", (tile[0] * len(phases), (tile[1] + label_h) * len(modes)), (20, 20, 20))
    draw = ImageDraw.Draw(sheet)
    target = Offscreen(renderer.ctx, tile)
    with progress_bar(len(modes) * len(phases), "contact sheet", progress, unit="tile") as bar:
        for row, mode in enumerate(modes):
            for col, phase in enumerate(phases):
                state = replace(template, phase=phase)
                image, _ = render_image(renderer, mode, state, tile, target=target)
                x, y = col * tile[0], row * (tile[1] + label_h)
                sheet.paste(Image.fromarray(image), (x, y + label_h))
                draw.text((x + 4, y + 3), tile_label(renderer, mode, state), fill=(235, 235, 235))
                bar.update(1)
    target.release()
    return sheet


def phase_strip(renderer, mode: str, state: FrameState, phases, size, camera, label_h: int = 18):
    """One frame per phase side by side, each labelled with the mode, the phase and its hour (PIL image)."""
    from dataclasses import replace

    from PIL import Image, ImageDraw

    strip = Image.new("RGB", (size[0] * len(phases), size[1] + label_h), (20, 20, 20))
    draw = ImageDraw.Draw(strip)
    target = Offscreen(renderer.ctx, size)
    for i, phase in enumerate(phases):
        s = replace(state, phase=phase)
        image, _ = render_image(renderer, mode, s, size, camera=camera, target=target)
        strip.paste(Image.fromarray(image), (i * size[0], label_h))
        draw.text((i * size[0] + 4, 3), tile_label(renderer, mode, s), fill=(235, 235, 235))
    target.release()
    return strip


def frame_table(renderer, modes=None, size=(960, 540), frames=None, fps=60.0, cycle_s=64.0,
                state: FrameState | None = None, speed: float = 1.0, on_frame=None):
    """Median per-frame wall and GPU ms of each mode (default: contact_modes()), the sun moving
    at ``speed`` x the default speed from ``state.phase`` (default 0.3) with ``state``'s toggles.

    ``frames`` timed frames per mode after one warm-up frame (default: 8, 2 for the thesis's
    slow shader). ``on_frame(label, state, times, wall_ms)`` is called after each timed frame
    (the frame log). Returns rows (mode, wall_ms_median, gpu_ms_median, frames).
    """
    import time
    from dataclasses import replace

    modes = contact_modes() if modes is None else tuple(modes)
    template = state or FrameState(phase=0.3)
    target = Offscreen(renderer.ctx, size)
    rows = []
    for mode in modes:
        count = frames or (2 if mode.endswith("thesis") else 8)  # the thesis's shader is slow by design
        base, impl = parse_mode(mode)
        state = replace(template, implementation=impl or template.implementation)
        view_proj = camera_for_scene(renderer.data.scene).view_proj(size[0] / size[1])
        renderer.frame(base, state, view_proj, target.fbo)  # warm-up: uploads, compiles
        walls, gpus = [], []
        with renderer.timer.pass_wall_clock(False):  # frames timed whole, no drains between passes
            for _ in range(count):
                state.phase = (state.phase + speed / fps / cycle_s) % 1.0
                start = time.perf_counter()
                times = renderer.frame(base, state, view_proj, target.fbo)
                renderer.ctx.finish()
                walls.append((time.perf_counter() - start) * 1e3)
                gpus.append(sum(times.gpu_ms.values()))
                if on_frame is not None:
                    on_frame(renderer.mode(base).label(state), state, times, walls[-1])
        rows.append((mode, statistics.median(walls), statistics.median(gpus), count))
    target.release()
    return rows


def format_frame_table(rows, renderer_name: str, size) -> str:
    lines = [f"frame time at {size[0]}x{size[1]} on {renderer_name} (median; wall clock around ctx.finish(), "
             "GPU timer queries)", f"{'mode':<18} {'wall ms':>9} {'gpu ms':>9} {'frames':>7}"]
    for mode, wall, gpu, count in rows:
        lines.append(f"{mode:<18} {wall:>9.1f} {gpu:>9.1f} {count:>7}")
    return "\n".join(lines)


def save_image(image: np.ndarray, path: Path) -> None:
    from PIL import Image

    from viewer.contact import save_png

    save_png(Image.fromarray(image), path)


def __getattr__(name):
    # derived from the mode registry on each access, so a mode registered later is in them
    if name == "SHOT_MODES":
        return shot_modes()
    if name == "CONTACT_MODES":
        return contact_modes()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
