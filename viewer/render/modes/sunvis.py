"""Mode `sunvis`: the light of the sunvis codec (viewer/codec/codecs/sunvis.py) at the frame's
exact phase, in three parts, each where it is cheapest:

* the **smooth part** (the sky and the bounce light) as keyframes, like `pca`: RGBA8 lightmaps at
  keyframe phases, a band of rows rebuilt per frame (viewer/render/keyframes.py), that the scene
  pass mixes around the phase. Both vary slowly; one keyframe per sample interval adds < 0.1
  codes (tests/codec/test_sunvis.py);
* **V_sun** at the frame's exact phase, in the alpha channel of the keyframe the scene pass reads
  first, so that one fetch gives both (a separate texture cost a fetch, about 5 ms a frame at
  1920x1080 on llvmpipe): on the CPU (viewer/render/visibility.py) only the texels whose visibility
  ramps move in the current sample interval are rewritten (on thesis-room at 1024^2 about 8,000 a
  frame, 0.3 ms), and only the rows that hold them go to the GPU (all rows when another keyframe
  comes first). So the shadow edges are where the transitions put them at this phase, not a mix of
  two keyframes, and they are bilinearly filtered like any lightmap. V is 8-bit, code round(V x
  levels) with levels = 248 for the default 8 points: every k / 8 the bake stores at the samples is
  exact;
* the **direct sun**, SUN_RGB max(N . s(p), 0) V_sun, per fragment (shaders/sunvis.glsl) from the
  fragment's interpolated normal: the bake's texel normal is the same interpolation at the texel's
  centre (viewer/bake/gbuffer.py), so the sun rises and sets analytically, with no blend across
  the wrap.

The keyframes are made one of two ways (``cpu_keyframes``; by default the first on a software
rasterizer, the second on a hardware GL):

* **on the CPU** (viewer/render/sunvis_cpu.py): each keyframe is kept in memory too, its smooth
  part built there and V written into its alpha bytes; the changed rows are uploaded. The frame has
  no pass but the scene's: on llvmpipe a render pass into a texture that the frame then samples
  cost about 6 ms however few rows it touched, where the uploads cost nothing measurable;
* **on the GPU**: a full-screen pass (shaders/sunvis_smooth.glsl) renders the smooth part, and V's
  rows are uploaded to an R8 texture and copied into the alpha (shaders/sunvis_visibility.glsl).
  Both are the same sums (tests/codec/test_sunvis.py compares them, and each with the reference).

The encoding is made (and cached) on first use of the mode. No blur, no sigmoid (as `lerp`).
``texel_lightmap(phase)`` evaluates the same sum at texel centres with the texel normals (shaders/
sunvis_texels.glsl), for the comparison with the Python reference.
"""

from __future__ import annotations

import numpy as np

from viewer.budget import release_freed_heap
from viewer.codec import pca
from viewer.codec.codecs.sunvis import lighting
from viewer.render.gl import (gl_pass, is_software_renderer, release_framebuffer, rows_pass, set_uniform,
                              texture_array_rgb)
from viewer.render.modes.base import register
from viewer.render.modes.cpu_idct import KeyframedMode
from viewer.render.tile_weights import TileWeights, tile_table
from viewer.render.visibility import VisibilityTrack
from viewer.threads import BandPool


def sun_uniforms(meta: dict, phase: float) -> dict:
    """The direct sun's per-frame constants (as the Python reference computes them)."""
    light = lighting(meta)
    return {"u_sun_dir": tuple(float(x) for x in light.direction(float(phase)).astype(np.float32)),
            "u_sun_rgb": tuple(float(x) for x in light.sun_rgb_f32)}


def sky_uniform(meta: dict, phase: float) -> tuple:
    """sky_strength x sky_rgb x sky_scale(phase), the sky's factor in front of V_sky."""
    return tuple(float(x) for x in lighting(meta).sky_factor(phase))


