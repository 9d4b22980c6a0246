"""Mode `gpu-idct`: the light rebuilt on the GPU from the K coefficient layers (thesis 4.6).

Two implementations, selectable at run time (key I):

* ``thesis``: per fragment, K cosines and K texture fetches, K x 25 with the runtime 5x5 blur,
  as the thesis did (its slips fixed). On llvmpipe at 1920x1080 this takes seconds a frame.
* ``fast``: the K weights are computed once per frame on the CPU (viewer.codec.weights, folded
  with each layer's dequantization into one vec3 per layer); a full-screen pass expands the
  layers into a lightmap-sized texture (K fetches per texel, once per phase change, independent
  of the screen size and the polygon count); the blur is pre-applied to the layers
  (prefilter blur5); the scene pass then reads one texture, like `cpu-idct`.
"""

from __future__ import annotations

import numpy as np

from viewer import constants
from viewer.codec.dct import weights
from viewer.render.camera import gl_bytes
from viewer.render.gl import release_framebuffer, load_program, set_uniform
from viewer.render.modes.base import RenderMode, register

IMPLEMENTATIONS = ("fast", "thesis")


@register
class GpuIdctMode(RenderMode):
    name = "gpu-idct"

    def label(self, state):
        return f"{self.name}/{state.implementation}"

    def prepare(self):
        data = self.r.data
        k, n = data.keep, data.samples
        w, h = data.lightmap_size
        self.expanded = self.ctx.texture((w, h), 4, dtype="f2")
        self.expanded.filter = (self.ctx.LINEAR, self.ctx.LINEAR)
        self.expanded.repeat_x = self.expanded.repeat_y = False
        self.expand_fbo = self.ctx.framebuffer(color_attachments=[self.expanded])
        self.expand_prog = load_program(self.ctx, "idct_expand", {"NUM_COEFFS": k})
        self.scene_prog = load_program(self.ctx, "lightmap")
        self.thesis_progs = {blur: load_program(self.ctx, "idct_thesis", {
            "NUM_COEFFS": k, "NUM_SAMPLES": n, "BLUR5": int(blur), "BLUR_RADIUS": constants.BLUR_RADIUS})
            for blur in (False, True)}
        self.empty_vao = self.ctx.vertex_array(self.expand_prog, [])
        self._expanded_for = None

    def update(self, state):
        if state.implementation != "thesis":
            self._expand(state)

    def _expand(self, state):
        key = (state.phase, state.blur)
        if key == self._expanded_for:
            return
        data = self.r.data
        prefilter = "blur5" if state.blur else "none"
        tex, scale, offset = self.r.coeff_texture(prefilter)
        wts = weights(state.phase * data.samples, data.samples, data.keep)[:, None]  # (K, 1)
        weight = (wts * scale).astype("f4")  # (K, 3)
        bias = (wts * offset).sum(axis=0) + data.coeff_meta["center"]
        with self.r.timer.measure("expand"):
            previous = self.ctx.fbo
            self.expand_fbo.use()
            self.ctx.disable(self.ctx.DEPTH_TEST | self.ctx.CULL_FACE)
            tex.use(0)
            p = self.expand_prog
            set_uniform(p, "u_coeffs", 0)
            p["u_weight"].write(weight.tobytes())
            set_uniform(p, "u_bias", tuple(float(b) for b in bias))
            self.empty_vao.render(vertices=3)
            previous.use()
            self.ctx.enable(self.ctx.DEPTH_TEST | self.ctx.CULL_FACE)
        self._expanded_for = key

    def render(self, view_proj, state):
        if state.implementation == "thesis":
            data = self.r.data
            tex, scale, offset = self.r.coeff_texture("none")  # the thesis blurs at run time
            p = self.thesis_progs[state.blur]
            tex.use(0)
            set_uniform(p, "u_coeffs", 0)
            set_uniform(p, "u_index", float(state.phase * data.samples))
            p["u_scale"].write(scale.astype("f4").tobytes())
            p["u_offset"].write(offset.astype("f4").tobytes())
            set_uniform(p, "u_center", float(data.coeff_meta["center"]))
        else:
            p = self.scene_prog
            self.expanded.use(0)
            set_uniform(p, "u_lightmap", 0)
        p["u_view_proj"].write(gl_bytes(view_proj))
        self.r.set_sigmoid(p, state)
        self.r.set_shading(p, state)
        self.r.mesh.render(p)

    def release(self):
        self.empty_vao.release()
        release_framebuffer(self.expand_fbo)
        self.expanded.release()
