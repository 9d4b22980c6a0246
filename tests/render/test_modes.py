"""The render modes, headless (EGL) on small targets, with tolerances."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import make_view_data
from viewer.headless import Offscreen, render_image
from viewer.render.camera import top_down_camera
from viewer.render.keyframes import KEYFRAMES_PER_SAMPLE
from viewer.render.modes import MODE_ORDER, FrameState
from viewer.errors import UserError

SIZE = (192, 108)


def shot(renderer, mode, ctx, size=SIZE, camera=None, **state):
    target = Offscreen(ctx, size)
    image, times = render_image(renderer, mode, FrameState(**state), size, camera=camera, target=target)
    target.release()
    assert ctx.error == "GL_NO_ERROR"
    return image.astype(np.int16), times


@pytest.mark.parametrize("mode", MODE_ORDER + ("gpu-idct/thesis",))
def test_every_mode_renders_something(renderer, ctx, mode):
    image, times = shot(renderer, mode, ctx, phase=0.3)
    assert image.std() > 5  # not blank
    assert "scene" in times.wall_ms and times.wall_ms["scene"] > 0
    if mode != "difference":
        assert (np.abs(image - image[0, 0]).sum(axis=2) > 30).mean() > 0.2  # the scene covers the view


@pytest.mark.parametrize("i", [0, 3, 7, 12])
def test_lerp_equals_nearest_at_a_baked_sample(renderer, ctx, i):
    phase = i / renderer.data.samples
    a, _ = shot(renderer, "lerp", ctx, phase=phase)
    b, _ = shot(renderer, "nearest", ctx, phase=phase)
    assert np.abs(a - b).max() <= 1


@pytest.mark.parametrize("sigmoid", [False, True])
@pytest.mark.parametrize("blur", [False, True])
@pytest.mark.parametrize("keyframe", [3, 8, 13])
def test_cpu_and_both_gpu_idct_agree(renderer, ctx, keyframe, blur, sigmoid):
    # at keyframe phases the amortized modes show an exact rebuild (between keyframes they mix
    # two: tests/render/test_keyframes.py bounds that error)
    phase = keyframe / (renderer.data.samples * KEYFRAMES_PER_SAMPLE)
    images = {m: shot(renderer, m, ctx, phase=phase, blur=blur, sigmoid=sigmoid)[0]
              for m in ("cpu-idct", "gpu-idct/fast", "gpu-idct/thesis")}
    for a, b in (("cpu-idct", "gpu-idct/fast"), ("cpu-idct", "gpu-idct/thesis"), ("gpu-idct/fast", "gpu-idct/thesis")):
        diff = np.abs(images[a] - images[b]).max(axis=2)
        if blur and "thesis" in a + b:
            # the thesis blurs at run time over the whole atlas, fast/cpu use layers blurred within
            # each chart before quantization: equal up to quantization, except along chart borders,
            # where the thesis's 25 taps read the neighbouring chart (about 1% of the pixels here)
            assert np.median(diff) == 0 and (diff > 2).mean() < 0.02, (a, b)
        elif sigmoid and "thesis" in a + b:
            # near noon the curve's slope (up to 2.2) amplifies the thesis path's filtering of the
            # coefficients with 8-bit bilinear weights (llvmpipe): a handful of pixels reach 3/255
            assert (diff > 2).mean() < 1e-3 and diff.max() <= 3, (a, b)
        else:
            assert diff.max() <= 2, (a, b)


def test_dct_with_k_equal_n_matches_lerp(small_bake, gl_context, ctx):
    from viewer.render.renderer import Renderer

    meta, arrays = small_bake
    data = make_view_data(meta, arrays, keep=meta["N"], quantizer="float16")
    r = Renderer(gl_context, data)
    try:
        for i in (2, 9):
            phase = i / data.samples
            lerp, _ = shot(r, "lerp", ctx, phase=phase)
            for mode in ("cpu-idct", "gpu-idct/fast", "gpu-idct/thesis"):
                image, _ = shot(r, mode, ctx, phase=phase, blur=False, sigmoid=False)
                assert np.abs(image - lerp).max() <= 2, mode
    finally:
        r.release()


def test_toggles_change_the_picture(renderer, ctx):
    base, _ = shot(renderer, "gpu-idct", ctx, phase=0.4, blur=False, sigmoid=False)
    assert np.abs(shot(renderer, "gpu-idct", ctx, phase=0.4, blur=True, sigmoid=False)[0] - base).max() > 5
    assert np.abs(shot(renderer, "gpu-idct", ctx, phase=0.4, blur=False, sigmoid=True)[0] - base).max() > 5
    light, _ = shot(renderer, "lerp", ctx, phase=0.4, light_only=True)
    shaded, _ = shot(renderer, "lerp", ctx, phase=0.4)
    assert np.abs(light - shaded).max() > 20  # the red cube loses its colour


@pytest.mark.parametrize("phase", [0.4, 0.55])
def test_pca_has_no_sigmoid_and_the_dct_modes_do(renderer, ctx, phase):
    # the curve counters the DCT's ringing; the principal components have none (pca.py's docstring)
    for curve in ("monotone", "thesis"):
        off, _ = shot(renderer, "pca", ctx, phase=phase, sigmoid="off")
        on, _ = shot(renderer, "pca", ctx, phase=phase, sigmoid=curve)
        assert np.array_equal(on, off), curve
        idct_off, _ = shot(renderer, "cpu-idct", ctx, phase=phase, sigmoid="off")
        idct_on, _ = shot(renderer, "cpu-idct", ctx, phase=phase, sigmoid=curve)
        assert np.abs(idct_on - idct_off).max() > 5, curve


def floor_shadow_mask(renderer, ctx, mode, phase):
    """Top-down, light only: which floor pixels are in shadow (darker than halfway to lit)."""
    camera = top_down_camera(centre=(0.0, 0.0, 0.0), height=13.0, fov_deg=45.0)
    image, _ = shot(renderer, mode, ctx, size=(160, 160), camera=camera, phase=phase, light_only=True)
    lum = image.mean(axis=2)
    lit, dark = np.percentile(lum, 95), np.percentile(lum, 3)
    return lum < (lit + dark) / 2


@pytest.mark.parametrize("i", [3, 5, 10, 13])
def test_shadowmap_and_baked_modes_agree_on_shadows(renderer, ctx, i):
    phase = i / renderer.data.samples
    baked = floor_shadow_mask(renderer, ctx, "lerp", phase)
    realtime = floor_shadow_mask(renderer, ctx, "shadowmap", phase)
    assert 0.03 < baked.mean() < 0.7  # there is shadow to agree on
    assert (baked == realtime).mean() > 0.95


def test_split_and_difference_views(renderer, ctx):
    a, _ = shot(renderer, "lerp", ctx, phase=0.3)
    b, _ = shot(renderer, "shadowmap", ctx, phase=0.3)
    split, _ = shot(renderer, "split", ctx, phase=0.3, compare=("lerp", "shadowmap"))
    w = SIZE[0]
    assert np.abs(split[:, : w // 2 - 2] - a[:, : w // 2 - 2]).max() <= 1
    assert np.abs(split[:, w // 2 + 2:] - b[:, w // 2 + 2:]).max() <= 1
    same, _ = shot(renderer, "difference", ctx, phase=0.3, compare=("lerp", "lerp"))
    assert same.max() == 0
    diff, _ = shot(renderer, "difference", ctx, phase=0.3, compare=("lerp", "shadowmap"))
    assert diff.max() > 20


@pytest.fixture(scope="module")
def renderer_128(gl_context, tmp_path_factory):
    """The viewer's defaults in time (N = 128, K = 32) on a small atlas."""
    from tests.conftest import run_cli
    from viewer.bake.bakefile import read_bake
    from viewer.render.renderer import Renderer

    out = tmp_path_factory.mktemp("n128") / "b.npz"
    assert run_cli("bake", "--resolution", "64", "--samples", "128", "--sky-rays", "8", "--quiet",
                   "--out", out).returncode == 0
    meta, arrays = read_bake(out)
    r = Renderer(gl_context, make_view_data(meta, arrays, keep=32))
    yield r
    r.release()