@register
class SunvisMode(KeyframedMode):
    name = "sunvis"
    hotkey = 8
    codec_options: dict = {}  # of the encoding it asks for (the codec's defaults; tests ask for others)
    # keyframes built on the CPU and uploaded (viewer/render/sunvis_cpu.py) or rendered on the GPU;
    # None: on the CPU where the GL is a software rasterizer (tests set it to run both)
    cpu_keyframes: bool | None = None

    @classmethod
    def encodings(cls, data) -> tuple:
        return (("sunvis", dict(cls.codec_options)),)

    def prepare(self):
        super().prepare()
        from viewer.signal import transitions

        data = self.r.data
        self.meta, arrays = data.encoding("sunvis", self.codec_options)
        w, h = self.size
        self.k, self.tiles = int(self.meta["K"]), int(self.meta["tiles"])
        ctx = self.ctx
        self.cpu = is_software_renderer(ctx) if self.cpu_keyframes is None else bool(self.cpu_keyframes)
        self.normals = np.asarray(arrays["normal"], np.float32)  # for texel_lightmap only
        self.track = VisibilityTrack(transitions.load({"sunvis": {"points": self.meta["points"]}}, arrays,
                                                      "the encoding"), int(self.meta["N"]))
        release_freed_heap()  # the track's build scratch
        self.vis_scale = 255.0 / self.track.levels  # V = alpha x this
        self._v_slot = None  # the slot whose alpha holds the track's V
        self._phase = 0.0  # of the last update
        self.full_copies = 0  # of V into a keyframe's every row (a new first keyframe, or a jump)
        self.scene_prog = self.r.scene_program("sunvis")
        lo, hi = np.asarray(self.meta["rest_lo"], np.float32), np.asarray(self.meta["rest_hi"], np.float32)
        self.rest_lo, self.rest_step = lo, (hi - lo) / np.float32(pca.LEVELS)
        self._texels = None  # texel_lightmap's program, normals and target, made on first use
        tables = {k: arrays["rest_" + k] for k in ("basis", "mean", "offset", "step")}
        if self.cpu:  # keyframes in memory too, built and uploaded here (viewer/render/sunvis_cpu.py says why)
            from viewer.render import sunvis_cpu

            sunvis_cpu.warm()
            self.tables = {key: np.asarray(v, np.float32) for key, v in tables.items()}
            self.rest_rows = np.ascontiguousarray(np.asarray(arrays["rest_coeffs"], np.uint8).reshape(self.k, h, w * 3))
            self.sky_cpu = np.ascontiguousarray(np.asarray(arrays["sky_visibility"], np.float32).reshape(h, w))
            self.memory = [np.zeros((h, w * 4), np.uint8) for _ in self.slots]
            self.pool = BandPool()  # a band is split over the cores
            self.scratch = np.zeros((self.pool.parts, 4, w * 3), np.float32)
            self._table = (None, None)  # (phase, (tiles^2, K + 1) weights and bias)
            return
        self.rest = texture_array_rgb(ctx, arrays["rest_coeffs"], "f1", filtered=False)
        self.weights = TileWeights(ctx, self.k, self.tiles, tables, int(self.meta["N"]))
        sky = np.rint(np.clip(np.asarray(arrays["sky_visibility"], np.float64), 0.0, 1.0) * 65535)
        self.sky = ctx.texture((w, h), 1, np.ascontiguousarray(sky.astype(np.uint16)), dtype="nu2")  # R16
        self.sky.filter = (ctx.NEAREST, ctx.NEAREST)
        self.codes = ctx.texture((w, h), 1, dtype="f1")  # V codes, copied into a keyframe's alpha
        self.codes.filter = (ctx.NEAREST, ctx.NEAREST)
        self.fbos = [ctx.framebuffer(color_attachments=[tex]) for tex in self.slots]
        self.copy_prog = self.r.program("sunvis_visibility")
        self.copy_vao = ctx.vertex_array(self.copy_prog, [])
        self.smooth_prog = self.r.program("sunvis_smooth", {"NUM_LAYERS": self.k, **self.weights.defines})
        self.empty_vao = ctx.vertex_array(self.smooth_prog, [])

    def gpu_bytes(self) -> dict:
        """What this mode keeps on the GPU (viewer/bench/memory.py)."""
        from viewer.render.modes.base import texture_bytes

        frames = {f"keyframes ({len(self.slots)} x RGBA8)": sum(texture_bytes(t) for t in self.slots)}
        if self.cpu:
            return frames
        return {"rest layers (K x RGB8)": texture_bytes(self.rest), self.weights.label: self.weights.nbytes,
                "V_sky (R16)": texture_bytes(self.sky), "V_sun codes (R8)": texture_bytes(self.codes), **frames}

    def rebuild_rows(self, slot, phase, row0, row1, state):
        """Rows [row0, row1) of the smooth part's keyframe at ``phase`` into slot ``slot``."""
        if self.cpu:
            self._rebuild_rows_cpu(slot, phase, row0, row1)
            return
        self.weights.at(phase)
        fbo = self.fbos[slot]
        w, h = self.size
        with rows_pass(self.ctx, fbo, row0, row1):
            p = self.smooth_prog
            for unit, (tex, name) in enumerate(((self.rest, "u_rest"), (self.sky, "u_sky"))):
                tex.use(unit)
                set_uniform(p, name, unit)
            self.weights.bind(p, 2)
            set_uniform(p, "u_tiles", self.tiles)
            set_uniform(p, "u_size", (w, h))
            set_uniform(p, "u_rest_lo", tuple(float(x) for x in self.rest_lo))
            set_uniform(p, "u_rest_step", tuple(float(x) for x in self.rest_step))
            set_uniform(p, "u_sky_rgb", sky_uniform(self.meta, phase))
            self.empty_vao.render(vertices=3)

    def _rebuild_rows_cpu(self, slot, phase, row0, row1):
        from viewer.render.sunvis_cpu import smooth_rows

        if self._table[0] != phase:
            self._table = (phase, tile_table(self.tables, phase, int(self.meta["N"])))
        out = self.memory[slot]
        sky_rgb = np.asarray(sky_uniform(self.meta, phase), np.float32)

        def share(a, b, i):
            smooth_rows(self.rest_rows, self.sky_cpu, self._table[1], self.tiles, self.rest_lo, self.rest_step,
                        sky_rgb, a, b, out, self.scratch[i])

        self.pool.map(share, row0, row1, min_rows=16)
        w, _ = self.size
        self.slots[slot].write(out[row0:row1], viewport=(0, row0, w, row1 - row0))

    def update_visibility(self, phase: float) -> None:
        """V_sun at ``phase`` into the alpha of the plan's first keyframe: the rows the track rewrote,
        or every row where that keyframe is new to it (or was rebuilt this frame)."""
        row0, row1 = self.track.at(phase)
        slot = self.plan.slot0
        w, h = self.size
        if slot != self._v_slot or any(work[0] == slot for work in self.plan.work):
            row0, row1 = 0, h
            self.full_copies += 1
        self._v_slot = slot
        if row1 <= row0:
            return
        if self.cpu:  # the alpha bytes of those rows, uploaded with their RGB
            rows = self.memory[slot][row0:row1]
            rows.reshape(row1 - row0, w, 4)[:, :, 3] = self.track.image[row0 * w:row1 * w].reshape(row1 - row0, w)
            self.slots[slot].write(rows, viewport=(0, row0, w, row1 - row0))
            return
        self.codes.write(self.track.image[row0 * w:row1 * w], viewport=(0, row0, w, row1 - row0))
        fbo = self.fbos[slot]
        fbo.color_mask = (False, False, False, True)  # applied by fbo.use(), in gl_pass
        try:
            with rows_pass(self.ctx, fbo, row0, row1):
                try:
                    self.codes.use(0)
                    set_uniform(self.copy_prog, "u_codes", 0)
                    self.copy_vao.render(vertices=3)
                finally:
                    fbo.color_mask = (True, True, True, True)
                    fbo.use()  # the GL's colour mask is global: every channel again
        finally:
            fbo.color_mask = (True, True, True, True)

    def update(self, state):
        self.keyframed_update(state, "expand")
        with self.r.timer.measure("upload"):
            self.update_visibility(state.phase)
        self._phase = float(state.phase)

    def bind(self, prog, phase):
        self.slot_texture(self.plan.slot0).use(0)
        self.slot_texture(self.plan.slot1).use(1)
        for unit, name in enumerate(("u_smooth0", "u_smooth1")):
            set_uniform(prog, name, unit)
        set_uniform(prog, "u_mix", float(self.plan.mix))
        set_uniform(prog, "u_vis_scale", self.vis_scale)
        for name, value in sun_uniforms(self.meta, phase).items():
            set_uniform(prog, name, value)

    def render(self, view_proj, state):
        self.bind(self.scene_prog, state.phase)
        self.r.draw_scene(self.scene_prog, view_proj, state)

    def texel_lightmap(self, phase: float | None = None) -> np.ndarray:
        """(H, W, 3) uint8: the light this mode shows, evaluated at texel centres with the bake's
        texel normals, as sRGB codes (what the codec's ``expand`` gives): at ``phase`` (updated as
        a jump there), or, with None, as the last frame left it."""
        from viewer.render.modes.base import FrameState

        if phase is not None:
            self._drawn_at = None
            self.update(FrameState(phase=float(phase)))
        if self._texels is None:
            ctx, (w, h) = self.ctx, self.size
            normal = ctx.texture((w, h), 3, np.ascontiguousarray(self.normals), dtype="f4")
            normal.filter = (ctx.NEAREST, ctx.NEAREST)
            target = ctx.texture((w, h), 4, dtype="f1")
            prog = self.r.program("sunvis_texels")
            self._texels = (prog, normal, target, ctx.framebuffer(color_attachments=[target]),
                            ctx.vertex_array(prog, []))
        prog, normal, target, fbo, vao = self._texels
        with gl_pass(self.ctx, fbo, flags=0):
            self.bind(prog, self._phase)
            normal.use(3)
            set_uniform(prog, "u_normal", 3)
            vao.render(vertices=3)
        w, h = self.size
        return np.frombuffer(target.read(), np.uint8).reshape(h, w, 4)[..., :3].copy()

    def release(self):
        if not self.cpu:
            self.empty_vao.release()
            self.copy_vao.release()
            for tex in (self.rest, self.sky, self.codes):
                tex.release()
            self.weights.release()
            for fbo in self.fbos:
                release_framebuffer(fbo)
        self.memory = None
        if getattr(self, "pool", None) is not None:
            self.pool.shutdown()
        if self._texels is not None:
            prog, normal, target, fbo, vao = self._texels
            vao.release()
            release_framebuffer(fbo)
            normal.release()
            target.release()
        super().release()
