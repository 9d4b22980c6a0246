"""Mode `gpu-idct`: the light rebuilt on the GPU from the K coefficient layers (thesis 4.6).

Two implementations, selectable at run time (key I):

* ``thesis``: per fragment, K cosines and K texture fetches, K x 25 with the runtime 5x5 blur,
  as the thesis did (its slips fixed). On llvmpipe at 1920x1080 this takes seconds a frame.
* ``fast``: the K weights of a keyframe phase are computed once on the CPU (viewer.codec.weights,
  folded with each layer's dequantization into one vec3 per layer); a full-screen pass expands
  the layers into a lightmap-sized keyframe texture, a band of rows per frame (K fetches per
  texel, independent of the screen size and the polygon count, viewer/render/keyframes.py);
  the blur is pre-applied to the layers (prefilter blur5); the scene pass mixes the two
  keyframes around the phase, like `cpu-idct`, with the same RGBA8 keyframes
  (viewer/render/keyframes.py); the sigmoid stays per fragment.
"""

from __future__ import annotations

from viewer import constants
from viewer.codec.dct import weights
from viewer.render.gl import release_framebuffer, load_program, set_uniform
from viewer.render.modes.base import register
from viewer.render.modes.cpu_idct import KeyframedMode

IMPLEMENTATIONS = ("fast", "thesis")


@register
class GpuIdctMode(KeyframedMode):
    name = "gpu-idct"
    hotkey = 4
    implementations = IMPLEMENTATIONS

    def label(self, state):
        return f"{self.name}/{state.implementation}"

    def prepare(self):
        super().prepare()
        data = self.r.data
        k, n = data.keep, data.samples
        self.fbos = [self.ctx.framebuffer(color_attachments=[tex]) for tex in self.slots]
        self.expand_prog = load_program(self.ctx, "idct_expand", {"NUM_COEFFS": k})
        self.thesis_progs = {blur: self.r.scene_program("idct_thesis", {
            "NUM_COEFFS": k, "NUM_SAMPLES": n, "BLUR5": int(blur), "BLUR_RADIUS": constants.BLUR_RADIUS})
            for blur in (False, True)}
        self.empty_vao = self.ctx.vertex_array(self.expand_prog, [])

    def update(self, state):
        if state.implementation != "thesis":
            self.keyframed_update(state, "expand")

    def rebuild_rows(self, slot, phase, row0, row1, state):
        data = self.r.data
        tex, scale, offset = self.r.coeff_texture("blur5" if state.blur else "none")
        wts = weights(phase * data.samples, data.samples, data.keep)[:, None]  # (K, 1)
        weight = (wts * scale).astype("f4")  # (K, 3): weight and dequantization scale folded
        bias = (wts * offset).sum(axis=0) + data.coeff_meta["center"]
        previous = self.ctx.fbo
        fbo = self.fbos[slot]
        fbo.use()
        fbo.scissor = (0, row0, self.size[0], row1 - row0)
        self.ctx.disable(self.ctx.DEPTH_TEST | self.ctx.CULL_FACE)
        tex.use(0)
        p = self.expand_prog
        set_uniform(p, "u_coeffs", 0)
        p["u_weight"].write(weight.tobytes())
        set_uniform(p, "u_bias", tuple(float(b) for b in bias))
        self.empty_vao.render(vertices=3)
        fbo.scissor = None
        previous.use()
        self.ctx.enable(self.ctx.DEPTH_TEST | self.ctx.CULL_FACE)

    def render(self, view_proj, state):
        if state.implementation != "thesis":
            super().render(view_proj, state)
            return
        data = self.r.data
        tex, scale, offset = self.r.coeff_texture("none")  # the thesis blurs at run time
        p = self.thesis_progs[state.blur]
        tex.use(0)
        set_uniform(p, "u_coeffs", 0)
        set_uniform(p, "u_index", float(state.phase * data.samples))
        p["u_scale"].write(scale.astype("f4").tobytes())
        p["u_offset"].write(offset.astype("f4").tobytes())
        set_uniform(p, "u_center", float(data.coeff_meta["center"]))
        self.r.draw_scene(p, view_proj, state, sigmoid=True)

    def release(self):
        self.empty_vao.release()
        for fbo in self.fbos:
            release_framebuffer(fbo)
        super().release()