@pytest.mark.parametrize("phase_in_interval", [0.25, 0.5])
@pytest.mark.parametrize("keyframe", [45, 64])  # 64 is noon, where the sigmoid is steepest
def test_amortized_modes_between_keyframes_match_an_exact_rebuild(renderer_128, ctx, keyframe, phase_in_interval):
    # between keyframes cpu-idct and gpu-idct/fast mix two RGBA8 keyframes; the thesis path rebuilds
    # per fragment at the exact phase: they differ by the mix's interpolation error and 8-bit rounding
    r = renderer_128
    phase = (keyframe + phase_in_interval) / (r.data.samples * KEYFRAMES_PER_SAMPLE)
    exact, _ = shot(r, "gpu-idct/thesis", ctx, phase=phase, blur=False)
    for mode in ("cpu-idct", "gpu-idct/fast"):
        image, _ = shot(r, mode, ctx, phase=phase, blur=False)
        diff = np.abs(image - exact).max(axis=2)
        # measured: max 2-4, p99 1-2, mean 0.07-0.13 (a sigmoid applied per texel, before the filter,
        # would be off by tens of codes at shadow edges near noon)
        assert diff.max() <= 5 and np.percentile(diff, 99) <= 2 and diff.mean() <= 0.3, mode


def test_a_mode_drawn_again_after_others_sees_a_jump_not_motion(renderer, ctx):
    from viewer.render.camera import OrbitCamera

    target = Offscreen(ctx, SIZE)
    view_proj = OrbitCamera().view_proj(SIZE[0] / SIZE[1])
    state = FrameState(phase=0.30)
    for _ in range(3):
        state.phase += 1e-4
        renderer.frame("cpu-idct", state, view_proj, target.fbo)
    schedule = renderer.mode("cpu-idct").schedule
    assert abs(schedule.last_step - 1e-4) < 1e-9
    renderer.frame("lerp", state, view_proj, target.fbo)
    state.phase += 0.03  # a few seconds in another mode
    renderer.frame("cpu-idct", state, view_proj, target.fbo)
    assert abs(schedule.last_step - 1e-4) < 1e-9  # not counted as one frame's motion
    target.release()


