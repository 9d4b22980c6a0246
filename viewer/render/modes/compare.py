"""Modes `split` and `difference`: two modes at once, so a user sees what each costs in quality.

`split` shows ``state.compare[0]`` left of the line and ``state.compare[1]`` right of it;
`difference` shows |a - b| amplified DIFF_GAIN times (black = identical).
"""

from __future__ import annotations

from viewer import constants
from viewer.render.gl import gl_pass, release_framebuffer, set_uniform
from viewer.render.modes.base import RenderMode, register


@register
class SplitMode(RenderMode):
    name = "split"
    hotkey = 6
    composite = True
    benchmarked = False
    contact_sheet = False  # the difference row shows the same two modes
    difference = False

    def labels(self, state):
        return tuple(self.r.mode(m).label(state) for m in state.compare)

    def label(self, state):
        a, b = self.labels(state)
        return f"{self.name}: {a} | {b}"

    def prepare(self):
        self.prog = self.r.program("compose")
        self.vao = self.ctx.vertex_array(self.prog, [])
        self._targets = {}

    def _target(self, index, size):
        """The off-screen target of side ``index``, made again when the window's size changed."""
        old = self._targets.get(index)
        if old is not None and old[0].size != tuple(size):
            self._release_target(old)
            old = None
        if old is None:
            colour = self.ctx.texture(size, 4)
            depth = self.ctx.depth_renderbuffer(size)
            self._targets[index] = (colour, depth, self.ctx.framebuffer([colour], depth))
        return self._targets[index]

    @staticmethod
    def _release_target(target):
        colour, depth, fbo = target
        release_framebuffer(fbo)
        depth.release()
        colour.release()

    def update(self, state):
        for m in state.compare:
            self.r.mode(m).update(state)

    def render(self, view_proj, state):
        final = self.ctx.fbo
        size = final.size
        textures = []
        for index, m in enumerate(state.compare):
            colour, _, fbo = self._target(index, size)
            with gl_pass(self.ctx, fbo):  # the frame's state, into this side's target
                fbo.clear(*constants.BACKGROUND_RGB, 1.0, depth=1.0)
                self.r.mode(m).render(view_proj, state)
            textures.append(colour)
        # the composition (timed with the rest of the scene pass): a full-screen triangle
        with gl_pass(self.ctx, final, flags=0):
            textures[0].use(0)
            textures[1].use(1)
            set_uniform(self.prog, "u_left", 0)
            set_uniform(self.prog, "u_right", 1)
            set_uniform(self.prog, "u_difference", self.difference)
            set_uniform(self.prog, "u_split", 0.5)
            set_uniform(self.prog, "u_gain", constants.DIFF_GAIN)
            set_uniform(self.prog, "u_line_px", 1.0)
            self.vao.render(vertices=3)

    def release(self):
        for target in self._targets.values():
            self._release_target(target)
        self.vao.release()


@register
class DifferenceMode(SplitMode):
    name = "difference"
    hotkey = 7
    contact_sheet = True
    difference = True

    def label(self, state):
        a, b = self.labels(state)
        return f"{self.name}: |{a} - {b}| x {constants.DIFF_GAIN:g}"
