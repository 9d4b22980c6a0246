"""Mode `pca`: the light rebuilt on the GPU from the per-tile principal components
(viewer/codec/codecs/pca.py), as keyframes like `gpu-idct/fast`: a full-screen pass expands the
K layers of a keyframe's phase into a lightmap-sized RGBA8 texture, a band of rows per frame, with
each tile's K weights and bias from a small float texture (viewer.codec.pca.weights, on the CPU
per keyframe); the scene pass mixes the two keyframes around the phase. The encoding is made (and
cached) on first use of the mode. No prefilter: the blur switch does not apply; no sigmoid: the
contrast curve of eq. 4.2 counters the DCT's ringing, which principal components do not have.
"""

from __future__ import annotations

from viewer.render.gl import release_framebuffer, rows_pass, set_uniform, texture_array_rgb
from viewer.render.modes.base import register
from viewer.render.modes.cpu_idct import KeyframedMode
from viewer.render.tile_weights import TileWeights


@register
class PcaMode(KeyframedMode):
    name = "pca"
    hotkey = 9
    sigmoid = False  # see the module docstring

    @classmethod
    def encodings(cls, data) -> tuple:
        return (("pca", {}),)

    def prepare(self):
        super().prepare()
        data = self.r.data
        self.meta, self.arrays = data.encoding("pca")
        data.drop_samples()  # a first encoding read them back: only lerp and nearest need them, as a texture
        self.k, self.tiles = int(self.meta["K"]), int(self.meta["tiles"])
        self._layers = None
        self.weights = TileWeights(self.ctx, self.k, self.tiles, self.arrays, int(self.meta["N"]))
        self.fbos = [self.ctx.framebuffer(color_attachments=[tex]) for tex in self.slots]
        self.expand_prog = self.r.program("pca_expand", {"NUM_LAYERS": self.k, **self.weights.defines})
        self.empty_vao = self.ctx.vertex_array(self.expand_prog, [])

    def layers(self):
        """The K coefficient layers as an RGB8 texture array, made on first use and again after the
        mode was left (``leave``), from the encoding's file."""
        if self._layers is None:
            self._layers = texture_array_rgb(self.ctx, self.arrays["coeffs"], "f1", filtered=False)
            if hasattr(self.arrays, "drop"):
                self.arrays.drop("coeffs")  # the texture holds them (read again after a leave)
        return self._layers

    def gpu_bytes(self) -> dict:
        """What this mode keeps on the GPU (viewer/bench/memory.py), its layers as when drawn."""
        from viewer.render.modes.base import texture_bytes

        k, h, w, _ = self.arrays.shape("coeffs") if hasattr(self.arrays, "shape") else self.arrays["coeffs"].shape
        return {"layers (K x RGB8)": k * h * w * 3, self.weights.label: self.weights.nbytes,
                f"keyframes ({len(self.slots)} x RGBA8)": sum(texture_bytes(t) for t in self.slots)}

    def update(self, state):
        self.keyframed_update(state, "expand")

    def rebuild_rows(self, slot, phase, row0, row1, state):
        self.weights.at(phase)
        fbo = self.fbos[slot]
        w, h = self.size
        with rows_pass(self.ctx, fbo, row0, row1):
            self.layers().use(0)
            p = self.expand_prog
            set_uniform(p, "u_coeffs", 0)
            self.weights.bind(p, 1)
            set_uniform(p, "u_tiles", self.tiles)
            set_uniform(p, "u_size", (w, h))
            self.empty_vao.render(vertices=3)

    def held_bytes(self):
        from viewer.render.modes.base import texture_bytes

        return 0 if self._layers is None else texture_bytes(self._layers)

    def leave(self):
        # the layers are the mode's bulk (K x H x W x 3 bytes); the keyframes and the tables stay
        if self._layers is not None:
            self._layers.release()
            self._layers = None

    def release(self):
        self.empty_vao.release()
        self.leave()
        self.weights.release()
        for fbo in self.fbos:
            release_framebuffer(fbo)
        super().release()
