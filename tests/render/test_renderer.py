"""The render core hardened: one phase wrap for every mode, GL limits checked up front
and no uniform arrays that grow with K, every GL object released, a known GL state per frame,
CPU copies freed after upload."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import make_view_data
from viewer.errors import UserError
from viewer.headless import Offscreen, render_image
from viewer.render.modes import MODES, FrameState

SIZE = (96, 54)
# every mode, gpu-idct in both implementations
ALL_MODES = tuple(m for m in MODES if m != "gpu-idct") + ("gpu-idct/fast", "gpu-idct/thesis")
CYCLIC = ("lerp", "nearest")  # after the last sample they mix towards sample 0 (the cycle's start)
DCT_MODES = ("cpu-idct", "gpu-idct/fast", "gpu-idct/thesis")


def shot(renderer, mode, ctx, size=SIZE, **state):
    target = Offscreen(ctx, size)
    try:
        image, _ = render_image(renderer, mode, FrameState(**state), size, target=target)
    finally:
        target.release()
    assert ctx.error == "GL_NO_ERROR"
    return image.astype(np.int16)


# --- item 3: the phase wraps once, in the renderer ------------------------------------------------

def test_wrap_phase():
    from viewer.render.renderer import wrap_phase

    assert wrap_phase(1.0) == 0.0 and wrap_phase(3.0) == 0.0 and wrap_phase(-0.25) == 0.75
    assert wrap_phase(1 - 1e-7) == 1 - 1e-7  # just below 1 stays there: the end of the last interval
    assert wrap_phase(-1e-17) == 0.0  # -1e-17 % 1.0 is 1.0 in float64: that is the cycle's start
    assert wrap_phase(np.float32(1.25)) == 0.25
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError):
            wrap_phase(bad)


def test_the_thesis_index_stays_below_n_in_float32():
    from viewer.render.modes.gpu_idct import sample_index

    for n in (16, 128, 4096):
        for phase in (1 - 1e-7, 1 - 1e-9, np.nextafter(1.0, 0.0)):
            x = sample_index(phase, n)
            assert x < n and np.float32(x) < n, (n, phase)  # what the float uniform holds, too
        assert sample_index(0.5, n) == n / 2


@pytest.mark.parametrize("mode", ALL_MODES)
def test_every_mode_wraps_the_phase(renderer, ctx, mode):
    zero = shot(renderer, mode, ctx, phase=0.0)
    assert np.array_equal(shot(renderer, mode, ctx, phase=1.0), zero), "phase 1.0 is phase 0"
    assert np.array_equal(shot(renderer, mode, ctx, phase=2.0), zero)
    assert np.array_equal(shot(renderer, mode, ctx, phase=-0.25), shot(renderer, mode, ctx, phase=0.75))


@pytest.mark.parametrize("mode", ALL_MODES)
def test_just_below_one_is_the_end_of_the_last_interval(renderer, ctx, mode):
    end = shot(renderer, mode, ctx, phase=1 - 1e-7)
    # continuous from the left: the same as a little earlier in the last interval
    assert np.abs(end - shot(renderer, mode, ctx, phase=1 - 1e-5)).max() <= 2
    if mode in CYCLIC:  # ... which for the cyclic modes is (almost) the cycle's start
        assert np.abs(end - shot(renderer, mode, ctx, phase=0.0)).max() <= 2


def test_the_dct_modes_agree_just_below_one(renderer, ctx):
    images = {m: shot(renderer, m, ctx, phase=1 - 1e-7, blur=False, sigmoid=False) for m in DCT_MODES}
    for m in DCT_MODES[1:]:
        assert np.abs(images[m] - images["cpu-idct"]).max() <= 2, m


# --- item 5: GL limits, and per-layer values in textures ------------------------------------------

def _uniform_components(prog) -> int:
    import moderngl

    total = 0
    for name in prog:
        member = prog[name]
        if isinstance(member, moderngl.Uniform):
            total += member.array_length * member.dimension
    return total


def test_no_uniform_grows_with_k(ctx):
    """GL 3.3 guarantees 1024 uniform components per stage; K vec3 weights (and the thesis path's
    2 K dequantization vec3) overflowed them long before K reached N."""
    from viewer.render.gl import ProgramCache

    cache = ProgramCache(ctx)
    try:
        for name, extra in (("idct_expand", {}), ("idct_thesis", {"NUM_SAMPLES": 4096, "BLUR5": 0, "BLUR_RADIUS": 2})):
            used = [_uniform_components(cache.get(name, {"NUM_COEFFS": k, **extra})) for k in (16, 2048)]
            assert used[0] == used[1] and used[1] < 64, (name, used)
    finally:
        cache.clear()


@pytest.fixture(scope="module")
def large_k_data(small_bake):
    """K = N = 2048 (as many layers as llvmpipe's texture arrays hold) on a 16x16 atlas of the
    small bake, its 16 samples interpolated in time."""
    meta, arrays = small_bake
    step = arrays["samples"].shape[1] // 16
    small = arrays["samples"][:, ::step, ::step].astype(np.float64)
    n = 2048
    x = np.arange(n) / n * small.shape[0]
    i0 = np.floor(x).astype(int)
    t = (x - i0)[:, None, None, None]
    samples = np.rint(small[i0] * (1 - t) + small[(i0 + 1) % small.shape[0]] * t).astype(np.uint8)
    bake = {"samples": samples, "uv": arrays["uv"], "mask": arrays["mask"][::step, ::step],
            "sky_visibility": arrays["sky_visibility"][::step, ::step]}
    if "chart" in arrays:
        bake["chart"] = arrays["chart"][::step, ::step]
    return make_view_data(dict(meta, N=n), bake, keep=n)


def test_k_as_large_as_n_renders_like_the_cpu_idct(large_k_data, gl_context, ctx):
    from viewer.render.keyframes import KEYFRAMES_PER_SAMPLE
    from viewer.render.renderer import Renderer

    r = Renderer(gl_context, large_k_data)
    try:
        phase = 700 / (large_k_data.samples * KEYFRAMES_PER_SAMPLE)  # a keyframe: exact rebuilds
        images = {m: shot(r, m, ctx, phase=phase, blur=False, sigmoid=False) for m in DCT_MODES}
        assert images["cpu-idct"].std() > 5
        for m in DCT_MODES[1:]:
            assert np.abs(images[m] - images["cpu-idct"]).max() <= 2, m
    finally:
        r.release()


@pytest.mark.parametrize("limit, value, flag", [("GL_MAX_ARRAY_TEXTURE_LAYERS", 8, "--samples 8"),
                                                ("GL_MAX_TEXTURE_SIZE", 64, "--resolution 64"),
                                                ("GL_MAX_UNIFORM_BLOCK_SIZE", 128, "--coeffs 8")])
def test_over_the_gl_limits_is_one_line(view_data, ctx, monkeypatch, limit, value, flag):
    from viewer.render.renderer import Renderer

    monkeypatch.setitem(ctx.info, limit, value)  # the small bake: 16 samples, 128x128 texels
    with pytest.raises(UserError) as err:
        Renderer(ctx, view_data)
    message = str(err.value)
    assert "\n" not in message and limit in message and flag in message, message


def test_a_small_texture_limit_shrinks_the_shadow_map(view_data, ctx, monkeypatch):
    from viewer.render.renderer import Renderer

    monkeypatch.setitem(ctx.info, "GL_MAX_TEXTURE_SIZE", 1024)
    r = Renderer(ctx, view_data)
    try:
        shot(r, "shadowmap", ctx, phase=0.3)
        assert r.mode("shadowmap").depth.size == (1024, 1024)
    finally:
        r.release()


# --- item 6: a renderer releases everything it made ----------------------------------------------

FACTORIES = ("buffer", "texture", "texture_array", "texture3d", "texture_cube", "depth_texture",
             "depth_renderbuffer", "renderbuffer", "framebuffer", "simple_framebuffer", "vertex_array",
             "simple_vertex_array", "program", "sampler", "scope", "query")


def _track(ctx, monkeypatch) -> list:
    """Every object made through ``ctx``'s factories from now on."""
    made = []
    for name in FACTORIES:
        original = getattr(ctx, name, None)
        if original is None:
            continue

        def factory(*args, _original=original, **kwargs):
            obj = _original(*args, **kwargs)
            made.append(obj)
            return obj
        monkeypatch.setattr(ctx, name, factory)
    return made


def _alive(objects) -> list:
    import moderngl

    return [o for o in objects if not isinstance(o, moderngl.Query)
            and type(o.mglo).__name__ != "InvalidObject"]


def _every_mode_once(view_data, ctx):
    from viewer.render.renderer import Renderer

    r = Renderer(ctx, view_data)
    for mode in ALL_MODES:
        shot(r, mode, ctx, phase=0.3)
    shot(r, "gpu-idct/fast", ctx, phase=0.3, blur=False)
    return r


def test_renderers_made_and_released_leave_no_gl_objects(view_data, ctx, monkeypatch):
    made = _track(ctx, monkeypatch)
    queries = []
    for _ in range(20):
        r = _every_mode_once(view_data, ctx)
        assert _alive(made), "the tracking sees the renderer's objects"
        r.release()
        alive = _alive(made)
        assert not alive, f"{len(alive)} GL objects left: {sorted({type(o).__name__ for o in alive})}"
        queries.append(sum(1 for o in made if type(o).__name__ == "Query"))
    assert queries[-1] == queries[0], f"timer queries made: {queries[0]} in the first round, {queries[-1]} in all"


def test_renderers_made_and_released_leave_no_memory(view_data, ctx, monkeypatch):
    from viewer import constants
    from viewer.budget import process_resident_bytes as resident_bytes

    if resident_bytes() is None:
        pytest.skip("no /proc/self/statm here")
    monkeypatch.setattr(constants, "SHADOW_TEX_SZ", 256)  # 16 MiB maps come and go in the heap: noise
    rss = []
    for _ in range(20):
        _every_mode_once(view_data, ctx).release()
        rss.append(resident_bytes())
    growth = np.median(rss[-5:]) - np.median(rss[3:8])  # after the first rounds' caches and pools
    assert growth < 4 * 2**20, f"resident memory grew by {growth / 2**20:.1f} MiB: {[r >> 20 for r in rss]}"


def test_the_app_releases_the_renderer_and_the_hud_on_close(view_data, tmp_path):
    from moderngl_window import create_window_config_instance

    from viewer.app import DynlightApp, ViewOptions

    DynlightApp.options = ViewOptions(data=view_data, mode="gpu-idct", phase=0.3, screenshot_dir=tmp_path)
    config = create_window_config_instance(DynlightApp, args=["--window", "headless", "--backend", "egl",
                                                              "--size", "160x90"])
    try:
        config.wnd.use()
        config.wnd.render(0.0, 1 / 60)
        assert len(config.renderer.programs) > 0 and config.hud.texture is not None
        config.on_close()
        assert len(config.renderer.programs) == 0 and config.renderer.mesh is None
        assert config.hud.texture is None and config.hud.prog is None
        config.on_close()  # run() calls it again after moderngl-window did
    finally:
        config.wnd.destroy()


# --- item 7: each frame starts from a known GL state ---------------------------------------------

@pytest.mark.parametrize("mode", ALL_MODES)
def test_dirty_gl_state_does_not_change_a_frame(renderer, ctx, mode):
    clean = shot(renderer, mode, ctx, phase=0.3)
    scratch = ctx.texture((8, 8), 4)
    fbo = ctx.framebuffer([scratch])
    try:
        fbo.use()
        ctx.viewport = (0, 0, 3, 2)  # the GL viewport of whatever was bound last
        ctx.enable(ctx.BLEND)
        ctx.blend_func = ctx.ONE, ctx.ONE  # additive: any blended draw shows
        ctx.disable(ctx.DEPTH_TEST)
        ctx.cull_face = "front"
        ctx.front_face = "cw"
        ctx.depth_func = ">"
        dirty = shot(renderer, mode, ctx, phase=0.3)
    finally:
        from viewer.render.gl import release_framebuffer, reset_frame_state

        release_framebuffer(fbo)
        scratch.release()
        reset_frame_state(ctx)
    assert np.array_equal(dirty, clean)


def test_a_pass_that_fails_puts_the_framebuffer_back(ctx):
    from viewer.render.gl import gl_pass

    outer, inner = Offscreen(ctx, (4, 4)), Offscreen(ctx, (2, 2))
    try:
        outer.fbo.use()
        with pytest.raises(RuntimeError):
            with gl_pass(ctx, inner.fbo, flags=ctx.BLEND):
                assert ctx.fbo is inner.fbo
                raise RuntimeError("a pass failed")
        assert ctx.fbo is outer.fbo
    finally:
        inner.release()
        outer.release()


# --- item 23: CPU copies freed after upload ------------------------------------------------------

def test_resident_bytes_sees_an_allocation():
    from viewer.budget import peak_resident_bytes, process_resident_bytes as resident_bytes

    before = resident_bytes()
    if before is None:
        pytest.skip("no /proc/self/statm here")
    import mmap

    block = mmap.mmap(-1, 64 * 2**20)  # fresh pages (freed heap memory may still be resident)
    try:
        np.frombuffer(block, np.uint8)[::4096] = 1  # touch every page
        assert resident_bytes() - before > 60 * 2**20
        assert peak_resident_bytes() >= resident_bytes()
    finally:
        block.close()


def test_cpu_copies_are_freed_after_upload_and_read_again(small_bake_path, view_data, renderer, ctx,
                                                          monkeypatch, tmp_path):
    from viewer.pipeline import load_view_data
    from viewer.render.renderer import Renderer

    monkeypatch.setenv("DYNLIGHT_CACHE_DIR", str(tmp_path))
    data = load_view_data("thesis-room", keep=view_data.keep, bake_file=small_bake_path, progress=False,
                          log=lambda *_: None)
    assert data._encodings == {}, "nothing is encoded before a mode asks for it"
    assert (data.samples, data.lightmap_size) == (view_data.samples, view_data.lightmap_size)
    r = Renderer(ctx, data)
    try:
        fast = shot(r, "gpu-idct/fast", ctx, phase=0.3)
        assert not data.bake.resident("samples"), "encoded: the samples are not needed in memory"
        assert not data.bake.resident("position") and not data.bake.resident("normal"), "no mode reads them"
        assert data.bake.resident("uv")
        assert not data.coeffs["blur5"].resident("coeffs"), "uploaded: the texture holds them"
        assert data.coeffs["none"].resident("coeffs"), "not uploaded yet"
        assert np.array_equal(fast, shot(renderer, "gpu-idct/fast", ctx, phase=0.3))
        for mode in ("lerp", "cpu-idct"):  # read again from the files, then freed again
            assert np.array_equal(shot(r, mode, ctx, phase=0.3), shot(renderer, mode, ctx, phase=0.3)), mode
        assert not data.bake.resident("samples") and not data.coeffs["blur5"].resident("coeffs")
    finally:
        r.release()


def test_dropped_arrays_come_back_in_one_read():
    from viewer.pipeline import Arrays

    stored = {"a": np.arange(4), "b": np.ones((2, 3)), "c": np.zeros(1)}
    reads = []

    def reload():
        reads.append(1)
        return {k: v.copy() for k, v in stored.items()}

    arrays = Arrays(stored, reload)
    assert arrays.drop("a") and arrays.drop("b") and not arrays.drop("missing")
    assert not arrays.resident("a") and arrays.shape("b") == (2, 3) and sorted(arrays) == ["a", "b", "c"]
    copy = dict(arrays)  # every key, as a dict: one read of the file, not one per dropped key
    assert len(reads) == 1 and np.array_equal(copy["a"], stored["a"]) and arrays.resident("b")
    assert not Arrays(stored).drop("a"), "arrays without a file to read them again from stay"
    arrays.drop("b")
    stored["b"] = np.ones(5)  # the file changed meanwhile
    with pytest.raises(UserError):
        arrays["b"]


def test_view_prepares_the_other_modes_encodings_in_the_background(small_bake):
    """ViewData.prepare makes the encodings asked for on a thread, one after the other; one that
    fails is reported in a line and left for its mode (whose own request raises it then)."""
    from tests.conftest import make_view_data
    from viewer.render.modes import encodings_of

    meta, arrays = small_bake
    data = make_view_data(meta, arrays, keep=8)
    needs = encodings_of(["cpu-idct", "pca"], data) + [("no-such-codec", {})]
    lines = []
    data.prepare(needs, log=lines.append).join(timeout=120)
    assert ("pca", ()) in data._encodings
    assert ("dct", tuple(sorted({"K": 8, "quantizer": "affine8", "prefilter": "blur5"}.items()))) in data._encodings
    assert len(lines) == 1 and "no-such-codec" in lines[0] and "\n" not in lines[0]
