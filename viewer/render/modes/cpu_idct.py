"""Mode `cpu-idct`: the CPU rebuilds the lightmap (one matrix product over the K coefficient
layers, thesis section 4.4), uploads it, and the shader reads it.

Rebuilds are amortized (viewer/render/keyframes.py): exact lightmaps at keyframe phases, a
band of rows per frame, the two keyframes around the phase mixed on screen. Keyframes are RGBA8
lightmaps (the light clipped to the samples' range, viewer/render/keyframes.py); the sigmoid
runs per fragment after the filter and the mix, in the order of the thesis's per-fragment IDCT.
(Curving per texel instead, before the bilinear filter, would differ from the per-fragment
result by up to 64 codes at sharp shadow edges near noon.)
"""

from __future__ import annotations

import numpy as np

from viewer.codec.dct import weights
from viewer.codec.quantize import QUANTIZERS
from viewer.render.gl import set_uniform
from viewer.render.keyframes import KEYFRAME_LEVELS, SLOTS, KeyframeSchedule
from viewer.render.modes.base import RenderMode, register
from viewer.threads import BandPool, single_threaded_blas

SPLIT_ROWS = 16  # rows of a band from which its rebuild is split in two halves on two threads


def rebuild_codes(coeffs_flat: np.ndarray, phase: float, n: int, center: float) -> np.ndarray:
    """Light values (codes, 0..255 over the samples' range) at ``phase`` from (K, X) float32
    coefficients -> (X,) float32. ``coeffs_flat`` may be a column slice (a band of rows) of the
    (K, H*W*3) layers."""
    w = weights(phase * n, n, coeffs_flat.shape[0]).astype(np.float32)
    out = w @ coeffs_flat
    out += np.float32(center)
    return out


def rebuild(coeffs_flat: np.ndarray, phase: float, n: int, center: float) -> np.ndarray:
    """Light values / 255 at ``phase`` (see rebuild_codes) -> (X,) float32."""
    out = rebuild_codes(coeffs_flat, phase, n, center)
    out *= np.float32(1.0 / 255.0)
    return out


DECODE_CHUNK_BYTES = 1 << 22  # float32 bytes decoded at a time (dequantized_layers): small, so the
#                               temporaries come and go without growing the heap


