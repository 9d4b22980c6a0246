"""Modes left by the frames: kept within the renderer's budget, evicted past it (their big textures and
CPU copies freed), and the same frames when drawn again."""

from __future__ import annotations

import numpy as np
import pytest

from tests.render.test_modes import shot
from viewer import constants
from viewer.render import renderer as renderer_module
from viewer.render.modes import MODE_ORDER

MODES = [m for m in MODE_ORDER if m not in ("split", "difference")] + ["gpu-idct/thesis"]


@pytest.fixture
def fresh(gl_context, view_data):
    from tests.conftest import make_current
    from viewer.render.renderer import Renderer

    make_current(gl_context)
    r = Renderer(gl_context, view_data)
    yield r
    r.release()


def _holds(r) -> dict:
    """What the renderer holds now: the shared textures and each mode's own bytes."""
    return {"samples": r._samples is not None, "coeffs": sorted(r._coeffs),
            **{name: mode.held_bytes() for name, mode in r._modes.items()}}


def test_an_evicted_mode_frees_what_it_held_and_draws_the_same_again(fresh, ctx, monkeypatch):
    monkeypatch.setattr(renderer_module, "LEFT_BUDGET_BYTES", 0)  # every mode left is evicted
    first = {}
    for mode in MODES:
        first[mode] = shot(fresh, mode, ctx, phase=0.37, blur=mode != "cpu-idct")[0]
    # the last frame drew gpu-idct/thesis: it alone holds anything (the plain coefficients)
    held = _holds(fresh)
    assert held["samples"] is False and held["coeffs"] == ["none"], held
    assert all(v == 0 for k, v in held.items() if k not in ("samples", "coeffs", "gpu-idct")), held
    assert fresh.left_bytes() == 0
    for mode in MODES:  # each made again from the data: the same frame
        again = shot(fresh, mode, ctx, phase=0.37, blur=mode != "cpu-idct")[0]
        assert np.array_equal(again, first[mode]), mode


def test_what_each_mode_frees_when_evicted(view_data, gl_context, ctx, monkeypatch):
    from viewer.render.renderer import Renderer

    monkeypatch.setattr(renderer_module, "LEFT_BUDGET_BYTES", 0)
    w, h = view_data.lightmap_size
    layers = view_data.keep * w * h * 3
    big = {"nearest": view_data.samples * w * h * 3, "lerp": view_data.samples * w * h * 3,
           "cpu-idct": layers * 4,  # the float32 layers
           "gpu-idct/fast": layers, "gpu-idct/thesis": layers, "shadowmap": constants.SHADOW_TEX_SZ ** 2 * 4 + w * h * 4}
    for mode, size in big.items():
        r = Renderer(gl_context, view_data)
        try:
            shot(r, mode, ctx, phase=0.3)
            name = mode.partition("/")[0]
            assert r.holding(name) == size, mode
            shot(r, "split", ctx, phase=0.3, compare=("pca", "pca"))  # leaves it: evicted
            assert r.holding(name) == 0 and r._samples is None and not r._coeffs, mode
        finally:
            r.release()


def test_left_modes_within_the_budget_are_kept(fresh, ctx, monkeypatch):
    shot(fresh, "lerp", ctx, phase=0.3)
    samples = fresh._samples
    monkeypatch.setattr(renderer_module, "LEFT_BUDGET_BYTES", fresh.holding("lerp"))
    shot(fresh, "shadowmap", ctx, phase=0.3)
    assert fresh._samples is samples and fresh.left_bytes() == fresh.holding("lerp")  # kept: instant to go back
    shot(fresh, "lerp", ctx, phase=0.3)
    shot(fresh, "cpu-idct", ctx, phase=0.3)  # its float32 layers: past the budget with lerp's samples
    shot(fresh, "shadowmap", ctx, phase=0.3)
    # lerp was left first and goes first; cpu-idct alone is over the budget and goes too
    assert fresh._samples is None and fresh.mode("cpu-idct").held_bytes() == 0
    assert fresh.left_bytes() == 0


def test_a_side_of_a_split_is_drawn_and_the_side_no_longer_shown_is_left(fresh, ctx, monkeypatch):
    monkeypatch.setattr(renderer_module, "LEFT_BUDGET_BYTES", 0)
    shot(fresh, "split", ctx, phase=0.3, compare=("lerp", "cpu-idct"))
    assert fresh._samples is not None and fresh.mode("cpu-idct").held_bytes() > 0  # both drawn
    shot(fresh, "split", ctx, phase=0.3, compare=("lerp", "shadowmap"))
    assert fresh._samples is not None and fresh.mode("cpu-idct").held_bytes() == 0
    shot(fresh, "difference", ctx, phase=0.3, compare=("nearest", "shadowmap"))
    assert fresh._samples is not None  # nearest holds it now
    shot(fresh, "shadowmap", ctx, phase=0.3)
    assert fresh._samples is None


def test_evicted_textures_come_back_from_the_files(small_bake_path, view_data, renderer, ctx, monkeypatch,
                                                   tmp_path):
    from viewer.pipeline import load_view_data
    from viewer.render.renderer import Renderer

    monkeypatch.setenv("DYNLIGHT_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(renderer_module, "LEFT_BUDGET_BYTES", 0)
    data = load_view_data("thesis-room", keep=view_data.keep, bake_file=small_bake_path, progress=False,
                          log=lambda *_: None)
    r = Renderer(ctx, data)
    try:
        for _ in range(2):  # the second round reads every evicted array again from its file
            for mode in ("lerp", "cpu-idct", "gpu-idct/fast", "pca", "shadowmap"):
                assert np.array_equal(shot(r, mode, ctx, phase=0.3)[0], shot(renderer, mode, ctx, phase=0.3)[0]), mode
            assert not data.bake.resident("samples") and not data.coeffs["blur5"].resident("coeffs")
            assert r._samples is None and not r._coeffs  # the shadowmap's frame left the others
    finally:
        r.release()