def test_the_mode_lists_derived_from_the_registry_are_todays():
    import viewer.headless as headless
    from viewer.render import modes
    from viewer.render.modes import benchmarked_modes, compare_candidates, contact_modes, mode_order, shot_modes

    assert mode_order() == modes.MODE_ORDER == ("nearest", "lerp", "cpu-idct", "gpu-idct", "shadowmap", "split",
                                                "difference", "sunvis", "pca")
    assert shot_modes() == headless.SHOT_MODES == ("nearest", "lerp", "cpu-idct", "gpu-idct", "gpu-idct/fast",
                                                   "gpu-idct/thesis", "shadowmap", "split", "difference", "sunvis", "pca")
    assert contact_modes() == headless.CONTACT_MODES == ("nearest", "lerp", "cpu-idct", "gpu-idct/fast",
                                                         "gpu-idct/thesis", "shadowmap", "difference", "sunvis", "pca")
    # docs/formats.md's MODE keys of `dynlight bench --json` (viewer/bench/runner.py's BENCH_MODES), extended
    assert benchmarked_modes() == ("nearest", "lerp", "cpu-idct", "gpu-idct/fast", "gpu-idct/thesis", "shadowmap",
                                   "sunvis", "pca")
    from viewer.bench import BENCH_MODES

    assert BENCH_MODES == benchmarked_modes()  # the benchmark times what the registry declares
    assert compare_candidates() == ("nearest", "lerp", "cpu-idct", "gpu-idct", "shadowmap", "sunvis", "pca")  # the C key's choices
    assert headless.parse_mode("gpu-idct/thesis") == ("gpu-idct", "thesis")
    for bad in ("lerp/fast", "gpu-idct/slow", "gpu-idct/", "sunvis/fast"):
        with pytest.raises(UserError):
            headless.parse_mode(bad)


def test_a_new_mode_declares_where_it_appears():
    import viewer.headless as headless
    from viewer.render import modes
    from viewer.render.modes import MODES, benchmarked_modes, compare_candidates, contact_modes, shot_modes
    from viewer.render.modes.base import register
    from viewer.render.modes.lerp import LerpMode

    # the last number key, lent for the test by the mode that has it (every key may be taken)
    lent = max((m for m in MODES.values() if m.hotkey is not None), key=lambda m: m.hotkey)
    del MODES[lent.name]

    class TwoWayMode(LerpMode):
        name = "two-way"
        hotkey = lent.hotkey
        implementations = ("a", "b")

    class HiddenMode(LerpMode):  # no key, no bench, no contact sheet row: still a --mode name
        name = "hidden"
        hotkey = None
        benchmarked = False
        contact_sheet = False

    try:
        register(TwoWayMode)
        register(HiddenMode)
        assert modes.MODE_ORDER[-1] == "two-way" and "hidden" not in modes.MODE_ORDER
        assert shot_modes()[-4:] == ("two-way", "two-way/a", "two-way/b", "hidden")
        assert headless.SHOT_MODES == shot_modes()
        assert contact_modes()[-2:] == ("two-way/a", "two-way/b") == headless.CONTACT_MODES[-2:]
        assert benchmarked_modes()[-2:] == ("two-way/a", "two-way/b")
        assert compare_candidates()[-1] == "two-way"
        assert headless.parse_mode("two-way/b") == ("two-way", "b")
        assert headless.parse_mode("hidden") == ("hidden", None)
        with pytest.raises(ValueError):  # a key may be taken once
            register(type("Clash", (LerpMode,), {"name": "clash", "hotkey": lent.hotkey}))
    finally:
        MODES.pop("two-way", None)
        MODES.pop("hidden", None)
        MODES[lent.name] = lent
    assert "two-way" not in shot_modes()


def test_cpu_idct_split_bands_equal_whole_ones(renderer, ctx):
    """cpu-idct splits a band of SPLIT_ROWS rows or more over two threads: its keyframe equals the
    one built from bands too short to split, within a code (float32 products cut differently)."""
    from viewer.render.modes import MODES, FrameState, cpu_idct

    mode = MODES["cpu-idct"](renderer)
    mode.prepare()
    try:
        state = FrameState(phase=0.3)
        w, h = mode.size
        assert h >= 2 * cpu_idct.SPLIT_ROWS and mode._pool.parts == 2
        phase = 0.3 + 0.25 / renderer.data.samples
        mode.rebuild_rows(0, phase, 0, h, state)  # split
        step = cpu_idct.SPLIT_ROWS - 1
        for row0 in range(0, h, step):  # not split
            mode.rebuild_rows(1, phase, row0, min(h, row0 + step), state)
        a, b = (np.frombuffer(mode.slots[i].read(), np.uint8).reshape(h, w, 4).astype(int) for i in (0, 1))
    finally:
        mode.release()
    assert np.abs(a - b).max() <= 1 and (a != b).mean() < 1e-3 and a[..., :3].std() > 5