def dequantized_layers(meta: dict, stored) -> np.ndarray:
    """(K, H*W*3) float32 coefficients of an encoding's stored arrays (the codec's own decode),
    decoded a band of rows at a time into one array: no full-size temporaries (the affine decode
    of the whole array at once would hold three float32 copies of it)."""
    quant = QUANTIZERS[meta["quantizer"]]
    layers = stored["coeffs"]
    k, h, w, _ = layers.shape
    params = {name: stored[name] for name in quant.params}
    out = np.empty((k, h, w, 3), np.float32)
    rows = max(1, DECODE_CHUNK_BYTES // (k * w * 3 * 4))
    for r0 in range(0, h, rows):
        out[:, r0:r0 + rows] = quant.decode({**params, "coeffs": layers[:, r0:r0 + rows]})
    return out.reshape(k, -1)


def to_texels(codes: np.ndarray) -> np.ndarray:
    """Light values in codes (X * 3,) float32 -> (X, 4) RGBA8 keyframe texels: clipped to
    0..255, rounded to nearest (halves up). Overwrites ``codes``."""
    rgba = np.full((codes.size // 3, 4), KEYFRAME_LEVELS, dtype=np.uint8)
    codes += np.float32(0.5)
    np.clip(codes, 0.0, float(KEYFRAME_LEVELS), out=codes)
    rgba[:, :3] = codes.reshape(-1, 3)  # truncation of the non-negative halves-up values
    return rgba


class KeyframedMode(RenderMode):
    """Shared by `cpu-idct`, `gpu-idct/fast` and `pca`: keyframe textures, the schedule, the mix pass."""

    # whether the scene pass applies the contrast curve of eq. 4.2 (FrameState.sigmoid): the curve
    # counters the DCT's ringing, so the DCT modes have it and a codec without ringing does not
    sigmoid = True

    def prepare(self):
        data = self.r.data
        w, h = data.lightmap_size
        self.size = (w, h)
        self.slots = [self.make_slot(w, h) for _ in range(SLOTS)]
        self.schedule = KeyframeSchedule(data.samples, h, slots=len(self.slots))
        self.scene_progs = {on: self.r.scene_program("lightmap", {"SIGMOID": int(on)})
                            for on in ((False, True) if self.sigmoid else (False,))}
        self._blur = None
        self.plan = None
        self._drawn_at = None  # the renderer's frame index of this mode's last update

    def make_slot(self, w, h):
        # RGBA8 (KEYFRAME_FORMAT): 4 channels, as llvmpipe filters them faster than 3
        tex = self.ctx.texture((w, h), 4, dtype="f1")
        tex.filter = (self.ctx.LINEAR, self.ctx.LINEAR)
        tex.repeat_x = tex.repeat_y = False
        return tex

    def slot_texture(self, i):
        return self.slots[i]

    def keyframed_update(self, state, pass_name):
        if state.blur != self._blur:
            self.schedule.invalidate()
            self._blur = state.blur
        if self._drawn_at != self.r.frame_index - 1:  # other modes ran in between: a jump, not motion
            self.schedule.forget_motion()
        self._drawn_at = self.r.frame_index
        self.plan = self.schedule.plan(state.phase)
        if self.plan.work:
            with self.r.timer.measure(pass_name):
                for slot, phase, row0, row1 in self.plan.work:
                    self.rebuild_rows(slot, phase, row0, row1, state)

    def render(self, view_proj, state):
        curved = self.sigmoid and state.sigmoid != "off"
        p = self.scene_progs[curved]  # the curve's a(t) is a uniform (set_sigmoid)
        self.slot_texture(self.plan.slot0).use(0)
        self.slot_texture(self.plan.slot1).use(1)
        set_uniform(p, "u_lightmap0", 0)
        set_uniform(p, "u_lightmap1", 1)
        set_uniform(p, "u_mix", float(self.plan.mix))
        self.r.draw_scene(p, view_proj, state, sigmoid=curved)

    def release(self):
        for tex in self.slots:
            tex.release()


@register
class CpuIdctMode(KeyframedMode):
    name = "cpu-idct"
    hotkey = 3

    @classmethod
    def encodings(cls, data) -> tuple:
        return tuple(("dct", {**data.dct_options, "prefilter": p}) for p in ("none", "blur5"))

    def prepare(self):
        super().prepare()
        self._pool = BandPool(most=2)  # a band in two halves

    def update(self, state):
        with single_threaded_blas():
            self.keyframed_update(state, "upload")

    def dequantized(self, prefilter: str) -> np.ndarray:
        """(K, H*W*3) float32 layers of ``prefilter``, for the matrix product of the rebuilds (BLAS
        on float32 is 8-25x faster than dequantizing bands per rebuild). One prefilter at a time:
        the other's 4 bytes per coefficient are freed first when the blur is switched (a switch
        costs a decode, under a second for 1024x1024 texels and K = 32)."""
        held = getattr(self, "_dequantized", None)
        if held is None or held[0] != prefilter:
            self._dequantized = None
            data = self.r.data
            self._dequantized = (prefilter, dequantized_layers(data.coeff_meta, data.coeffs[prefilter]))
            data.drop_layers(prefilter)  # the stored bytes can be read again if a texture needs them
        return self._dequantized[1]

    def held_bytes(self):
        held = getattr(self, "_dequantized", None)
        return 0 if held is None else int(held[1].nbytes)

    def leave(self):
        # the float32 layers are 4 bytes per coefficient (384 MiB at 1024^2, K = 32): decoded again on
        # return, as a switch of the blur does (under a second); the keyframes stay
        self._dequantized = None

    def release(self):
        self._dequantized = None
        if getattr(self, "_pool", None) is not None:
            self._pool.shutdown()
        super().release()

    def rebuild_rows(self, slot, phase, row0, row1, state):
        data = self.r.data
        w, _ = self.size
        layers = self.dequantized("blur5" if state.blur else "none")

        def rows(a, b, i):
            codes = rebuild_codes(layers[:, a * w * 3: b * w * 3], phase, data.samples, data.coeff_meta["center"])
            return to_texels(codes)

        # a band of SPLIT_ROWS rows or more is split over two cores, each half a single-threaded
        # product (the rasterizer's threads wait for the scene meanwhile): 4.2 -> 2.9-3.5 ms a frame here
        texels = np.concatenate(self._pool.map(rows, row0, row1, min_rows=SPLIT_ROWS // 2))
        self.slots[slot].write(texels, viewport=(0, row0, w, row1 - row0))
