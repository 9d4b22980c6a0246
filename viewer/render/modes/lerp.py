"""Mode `lerp`: the two baked samples around the phase, mixed linearly (thesis 4.3, eq. 4.1); the rules
are the `lerp` and `nearest` codecs' (viewer/codec/codecs/)."""

from __future__ import annotations

from viewer.codec.codecs.lerp import sample_pair
from viewer.codec.codecs.nearest import nearest_sample
from viewer.render.gl import set_uniform
from viewer.render.modes.base import RenderMode, register


@register
class LerpMode(RenderMode):
    name = "lerp"
    hotkey = 2
    nearest = False

    def prepare(self):
        self.prog = self.r.scene_program("lerp")

    def render(self, view_proj, state):
        n = self.r.data.samples
        i0, i1, t = sample_pair(state.phase, n)
        if self.nearest:
            i0 = i1 = nearest_sample(state.phase, n)
            t = 0.0
        # the renderer's, held while this mode is drawn (released when it and nearest are left)
        self.r.samples_texture(self.name).use(0)
        p = self.prog
        set_uniform(p, "u_samples", 0)
        set_uniform(p, "u_layer0", i0)
        set_uniform(p, "u_layer1", i1)
        set_uniform(p, "u_mix", t)
        self.r.draw_scene(p, view_proj, state)


@register
class NearestMode(LerpMode):
    """Mode `nearest`: the baked sample nearest to the phase, no interpolation."""

    name = "nearest"
    hotkey = 1
    nearest = True
