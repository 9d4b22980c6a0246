"""The renderer: shared GL resources and the render modes, for the app, `shot` and `bench`.

One Renderer per GL context. It uploads what several modes share once (the scene mesh, the
samples texture array, the coefficient texture arrays) and drives each mode through the same
interface: ``frame(mode, state, view_proj, fbo)`` -> per-pass timings.

Memory: a mode that the frames no longer draw (the user switched to another) is *left*. Left modes
keep what they hold, so that going back is instant, while it adds up to no more than
LEFT_BUDGET_BYTES; past that the one left longest ago is evicted (``leave``): it frees what it can
make again on its next frame (RenderMode.leave), and a shared texture goes once every mode that
took it is evicted. What stays of an evicted mode is small (programs, keyframe textures), so every
mode visited costs about the mode drawn plus the budget, not the sum of the modes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from viewer import constants
from viewer.codec.quantize import QUANTIZERS
from viewer.codec.sigmoid import contrast_a
from viewer.render.camera import gl_bytes
from viewer.render.gl import (PassTimer, ProgramCache, SceneMesh, SceneProgram, check_context, check_limits,
                              reset_frame_state, set_uniform, texture_array_rgb)
from viewer.render.modes import MODES, FrameState
from viewer.light import hour

# What the modes left but not evicted may keep (their RenderMode.held_bytes and the shared textures
# only they hold, as uploaded): the samples texture at 1024^2 and N = 128, so that going back and forth
# between lerp or nearest and another mode stays instant
LEFT_BUDGET_BYTES = 384 * 2**20


def wrap_phase(phase) -> float:
    """``phase`` wrapped into [0, 1), the one place the cycle wraps for every mode: 1.0 is 0.0,
    -0.25 is 0.75. A phase just below 1 (1 - 1e-7) stays just below 1: the end of the last
    interval, which the cyclic modes (lerp, nearest) show as almost phase 0 and the DCT modes as
    the end of their signal. (In float64, p % 1.0 of a tiny negative p is 1.0: that is 0.0.)"""
    p = float(phase)
    if not math.isfinite(p):
        raise ValueError(f"the phase must be a finite number, got {phase!r}")
    p %= 1.0
    return 0.0 if p >= 1.0 else p


def dequantization(quantizer: str, stored: dict) -> tuple[np.ndarray, str, np.ndarray, np.ndarray]:
    """Texture layers and the per-layer affine map from a fetched texel to a coefficient: the
    quantizer's own GPU layout (viewer/codec/quantize.py ``Quantizer.gpu_layout``).

    Returns (layers (K, H, W, 3) to upload, texture dtype, scale (K, 3), offset (K, 3)) with
    coefficient = fetch * scale + offset, where fetch is what the shader reads (uint8 / 255
    for 'f1' textures, the value itself for 'f2').
    """
    if quantizer not in QUANTIZERS:
        raise ValueError(f"no GPU layout for quantizer {quantizer!r}")
    return QUANTIZERS[quantizer].gpu_layout(stored)


class Renderer:
    def __init__(self, ctx, data):
        check_context(ctx)
        check_limits(ctx, samples=data.samples, keep=data.keep, lightmap_size=data.lightmap_size)
        self.ctx = ctx
        self.data = data
        self.programs = ProgramCache(ctx)  # every program of this renderer's modes, released with it
        self.mesh = SceneMesh(ctx, data.scene, data.bake["uv"])
        self.timer = PassTimer(ctx)
        self._modes: dict[str, object] = {}
        self._samples = None
        self._coeffs: dict[str, tuple] = {}
        # shared texture ("samples", or a prefilter's coefficients) -> names of the modes holding it; a
        # texture taken without a name (user=None) is kept until the renderer is released
        self._users: dict[str, set] = {}
        self._drawn: set[str] = set()  # names of the modes the last frame drew
        self._left: dict[str, None] = {}  # modes left and not evicted, the one left longest ago first
        self._drawing: set[str] | None = None  # those of the frame being drawn
        self.frame_index = -1  # frames rendered so far - 1 (modes tell whether they drew the last one)

    # shared resources ------------------------------------------------------------------
    def _hold(self, key: str, user) -> None:
        self._users.setdefault(key, set()).add(user)

    def samples_texture(self, user: str | None = None):
        """The samples as a (N layers, H, W) RGB8 texture array, held for the mode named ``user``
        (released once every holder has been left; None: until the renderer is released)."""
        if self._samples is None:
            self._samples = texture_array_rgb(self.ctx, self.data.bake["samples"], "f1")
            self.data.drop_samples()  # the texture holds them (read again if another renderer needs them)
        self._hold("samples", user)
        return self._samples

    def coeff_texture(self, prefilter: str, user: str | None = None):
        """(texture array, scale (K, 3), offset (K, 3)) of the encoding with ``prefilter``, held for the
        mode named ``user`` (as samples_texture)."""
        if prefilter not in self._coeffs:
            layers, dtype, scale, offset = dequantization(self.data.quantizer, self.data.coeffs[prefilter])
            self._coeffs[prefilter] = (texture_array_rgb(self.ctx, layers, dtype), scale, offset)
            del layers
            self.data.drop_layers(prefilter)  # the texture holds them
        self._hold(prefilter, user)
        return self._coeffs[prefilter]

    def _shared_bytes(self, key: str) -> int:
        from viewer.render.modes.base import texture_bytes

        if key == "samples":
            return 0 if self._samples is None else texture_bytes(self._samples)
        return texture_bytes(self._coeffs[key][0]) if key in self._coeffs else 0

    def holding(self, name: str) -> int:
        """Bytes that evicting mode ``name`` would free now: its own (RenderMode.held_bytes) and the
        shared textures no other mode holds."""
        mode = self._modes.get(name)
        own = 0 if mode is None else mode.held_bytes()
        return own + sum(self._shared_bytes(key) for key, users in self._users.items() if users == {name})

    def left_bytes(self) -> int:
        """Bytes the modes left and not evicted keep: their own and the shared textures only they hold."""
        left = set(self._left)
        own = sum(self._modes[name].held_bytes() for name in left if name in self._modes)
        return own + sum(self._shared_bytes(key) for key, users in self._users.items() if users <= left)

    def _went(self, left, drawn) -> None:
        """Modes ``left`` are no longer drawn, modes ``drawn`` are: evict the ones left longest ago
        while the left ones keep more than LEFT_BUDGET_BYTES."""
        for name in drawn:
            self._left.pop(name, None)
        for name in sorted(left):
            self._left[name] = None
        while self._left and self.left_bytes() > LEFT_BUDGET_BYTES:
            self.leave(next(iter(self._left)))

    def leave(self, name: str) -> None:
        """Evict mode ``name`` (not drawn now): it frees what it can make again, and each shared texture
        no other mode holds is released (made again, from the files, when a mode asks for it)."""
        self._left.pop(name, None)
        mode = self._modes.get(name)
        if mode is not None:
            mode.leave()
        for key, users in self._users.items():
            users.discard(name)
            if users:
                continue
            if key == "samples" and self._samples is not None:
                self._samples.release()
                self._samples = None
            elif key in self._coeffs:
                self._coeffs.pop(key)[0].release()
        self._users = {key: users for key, users in self._users.items() if users}

    def replace_mesh(self, scene, uv) -> None:
        """Draw ``scene`` (lightmap UVs ``uv``) from now on, keeping every texture and mode: for a mesh
        of the same surfaces in the same atlas (the benchmark's subdivided scenes)."""
        old, self.mesh = self.mesh, SceneMesh(self.ctx, scene, uv)
        old.release()

    def mode(self, name: str):
        if name not in self._modes:
            if name not in MODES:
                raise KeyError(name)
            mode = MODES[name](self)
            mode.prepare()
            self._modes[name] = mode
        if self._drawing is not None:  # a frame draws it (a composite mode draws two)
            self._drawing.add(name)
        return self._modes[name]

    def program(self, name: str, defines: dict | None = None):
        """A program (shaders/<name>.glsl) from this renderer's cache: released with the renderer."""
        return self.programs.get(name, defines)

    def scene_program(self, name: str, defines: dict | None = None) -> SceneProgram:
        """A scene program (shaders/<name>.glsl) in the variants this scene's draws need."""
        return SceneProgram(self.programs, name, defines, textured=self.mesh.textured)

    # shared uniforms ---------------------------------------------------------------------
    def set_shading(self, prog, state: FrameState) -> None:
        set_uniform(prog, "u_light_only", bool(state.light_only))
        set_uniform(prog, "u_exposure", float(state.exposure))

    def draw_scene(self, prog, view_proj, state: FrameState, sigmoid: bool = False) -> None:
        """The scene pass every mode ends with: camera, (sigmoid), shading uniforms, the mesh."""
        prog["u_view_proj"].write(gl_bytes(view_proj))
        if sigmoid:
            self.set_sigmoid(prog, state)
        self.set_shading(prog, state)
        self.mesh.render(prog)

    def set_sigmoid(self, prog, state: FrameState) -> None:
        on = state.sigmoid != "off"  # state.sigmoid names the curve (FrameState)
        set_uniform(prog, "u_sigmoid", on)
        a = contrast_a(hour(state.phase % 1.0), state.sigmoid) if on else 0.0
        set_uniform(prog, "u_sigmoid_a", float(a))

    # one frame -------------------------------------------------------------------------
    def frame(self, mode, state: FrameState, view_proj: np.ndarray, fbo):
        """Render one frame of ``mode`` (a name in MODES, or a prepared RenderMode such as the
        benchmark's geometry reference) into ``fbo`` (in its viewport); returns the frame's PassTimes.

        The phase is wrapped into [0, 1) here, once, for every mode (wrap_phase); the frame starts
        from the same GL state whatever ran before it (gl.reset_frame_state). The modes the last
        frame drew and this one does not are left, after this frame (see the module docstring)."""
        self._drawing = set()
        try:
            return self._frame(mode, state, view_proj, fbo)
        finally:
            drawn, self._drawing = self._drawing, None
            self._went(self._drawn - drawn, drawn)
            self._drawn = drawn

    def _frame(self, mode, state: FrameState, view_proj: np.ndarray, fbo):
        if isinstance(mode, str):
            mode = self.mode(mode)
        state = dataclasses.replace(state, phase=wrap_phase(state.phase))
        self.frame_index += 1
        self.timer.begin_frame()
        fbo.use()
        reset_frame_state(self.ctx)
        mode.update(state)
        self.mesh.sort_for_view(view_proj)
        fbo.use()
        fbo.clear(*constants.BACKGROUND_RGB, 1.0, depth=1.0)
        with self.timer.measure("scene"):
            mode.render(view_proj, state)
        return self.timer.times

    def release(self) -> None:
        """Release every GL object this renderer made: the modes' resources, the shared textures,
        the mesh, the programs and the timer's queries. Safe to call twice."""
        for mode in self._modes.values():
            mode.release()
        self._modes.clear()
        if self._samples is not None:
            self._samples.release()
            self._samples = None
        for tex, _, _ in self._coeffs.values():
            tex.release()
        self._coeffs.clear()
        self._users.clear()
        self._drawn = set()
        self._left.clear()
        if self.mesh is not None:
            self.mesh.release()
            self.mesh = None
        self.programs.clear()
        self.timer.release()
