"""Mode `shadowmap`: the real-time baseline (thesis section 4.7).

Pass 1 renders depth from the sun: orthographic, fitted to the scene's bounds, with *front*
faces culled so the map holds the far sides of the (closed) objects, which lets a small bias
remove acne without peter-panning (section 4.7.3). Pass 2 shades with the constant depth bias of
section 4.7.2 (the thesis's 0.005 of its depth range; here a fixed SHADOW_DEPTH_BIAS_M metres
turned into depth units of the fitted range, since 0.005 of a 20 m range leaks 10 cm of light
under walls) and 5x5 PCF of hardware 2x2 comparisons (at least as wide as the 5x5 blur), plus
the bake's own sky term (the per-texel sky visibility of the bake file), so it differs from the
baked modes only in how the sun's visibility is found.
"""

from __future__ import annotations

import numpy as np

from viewer import constants
from viewer.render.camera import gl_bytes, sun_view_proj
from viewer.render.gl import gl_limit, gl_pass, release_framebuffer, set_uniform, texture_2d
from viewer.render.modes.base import RenderMode, register
from viewer.light import light_from_meta


@register
class ShadowMapMode(RenderMode):
    name = "shadowmap"
    hotkey = 5

    def prepare(self):
        size = min(constants.SHADOW_TEX_SZ, gl_limit(self.ctx, "GL_MAX_TEXTURE_SIZE", 1024))
        self.depth = self.ctx.depth_texture((size, size))
        self.depth.compare_func = "<="
        self.depth.filter = (self.ctx.LINEAR, self.ctx.LINEAR)  # hardware 2x2 PCF
        self.depth.repeat_x = self.depth.repeat_y = False
        self.depth_fbo = self.ctx.framebuffer(depth_attachment=self.depth)
        self.depth_prog = self.r.program("shadow_depth")
        self.prog = self.r.scene_program("shadowmap", {"PCF_RADIUS": constants.PCF_RADIUS})
        self.sky = texture_2d(self.ctx, self.r.data.bake["sky_visibility"], dtype="f4")
        self.light_view_proj = np.eye(4)
        self.sun = light_from_meta(self.r.data.bake_meta)  # the bake's own colours, as every mode

    def update(self, state):
        self.toward_sun = self.sun.direction(state.phase)
        self.light_view_proj, self.depth_range_m = sun_view_proj(self.toward_sun, self.r.data.scene.bounds)
        with self.r.timer.measure("shadow"):
            # front faces culled: the map holds the far sides of the objects (see the docstring)
            with gl_pass(self.ctx, self.depth_fbo, cull_face="front"):
                self.depth_fbo.clear(depth=1.0)
                self.depth_prog["u_light_view_proj"].write(gl_bytes(self.light_view_proj))
                self.r.mesh.render(self.depth_prog)

    def render(self, view_proj, state):
        p = self.prog
        self.depth.use(0)
        self.sky.use(1)
        set_uniform(p, "u_shadow_map", 0)
        set_uniform(p, "u_sky_visibility", 1)
        p["u_light_view_proj"].write(gl_bytes(self.light_view_proj))
        set_uniform(p, "u_toward_sun", tuple(float(v) for v in self.toward_sun))
        set_uniform(p, "u_sun_rgb", self.sun.sun_rgb)
        # the bake's sky strength and colour scale the sky of this baseline too
        set_uniform(p, "u_sky_rgb", tuple(float(c) for c in self.sun.sky_factor(state.phase)))
        set_uniform(p, "u_depth_bias", constants.SHADOW_DEPTH_BIAS_M / self.depth_range_m)
        self.r.draw_scene(p, view_proj, state)

    def release(self):
        release_framebuffer(self.depth_fbo)
        for obj in (self.depth, self.sky):
            obj.release()
