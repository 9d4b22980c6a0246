"""Mode `cpu-idct`: the CPU rebuilds the lightmap at the phase (one matrix product), uploads it,
and the shader reads one texture (thesis section 4.4). Rebuilt only when the phase changed."""

from __future__ import annotations

import numpy as np

from viewer.codec.dct import weights
from viewer.render.camera import gl_bytes
from viewer.render.gl import load_program, set_uniform
from viewer.render.modes.base import RenderMode, register


def rebuild(coeffs_flat: np.ndarray, phase: float, n: int, center: float) -> np.ndarray:
    """Light values / 255 at ``phase`` from (K, H*W*3) float32 coefficients -> (H*W*3,) float32."""
    w = weights(phase * n, n, coeffs_flat.shape[0]).astype(np.float32)
    out = w @ coeffs_flat
    out += np.float32(center)
    out *= np.float32(1.0 / 255.0)
    return out


@register
class CpuIdctMode(RenderMode):
    name = "cpu-idct"

    def prepare(self):
        w, h = self.r.data.lightmap_size
        self.lightmap = self.ctx.texture((w, h), 3, dtype="f2")
        self.lightmap.filter = (self.ctx.LINEAR, self.ctx.LINEAR)
        self.lightmap.repeat_x = self.lightmap.repeat_y = False
        self.prog = load_program(self.ctx, "lightmap")
        self._built_for = None

    def update(self, state):
        key = (state.phase, state.blur)
        if key == self._built_for:
            return
        data = self.r.data
        with self.r.timer.measure("upload"):
            values = rebuild(data.decoded("blur5" if state.blur else "none"), state.phase, data.samples,
                             data.coeff_meta["center"])
            self.lightmap.write(values.astype(np.float16).tobytes())
        self._built_for = key

    def render(self, view_proj, state):
        self.lightmap.use(0)
        p = self.prog
        p["u_view_proj"].write(gl_bytes(view_proj))
        set_uniform(p, "u_lightmap", 0)
        self.r.set_sigmoid(p, state)
        self.r.set_shading(p, state)
        self.r.mesh.render(p)

    def release(self):
        self.lightmap.release()
