"""Mode `shadowmap`: the real-time baseline (thesis section 4.7).

Pass 1 renders depth from the sun: orthographic, fitted to the scene's bounds, with no face
culled, so every triangle occludes as it does for the bake's shadow rays (Embree's are two-sided).
(The thesis culls front faces so the map holds the far sides of closed objects, section 4.7.3; a
scene's objects are not closed: thesis-room's walls and cube have no bottom and its floor is one
quad, so the map held nothing where a wall stands and the floor beside it, in the wall's shadow,
showed a dotted line of light.)

Pass 2 filters like 5x5 PCF of hardware 2x2 comparisons (at least as wide as the 5x5 blur), written
out per texel so that each texel is compared with the receiver's plane at that texel's centre
(receiver-plane depth, shaders/shadowmap.glsl): a lit plane does not shadow itself whatever its
slope and the kernel's width, which a constant bias (section 4.7.2) only does by pushing the test
far enough to leak light under walls and at contacts. What is left is an epsilon sized to the
map's texel (EPSILON_TEXELS, SLOPE_EPSILON_TEXELS). The sky term is the bake's own (the per-texel
sky visibility of the bake file), so the mode differs from the baked modes only in how the sun's
visibility is found.
"""

from __future__ import annotations

import moderngl
import numpy as np

from viewer import constants
from viewer.render.camera import gl_bytes, sun_view_proj
from viewer.render.gl import gl_limit, gl_pass, release_framebuffer, set_uniform, texture_2d
from viewer.render.modes.base import RenderMode, register
from viewer.light import light_from_meta

# The epsilon of the depth test, in shadow-map texels (the map's texel is ~7 mm on thesis-room): a
# depth of EPSILON_TEXELS texel widths, plus the depth the receiver's plane spans over
# SLOPE_EPSILON_TEXELS texels (slope-scaled). Against the rounding of the depth map's rasterization
# and of the normal's derivatives, not the kernel's width: an occluder this close to the receiver
# (about 3 mm on a floor under a sun 30 degrees up) leaks light.
EPSILON_TEXELS = 0.05
SLOPE_EPSILON_TEXELS = 0.25


def map_frame(light_view_proj: np.ndarray, size: int) -> tuple[np.ndarray, float]:
    """The shadow map's geometry from its (4, 4) orthographic light view-projection and its texels per
    side: (the (3, 3) float64 matrix taking a world normal to the receiver plane's normal in (map uv,
    depth) space, the [0, 1] depth spanned by one texel's width)."""
    to_map = 0.5 * np.asarray(light_view_proj, np.float64)[:3, :3]  # d(uv, depth) / d(world)
    # an orthographic row is (2 / extent) times a unit axis: the extents across and along the rays
    across_m = 2.0 / np.linalg.norm(light_view_proj[:2, :3], axis=1)
    depth_m = 2.0 / np.linalg.norm(light_view_proj[2, :3])
    return np.linalg.inv(to_map).T, float(across_m.max() / size / depth_m)


@register
class ShadowMapMode(RenderMode):
    name = "shadowmap"
    hotkey = 5

    def prepare(self):
        self.depth_prog = self.r.program("shadow_depth")
        self.prog = self.r.scene_program("shadowmap", {"PCF_RADIUS": constants.PCF_RADIUS})
        self.light_view_proj = np.eye(4)
        self.sun = light_from_meta(self.r.data.bake_meta)  # the bake's own colours, as every mode
        self.depth = None

    def _make_textures(self):
        """The depth map and the sky visibility: made on the first frame and after a leave."""
        size = min(constants.SHADOW_TEX_SZ, gl_limit(self.ctx, "GL_MAX_TEXTURE_SIZE", 1024))
        self.depth = self.ctx.depth_texture((size, size))
        self.depth.compare_func = ""  # fetched per texel and compared in the shader (the docstring)
        self.depth.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
        self.depth.repeat_x = self.depth.repeat_y = False
        self.depth_fbo = self.ctx.framebuffer(depth_attachment=self.depth)
        self.sky = texture_2d(self.ctx, self.r.data.bake["sky_visibility"], dtype="f4")

    def update(self, state):
        if self.depth is None:
            self._make_textures()
        self.toward_sun = self.sun.direction(state.phase)
        self.light_view_proj, self.depth_range_m = sun_view_proj(self.toward_sun, self.r.data.scene.bounds)
        with self.r.timer.measure("shadow"):
            # no culling: every triangle occludes (see the docstring)
            with gl_pass(self.ctx, self.depth_fbo, flags=moderngl.DEPTH_TEST):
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
        normal_to_map, texel_depth = map_frame(self.light_view_proj, self.depth.width)
        p["u_normal_to_map"].write(gl_bytes(normal_to_map))
        set_uniform(p, "u_texel_depth", texel_depth)
        set_uniform(p, "u_epsilon", EPSILON_TEXELS)
        set_uniform(p, "u_slope_epsilon", SLOPE_EPSILON_TEXELS)
        self.r.draw_scene(p, view_proj, state)

    def held_bytes(self):
        from viewer.render.modes.base import texture_bytes

        # a depth texture's dtype is not a colour one: 4 bytes a texel (DEPTH_COMPONENT24 in 32 bits)
        return 0 if self.depth is None else self.depth.width * self.depth.height * 4 + texture_bytes(self.sky)

    def leave(self):
        # 16 MiB of depth map and 4 MiB of sky at 1024^2, made again in a few milliseconds
        if self.depth is not None:
            release_framebuffer(self.depth_fbo)
            for obj in (self.depth, self.sky):
                obj.release()
            self.depth = None

    def release(self):
        self.leave()
