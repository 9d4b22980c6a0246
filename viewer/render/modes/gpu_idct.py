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

import numpy as np

from viewer import constants
from viewer.codec.dct import weights
from viewer.render.gl import LAYER_TABLE_ROW, gl_pass, layer_table, release_framebuffer, set_uniform
from viewer.render.modes.base import register
from viewer.render.modes.cpu_idct import KeyframedMode

IMPLEMENTATIONS = ("fast", "thesis")


def sample_index(phase: float, n: int) -> float:
    """The thesis shader's fractional sample index of ``phase`` in [0, 1): phase * n, as the
    float32 the uniform holds, kept below n (1 - 1e-9 times 4096 rounds to 4096.0 in float32,
    which would be the mirrored end of the signal instead of its approach)."""
    return float(min(np.float32(phase * n), np.nextafter(np.float32(n), np.float32(0))))


@register
class GpuIdctMode(KeyframedMode):
    name = "gpu-idct"

    def label(self, state):
        return f"{self.name}/{state.implementation}"

    def prepare(self):
        super().prepare()
        data = self.r.data
        k, n = data.keep, data.samples
        self.fbos = [self.ctx.framebuffer(color_attachments=[tex]) for tex in self.slots]
        self.expand_prog = self.r.program("idct_expand", {"NUM_COEFFS": k, "LAYER_TABLE_ROW": LAYER_TABLE_ROW})
        self.thesis_progs = {blur: self.r.scene_program("idct_thesis", {
            "NUM_COEFFS": k, "NUM_SAMPLES": n, "BLUR5": int(blur), "BLUR_RADIUS": constants.BLUR_RADIUS,
            "LAYER_TABLE_ROW": LAYER_TABLE_ROW}) for blur in (False, True)}
        self.empty_vao = self.ctx.vertex_array(self.expand_prog, [])
        self.weight_table = layer_table(self.ctx, np.zeros((k, 3), np.float32))  # rewritten per rebuild
        self._dequant_tables = {}  # prefilter -> (scale table, offset table) of the thesis path

    def update(self, state):
        if state.implementation != "thesis":
            self.keyframed_update(state, "expand")

    def rebuild_rows(self, slot, phase, row0, row1, state):
        data = self.r.data
        tex, scale, offset = self.r.coeff_texture("blur5" if state.blur else "none")
        wts = weights(phase * data.samples, data.samples, data.keep)[:, None]  # (K, 1)
        weight = (wts * scale).astype("f4")  # (K, 3): weight and dequantization scale folded
        bias = (wts * offset).sum(axis=0) + data.coeff_meta["center"]
        layer_table(self.ctx, weight, tex=self.weight_table)
        fbo = self.fbos[slot]
        with gl_pass(self.ctx, fbo, flags=0):  # a full-screen pass: no depth test, no culling
            fbo.scissor = (0, row0, self.size[0], row1 - row0)
            try:
                tex.use(0)
                self.weight_table.use(1)
                p = self.expand_prog
                set_uniform(p, "u_coeffs", 0)
                set_uniform(p, "u_weight", 1)
                set_uniform(p, "u_bias", tuple(float(b) for b in bias))
                self.empty_vao.render(vertices=3)
            finally:
                fbo.scissor = None

    def dequant_tables(self, prefilter):
        """(scale, offset) layer tables of the thesis path's dequantization, made on first use."""
        if prefilter not in self._dequant_tables:
            _, scale, offset = self.r.coeff_texture(prefilter)
            self._dequant_tables[prefilter] = (layer_table(self.ctx, scale), layer_table(self.ctx, offset))
        return self._dequant_tables[prefilter]

    def render(self, view_proj, state):
        if state.implementation != "thesis":
            super().render(view_proj, state)
            return
        data = self.r.data
        tex, _, _ = self.r.coeff_texture("none")  # the thesis blurs at run time
        scale, offset = self.dequant_tables("none")
        p = self.thesis_progs[state.blur]
        tex.use(0)
        scale.use(1)
        offset.use(2)
        set_uniform(p, "u_coeffs", 0)
        set_uniform(p, "u_scale", 1)
        set_uniform(p, "u_offset", 2)
        set_uniform(p, "u_index", sample_index(state.phase, data.samples))
        set_uniform(p, "u_center", float(data.coeff_meta["center"]))
        self.r.draw_scene(p, view_proj, state, sigmoid=True)

    def release(self):
        self.empty_vao.release()
        self.weight_table.release()
        for tables in self._dequant_tables.values():
            for tex in tables:
                tex.release()
        self._dequant_tables.clear()
        for fbo in self.fbos:
            release_framebuffer(fbo)
        super().release()
