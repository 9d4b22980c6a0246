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
from viewer.render.gl import layer_block, release_framebuffer, rows_pass, set_uniform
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
    hotkey = 4

    @classmethod
    def encodings(cls, data) -> tuple:
        return tuple(("dct", {**data.dct_options, "prefilter": p}) for p in ("none", "blur5"))
    implementations = IMPLEMENTATIONS

    def label(self, state):
        return f"{self.name}/{state.implementation}"

    def prepare(self):
        super().prepare()
        data = self.r.data
        k, n = data.keep, data.samples
        self.fbos = [self.ctx.framebuffer(color_attachments=[tex]) for tex in self.slots]
        self.expand_prog = self.r.program("idct_expand", {"NUM_COEFFS": k})
        self.thesis_progs = {blur: self.r.scene_program("idct_thesis", {
            "NUM_COEFFS": k, "NUM_SAMPLES": n, "BLUR5": int(blur), "BLUR_RADIUS": constants.BLUR_RADIUS})
            for blur in (False, True)}
        # uniform block bindings: 0 the expansion's weights, 1 and 2 the thesis's dequantization
        set_uniform(self.expand_prog, "Weights", 0)
        for p in self.thesis_progs.values():
            set_uniform(p, "Scale", 1)
            set_uniform(p, "Offset", 2)
        self.empty_vao = self.ctx.vertex_array(self.expand_prog, [])
        self.weight_block = layer_block(self.ctx, np.zeros((k, 3), np.float32))  # rewritten per rebuild
        self._dequant_blocks = {}  # prefilter -> (scale, offset) uniform buffers of the thesis path

    def update(self, state):
        if state.implementation != "thesis":
            self.keyframed_update(state, "expand")

    def rebuild_rows(self, slot, phase, row0, row1, state):
        data = self.r.data
        tex, scale, offset = self.r.coeff_texture("blur5" if state.blur else "none", self.name)
        wts = weights(phase * data.samples, data.samples, data.keep)[:, None]  # (K, 1)
        weight = (wts * scale).astype("f4")  # (K, 3): weight and dequantization scale folded
        bias = (wts * offset).sum(axis=0) + data.coeff_meta["center"]
        layer_block(self.ctx, weight, buf=self.weight_block)
        fbo = self.fbos[slot]
        with rows_pass(self.ctx, fbo, row0, row1):
            tex.use(0)
            self.weight_block.bind_to_uniform_block(0)
            p = self.expand_prog
            set_uniform(p, "u_coeffs", 0)
            set_uniform(p, "u_bias", tuple(float(b) for b in bias))
            self.empty_vao.render(vertices=3)

    def dequant_blocks(self, prefilter):
        """(scale, offset) uniform buffers of the thesis path's dequantization, made on first use."""
        if prefilter not in self._dequant_blocks:
            _, scale, offset = self.r.coeff_texture(prefilter, self.name)
            self._dequant_blocks[prefilter] = (layer_block(self.ctx, scale), layer_block(self.ctx, offset))
        return self._dequant_blocks[prefilter]

    def render(self, view_proj, state):
        if state.implementation != "thesis":
            super().render(view_proj, state)
            return
        data = self.r.data
        tex, _, _ = self.r.coeff_texture("none", self.name)  # the thesis blurs at run time
        scale, offset = self.dequant_blocks("none")
        p = self.thesis_progs[state.blur]
        tex.use(0)
        scale.bind_to_uniform_block(1)
        offset.bind_to_uniform_block(2)
        set_uniform(p, "u_coeffs", 0)
        set_uniform(p, "u_index", sample_index(state.phase, data.samples))
        set_uniform(p, "u_center", float(data.coeff_meta["center"]))
        self.r.draw_scene(p, view_proj, state, sigmoid=True)

    def release(self):
        self.empty_vao.release()
        self.weight_block.release()
        for blocks in self._dequant_blocks.values():
            for buf in blocks:
                buf.release()
        self._dequant_blocks.clear()
        for fbo in self.fbos:
            release_framebuffer(fbo)
        super().release()
