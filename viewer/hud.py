"""The on-screen HUD: mode, phase and hour, K, toggles, pass timings, a live frame-time graph,
the last key's message and (H) the hotkey help, drawn with Pillow into a texture and blended
over the frame. It needs nothing beyond the viewer's own dependencies, works in headless runs
(so screenshots show it), and the window title carries a one-line summary as well.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from viewer.render.gl import gl_pass, load_program, set_uniform

GRAPH_FRAMES = 240  # frames of history in the frame-time graph
MESSAGE_S = 2.5  # seconds a key's message stays on screen
WIDTH_PX = 460


class Hud:
    def __init__(self, ctx):
        self.ctx = ctx
        self.prog = load_program(ctx, "hud")  # the HUD's own: released with it (release())
        self.vao = ctx.vertex_array(self.prog, [])
        self.texture = None
        self.history = deque(maxlen=GRAPH_FRAMES)
        self.message = ""
        self.message_at = -1e9
        self.show_help = False

    def say(self, text: str) -> None:
        self.message = text
        self.message_at = time.monotonic()

    def draw_image(self, lines: list[str], help_lines: list[str]):
        """The HUD as an RGBA PIL image (top row first)."""
        from PIL import Image, ImageDraw

        text = list(lines)
        if time.monotonic() - self.message_at < MESSAGE_S and self.message:
            text += ["", f"> {self.message}"]
        if self.show_help:
            text += [""] + help_lines
        line_h, graph_h = 14, 70
        height = 10 + line_h * len(text) + graph_h + 16
        image = Image.new("RGBA", (WIDTH_PX, height), (12, 14, 18, 170))
        draw = ImageDraw.Draw(image)
        for i, line in enumerate(text):
            draw.text((8, 6 + i * line_h), line, fill=(235, 235, 235, 255))
        top = 10 + line_h * len(text) + 4
        if self.history:
            values = np.asarray(self.history)
            peak = max(float(values.max()), 1e-3)
            scale = graph_h / peak
            xs = np.linspace(8, WIDTH_PX - 8, GRAPH_FRAMES)[-len(values):]
            points = [(float(x), float(top + graph_h - v * scale)) for x, v in zip(xs, values)]
            draw.rectangle((8, top, WIDTH_PX - 8, top + graph_h), outline=(90, 90, 90, 255))
            if len(points) > 1:
                draw.line(points, fill=(120, 220, 120, 255), width=1)
            draw.text((12, top + 2), f"frame (wall clock): max {peak:.1f} ms, last {values[-1]:.1f} ms",
                      fill=(180, 220, 180, 255))
        return image

    def render(self, lines: list[str], help_lines: list[str], fbo) -> None:
        image = self.draw_image(lines, help_lines)
        w, h = image.size
        if self.texture is None or self.texture.size != (w, h):
            if self.texture is not None:
                self.texture.release()
            self.texture = self.ctx.texture((w, h), 4)
        self.texture.write(image.tobytes())
        fw, fh = fbo.size
        x0, y1 = -1.0 + 2.0 * 8 / fw, 1.0 - 2.0 * 8 / fh
        x1, y0 = x0 + 2.0 * w / fw, y1 - 2.0 * h / fh
        ctx = self.ctx
        with gl_pass(ctx, fbo, flags=ctx.BLEND):  # blended over the frame, no depth test
            ctx.blend_func = ctx.SRC_ALPHA, ctx.ONE_MINUS_SRC_ALPHA
            self.texture.use(0)
            set_uniform(self.prog, "u_image", 0)
            set_uniform(self.prog, "u_rect", (x0, y0, x1, y1))
            self.vao.render(mode=ctx.TRIANGLE_STRIP, vertices=4)

    def release(self) -> None:
        """Release the HUD's texture, vertex array and program. Safe to call twice."""
        if self.texture is not None:
            self.texture.release()
            self.texture = None
        if self.vao is not None:
            self.vao.release()
            self.vao = None
        if self.prog is not None:
            self.prog.release()
            self.prog = None
