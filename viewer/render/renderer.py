"""The renderer: shared GL resources and the render modes, for the app, `shot` and `bench`.

One Renderer per GL context. It uploads what several modes share once (the scene mesh, the
samples texture array, the coefficient texture arrays) and drives each mode through the same
interface: ``frame(mode, state, view_proj, fbo)`` -> per-pass timings.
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
        self.frame_index = -1  # frames rendered so far - 1 (modes tell whether they drew the last one)

    # shared resources ------------------------------------------------------------------
    def samples_texture(self):
        if self._samples is None:
            self._samples = texture_array_rgb(self.ctx, self.data.bake["samples"], "f1")
            self.data.drop_samples()  # the texture holds them (read again if another renderer needs them)
        return self._samples

    def coeff_texture(self, prefilter: str):
        """(texture array, scale (K, 3), offset (K, 3)) of the encoding with ``prefilter``."""
        if prefilter not in self._coeffs:
            layers, dtype, scale, offset = dequantization(self.data.quantizer, self.data.coeffs[prefilter])
            self._coeffs[prefilter] = (texture_array_rgb(self.ctx, layers, dtype), scale, offset)
            del layers
            self.data.drop_layers(prefilter)  # the texture holds them
        return self._coeffs[prefilter]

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
        from the same GL state whatever ran before it (gl.reset_frame_state)."""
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
        if self.mesh is not None:
            self.mesh.release()
            self.mesh = None
        self.programs.clear()
        self.timer.release()
