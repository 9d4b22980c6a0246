"""Mode `sunvis`: the light of the sunvis codec (viewer/codec/codecs/sunvis.py) at the frame's
exact phase: a full-screen pass over the lightmap (shaders/sunvis_expand.glsl) rebuilds every texel
each frame -- the direct sun from the texel's normal and its visibility ramps, the sky, and the bounce
light from per-tile principal components -- into an RGBA8 lightmap the scene pass reads like a baked
one. No keyframes: the shadow edges are where the transitions put them at this phase, not a mix of
two. The encoding is made (and cached) on first use of the mode. No blur, no sigmoid (as `lerp`).
"""

from __future__ import annotations

import numpy as np

from viewer.codec import pca
from viewer.codec.codecs.sunvis import lighting
from viewer.render.gl import gl_pass, release_framebuffer, set_uniform, texture_array_rgb
from viewer.render.modes.base import RenderMode, register

RAMP_WIDTH = 4096  # ramps per row of the ramp texture


def frame_uniforms(meta: dict, phase: float) -> dict:
    """The per-frame constants of the expansion (as the Python reference computes them)."""
    from viewer.sun import elevation_param, toward_sun

    c = lighting(meta)
    night = c["night"]
    scale = night + (1.0 - night) * max(float(np.cos(elevation_param(phase))), 0.0)
    return {"u_sun_dir": tuple(float(x) for x in toward_sun(float(phase), c["yaw_deg"]).astype(np.float32)),
            "u_sun_rgb": tuple(float(x) for x in c["sun_rgb"]),
            "u_sky_rgb": tuple(float(x) for x in np.float32(c["sky_strength"] * scale) * c["sky_rgb"]),
            "u_phase": float(phase)}


@register
class SunvisMode(RenderMode):
    name = "sunvis"
    hotkey = 8

    def prepare(self):
        data = self.r.data
        self.meta, arrays = data.encoding("sunvis")
        w, h = data.lightmap_size
        self.size = (w, h)
        self.k, self.tiles = int(self.meta["K"]), int(self.meta["tiles"])
        ctx = self.ctx
        self.rest = texture_array_rgb(ctx, arrays["rest_coeffs"], "f1", filtered=False)
        self.table = {k: np.asarray(arrays["rest_" + k], np.float32) for k in ("basis", "mean", "offset", "step")}
        self.weights_tex = ctx.texture((self.k + 1, self.tiles * self.tiles), 1, dtype="f4")

        def plain(values, comps, dtype="f4"):
            tex = ctx.texture((w, h), comps, np.ascontiguousarray(values), dtype=dtype)
            tex.filter = (ctx.NEAREST, ctx.NEAREST)
            return tex

        self.normal = plain(np.asarray(arrays["normal"], np.float32), 3)
        self.sky = plain(np.asarray(arrays["sky_visibility"], np.float32), 1)
        self.v0 = plain(np.asarray(arrays["sunvis_v0"], np.float32), 1)
        rng = np.stack([arrays["sunvis_offset"], arrays["sunvis_count"]], axis=-1).astype(np.int32)
        self.range = plain(rng, 2, "i4")
        start, end, delta = arrays["sunvis_start"], arrays["sunvis_end"], arrays["sunvis_delta"]
        rows = max(1, -(-len(start) // RAMP_WIDTH))
        ramps = np.zeros((rows * RAMP_WIDTH, 4), np.float32)
        ramps[:len(start), 0], ramps[:len(start), 1], ramps[:len(start), 2] = start, end, delta
        self.ramps = ctx.texture((RAMP_WIDTH, rows), 4, ramps, dtype="f4")
        self.ramps.filter = (ctx.NEAREST, ctx.NEAREST)
        self.lightmap = ctx.texture((w, h), 4, dtype="f1")
        self.lightmap.filter = (ctx.LINEAR, ctx.LINEAR)
        self.lightmap.repeat_x = self.lightmap.repeat_y = False
        self.fbo = ctx.framebuffer(color_attachments=[self.lightmap])
        self.expand_prog = self.r.program("sunvis_expand", {"NUM_LAYERS": self.k, "RAMP_WIDTH": RAMP_WIDTH})
        self.empty_vao = ctx.vertex_array(self.expand_prog, [])
        self.scene_prog = self.r.scene_program("lightmap", {"SIGMOID": 0})
        lo, hi = np.asarray(self.meta["rest_lo"], np.float32), np.asarray(self.meta["rest_hi"], np.float32)
        self.rest_lo, self.rest_step = lo, (hi - lo) / np.float32(pca.LEVELS)

    def gpu_bytes(self) -> dict:
        """What this mode keeps on the GPU (viewer/bench/memory.py), as this first implementation
        uploads it (float32 normals, V_sky and V0, int32 ranges, float32 ramps: wider than the codec's
        memory figure, which counts a packed layout)."""
        from viewer.render.modes.base import texture_bytes

        return {"rest layers (K x RGB8)": texture_bytes(self.rest), "tile weights (R32F)": texture_bytes(self.weights_tex),
                "normals (RGB32F)": texture_bytes(self.normal), "sky, V0 (2 x R32F)": texture_bytes(self.sky) * 2,
                "ramp ranges (RG32I)": texture_bytes(self.range), "ramps (RGBA32F)": texture_bytes(self.ramps),
                "lightmap (RGBA8)": texture_bytes(self.lightmap)}

    def weight_table(self, phase: float) -> np.ndarray:
        weight, bias = pca.weights(self.table, phase * int(self.meta["N"]))
        return np.concatenate([weight * np.float32(255.0), bias[:, None]], axis=1).astype(np.float32)

    def expand(self, phase: float) -> None:
        """Rebuild the whole lightmap at ``phase``."""
        self.weights_tex.write(np.ascontiguousarray(self.weight_table(phase)))
        with gl_pass(self.ctx, self.fbo, flags=0):  # a full-screen pass: no depth test, no culling
            for unit, tex in enumerate((self.rest, self.weights_tex, self.normal, self.sky, self.v0, self.range,
                                        self.ramps)):
                tex.use(unit)
            p = self.expand_prog
            for unit, name in enumerate(("u_rest", "u_weights", "u_normal", "u_sky", "u_v0", "u_range", "u_ramps")):
                set_uniform(p, name, unit)
            set_uniform(p, "u_tiles", self.tiles)
            set_uniform(p, "u_size", self.size)
            set_uniform(p, "u_rest_lo", tuple(float(x) for x in self.rest_lo))
            set_uniform(p, "u_rest_step", tuple(float(x) for x in self.rest_step))
            set_uniform(p, "u_points", float(self.meta["points"]))
            for name, value in frame_uniforms(self.meta, phase).items():
                set_uniform(p, name, value)
            self.empty_vao.render(vertices=3)

    def update(self, state):
        with self.r.timer.measure("expand"):
            self.expand(state.phase)

    def render(self, view_proj, state):
        p = self.scene_prog
        self.lightmap.use(0)
        set_uniform(p, "u_lightmap0", 0)
        set_uniform(p, "u_lightmap1", 0)
        set_uniform(p, "u_mix", 0.0)
        self.r.draw_scene(p, view_proj, state)

    def release(self):
        self.empty_vao.release()
        for tex in (self.rest, self.weights_tex, self.normal, self.sky, self.v0, self.range, self.ramps):
            tex.release()
        release_framebuffer(self.fbo)
        self.lightmap.release()
