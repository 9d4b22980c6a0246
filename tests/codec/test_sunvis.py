"""The `sunvis` codec (viewer/codec/codecs/sunvis.py): against the truth between samples, the
shadow edge in the right place, the wrap interval, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import run_cli

RES, N, FACTOR = 64, 16, 8


@pytest.fixture(scope="module")
def pair():
    """thesis-room at 64^2 with bounce light: the N-sample bake and its truth at FACTOR x the rate."""
    from viewer.bake import BakeSettings, bake
    from viewer.scene import builtin_scene

    scene = builtin_scene("thesis-room")
    base = bake(scene, BakeSettings(resolution=RES, samples=N), progress=False)
    truth = bake(scene, BakeSettings(resolution=RES, samples=N * FACTOR), progress=False)
    return base, truth


def _decoded(base, k=4):
    from viewer.codec.codecfile import encode
    from viewer.codec.registry import get_codec

    meta, arrays = encode("sunvis", base.meta, base.arrays, {"K": k})
    return get_codec("sunvis").decode(meta, arrays)


def _psnr(a, b):
    return 10 * np.log10(255.0 ** 2 / np.mean((a.astype(np.float64) - b) ** 2))


def test_between_samples_it_beats_lerp_by_far_and_keeps_the_wrap(pair):
    """At the truth's phases between samples (every one but the samples): sunvis above 44 dB and
    10 dB above lerp of the same samples; in the wrap interval (sunset, before the cycle restarts)
    far better than lerp, which blends toward sunrise."""
    from viewer.codec.codecs.lerp import sample_pair

    base, truth = pair
    mask = truth.arrays["mask"]
    dec = _decoded(base).restrict(np.flatnonzero(mask.reshape(-1)))
    samples = base.arrays["samples"].reshape(N, -1, 3)[:, mask.reshape(-1)].astype(np.float32)
    got, lerp, ref, wrap = [], [], [], []
    for j in range(N * FACTOR):
        if j % FACTOR == 0:
            continue
        p = j / (N * FACTOR)
        i0, i1, t = sample_pair(p, N)
        got.append(dec.expand(p))
        lerp.append(samples[i0] * (1 - t) + samples[i1] * t)
        ref.append(truth.arrays["samples"][j].reshape(-1, 3)[mask.reshape(-1)])
        wrap.append(j > (N - 1) * FACTOR)
    got, lerp, ref, wrap = map(np.asarray, (got, lerp, ref, wrap))
    inner = ~wrap
    s, l_ = _psnr(got[inner], ref[inner]), _psnr(lerp[inner], ref[inner])
    assert s > 44.0 and s > l_ + 10.0, (s, l_)
    w_s, w_l = _psnr(got[wrap], ref[wrap]), _psnr(lerp[wrap], ref[wrap])
    assert w_s > 35.0 and w_s > w_l + 15.0, (w_s, w_l)  # (at N = 16 the wrap is a sixteenth of the day)


def test_the_shadow_edges_are_where_the_truth_has_them(pair):
    """Between two samples the shadow edges move on: the texels sunvis calls lit (V_sun > 1/2) are the
    truth's lit texels but for a fraction of the truth's own edge texels (0 < V < 1); lerp of the two
    samples' V_sun misplaces the whole band the edges sweep between the samples."""
    from viewer.signal import transitions
    from viewer.codec.codecs.lerp import sample_pair

    base, truth = pair
    mask = truth.arrays["mask"]
    dec = _decoded(base)
    vis_t = transitions.load(truth.meta, truth.arrays)
    vis_b = transitions.load(base.meta, base.arrays)
    ratios, lerp_ratios = [], []
    for j in range(FACTOR // 2, N * FACTOR, FACTOR):  # halfway between every two samples
        p = j / (N * FACTOR)
        facing = (truth.arrays["normal"] @ truth.arrays["toward_sun"][j]) > 0
        keep = mask & facing
        v_t = transitions.sun_visibility_at(vis_t, p)[keep]  # exact: a truth sample phase
        v_s = dec.visibility(p).reshape(mask.shape)[keep]
        i0, i1, t = sample_pair(p, N)
        v_l = ((1 - t) * transitions.sun_visibility_at(vis_b, i0 / N) + t * transitions.sun_visibility_at(vis_b, i1 / N))[keep]
        edge = max(int(((v_t > 0) & (v_t < 1)).sum()), 1)
        ratios.append(((v_s > 0.5) != (v_t > 0.5)).sum() / edge)
        lerp_ratios.append(((v_l > 0.5) != (v_t > 0.5)).sum() / edge)
    assert np.mean(ratios) < 0.35, np.mean(ratios)
    assert np.mean(lerp_ratios) > 3 * np.mean(ratios), (np.mean(ratios), np.mean(lerp_ratios))


def test_a_bake_without_transitions_is_one_line_exit_2(tmp_path):
    bake = tmp_path / "b.npz"
    proc = run_cli("bake", "--resolution", "32", "--samples", "4", "--sky-rays", "4", "--bounces", "0",
                   "--no-sun-transitions", "--quiet", "--out", bake)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "e.npz"
    proc = run_cli("encode", bake, "--codec", "sunvis", "--out", out)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "sunvis" in proc.stderr and not out.exists()
    assert run_cli("encode", bake, "--codec", "pca", "--coeffs", "2", "--out", out).returncode == 0  # pca applies


@pytest.fixture(params=["cpu", "gpu"])
def sunvis_mode(request, renderer, ctx):
    """The `sunvis` mode with its keyframes built on the CPU and uploaded (the default on llvmpipe)
    or rendered on the GPU (the default on a hardware GL), prepared and released."""
    from viewer.render.modes import MODES

    mode = MODES["sunvis"](renderer)
    mode.cpu_keyframes = request.param == "cpu"
    mode.prepare()
    assert mode.cpu == (request.param == "cpu")
    yield mode
    mode.release()


@pytest.mark.parametrize("phase", [0.0, 0.3, 0.5 + 0.37 / 16, 0.97, 0.999])  # between samples and in the wrap
def test_the_mode_equals_the_python_reference(sunvis_mode, renderer, phase):
    """What the `sunvis` mode shows (keyframes of the smooth part, V_sun updated texel by texel, the
    direct sun added per point: sunvis_texels.glsl runs the scene pass's sum at texel centres)
    against the codec's reference rebuild, texel for texel, on covered texels: within the two 8-bit
    roundings (the keyframe's and the output's, 1.5 codes) but for float32 rounding right on a
    ramp's end (a handful of texels); on average the largest channel's error stays near the
    output's rounding alone (0.375 codes)."""
    from viewer.codec.registry import get_codec

    got = sunvis_mode.texel_lightmap(phase).astype(np.float32)
    meta, arrays = renderer.data.encoding("sunvis")
    want = get_codec("sunvis").decode(meta, {k: arrays[k] for k in arrays}).expand(phase)
    mask = renderer.data.bake["mask"]
    err = np.abs(got - want)[mask].max(axis=1)
    assert (err > 1.5).mean() < 1e-3 and err.max() <= 8 and err.mean() < 0.6, (err.max(), (err > 1.5).mean(), err.mean())
    assert want[mask].std() > 5

def test_the_mode_follows_a_moving_sun(sunvis_mode, renderer, ctx):
    """Frames with the sun moving over several samples and keyframes (V_sun rewritten only where its
    ramps move, copied into the first keyframe's alpha by bands of rows): what they leave equals the
    reference at the last frame's phase, as a jump there does."""
    from viewer.codec.registry import get_codec
    from viewer.headless import Offscreen
    from viewer.render.camera import camera_for_scene
    from viewer.render.modes import FrameState

    data = renderer.data
    n = data.samples
    mode = sunvis_mode
    target = Offscreen(ctx, (48, 27))
    view_proj = camera_for_scene(data.scene).view_proj(48 / 27)
    phases = 0.30 + np.arange(40) / (n * 9.0)  # 40 frames, 9 per sample interval
    try:
        before = mode.full_copies
        for p in phases:
            renderer.frame(mode, FrameState(phase=float(p)), view_proj, target.fbo)
        copies = mode.full_copies - before
        got = mode.texel_lightmap().astype(np.float32)
    finally:
        target.release()
    assert copies <= 2 + len(phases) // 9, copies  # the band updates did the rest
    meta, arrays = data.encoding("sunvis")
    want = get_codec("sunvis").decode(meta, {k: arrays[k] for k in arrays}).expand(float(phases[-1]))
    mask = data.bake["mask"]
    err = np.abs(got - want)[mask].max(axis=1)
    assert (err > 1.5).mean() < 1e-3 and err.max() <= 8 and err.mean() < 0.6, (err.max(), (err > 1.5).mean(), err.mean())
    moved = np.abs(want - get_codec("sunvis").decode(meta, {k: arrays[k] for k in arrays}).expand(float(phases[0])))
    assert (moved[mask].max(axis=1) > 8).mean() > 0.01  # the light did change over the frames


def test_tile_weights_from_a_block_or_a_texture_give_the_same_light(renderer, ctx, monkeypatch):
    """The per-tile weights travel in a uniform block where it fits the GL's limit, else in a float
    texture (viewer/render/tile_weights.py): both layouts expand the same keyframe, byte for byte
    (at 16 x 16 tiles; sunvis's default 64 x 64 tiles and pca's K = 16 do not fit llvmpipe's 64 KiB)."""
    from viewer.render import tile_weights
    from viewer.render.modes import MODES

    def keyframe(limit):
        monkeypatch.setattr(tile_weights, "gl_limit", lambda ctx, name, fallback: limit)
        mode = MODES["sunvis"](renderer)
        mode.codec_options = {"tiles": 16}
        mode.cpu_keyframes = False  # the smooth pass on the GPU reads the weights
        mode.prepare()
        try:
            w, h = mode.size
            mode.rebuild_rows(0, 0.3 + 0.4 / renderer.data.samples, 0, h, None)
            return mode.weights.block, np.frombuffer(mode.slots[0].read(), np.uint8).reshape(h, w, 4)[..., :3].copy()
        finally:
            mode.release()

    block, a = keyframe(1 << 20)
    texture, b = keyframe(0)
    assert block and not texture
    assert np.array_equal(a, b) and a.std() > 2
    monkeypatch.undo()
    assert not renderer.mode("pca").weights.block


def test_cpu_keyframes_equal_the_gpu_pass(renderer, ctx):
    """The smooth part built on the CPU (sunvis_cpu.smooth_rows, in bands) equals its numpy
    reference byte for byte but for float32 rounding (a code off at a few texels), and the GPU's
    smooth pass within a code: the two paths of the mode show the same light."""
    from viewer.render import sunvis_cpu
    from viewer.render.modes import MODES

    phase = 0.3 + 0.4 / renderer.data.samples
    images = {}
    for cpu in (True, False):
        mode = MODES["sunvis"](renderer)
        mode.cpu_keyframes = cpu
        mode.prepare()
        try:
            w, h = mode.size
            for row0 in range(0, h, 24):  # bands, as frames build them
                mode.rebuild_rows(1, phase, row0, min(h, row0 + 24), None)
            images[cpu] = np.frombuffer(mode.slots[1].read(), np.uint8).reshape(h, w, 4)[..., :3].astype(int)
            if cpu:
                ref = sunvis_cpu.smooth_reference(mode.rest_rows, mode.sky_cpu, mode._table[1], mode.tiles,
                                                  mode.rest_lo, mode.rest_step,
                                                  np.asarray(sunvis_cpu_sky(mode, phase), np.float32))
                assert np.array_equal(images[cpu], mode.memory[1].reshape(h, w, 4)[..., :3])  # what was uploaded
        finally:
            mode.release()
    diff = np.abs(images[True] - ref)
    assert diff.max() <= 1 and (diff > 0).mean() < 1e-3, (diff.max(), (diff > 0).mean())
    mask = renderer.data.bake["mask"]
    gpu = np.abs(images[True] - images[False])[mask]
    assert gpu.max() <= 1 and images[True][mask].std() > 5, gpu.max()


def sunvis_cpu_sky(mode, phase):
    from viewer.render.modes.sunvis import sky_uniform

    return sky_uniform(mode.meta, phase)


@pytest.mark.parametrize("k,h,w,tiles", [(4, 12, 50, 16), (3, 9, 7, 3), (6, 16, 16, 4)])
def test_cpu_keyframe_rows_match_their_reference_on_any_tiling(k, h, w, tiles):
    """sunvis_cpu.smooth_rows over bands against its numpy reference, for atlas sides that are not a
    multiple of the tiles (tile columns of unequal widths, as the shaders cut them), K = 4 (the
    unrolled sum) and others, clamped light at both ends; the alpha bytes are left alone."""
    from viewer.render import sunvis_cpu

    rng = np.random.default_rng(k * 100 + w)
    codes = rng.integers(0, 256, (k, h, w * 3), dtype=np.uint8)
    sky = rng.random((h, w), dtype=np.float32)
    table = rng.normal(0.0, 0.6, (tiles * tiles, k + 1)).astype(np.float32)
    table[:, k] = rng.uniform(-20, 200, tiles * tiles)
    lo = np.asarray([0.01, -0.02, 0.0], np.float32)
    step = np.asarray([1.0, 0.8, 1.2], np.float32) / 255
    sky_rgb = np.asarray([0.3, 0.35, 0.5], np.float32)
    out = np.full((h, w * 4), 7, np.uint8)
    scratch = np.zeros((4, w * 3), np.float32)
    for row0 in range(0, h, 5):
        sunvis_cpu.smooth_rows(codes, sky, table, tiles, lo, step, sky_rgb, row0, min(h, row0 + 5), out, scratch)
    got = out.reshape(h, w, 4)
    want = sunvis_cpu.smooth_reference(codes, sky, table, tiles, lo, step, sky_rgb).astype(int)
    assert np.abs(got[..., :3].astype(int) - want).max() <= 1
    assert (got[..., :3] != want).mean() < 0.02
    assert np.all(got[..., 3] == 7)
    assert (want == 0).any() and (want == 255).any()  # both clamps reached


def test_a_cached_encoding_is_served_without_reading_the_bake_again(tmp_path, monkeypatch):
    """Serving a cached sunvis encoding needs only the bake's sample count: once the samples are
    dropped they stay out of memory (reading them back brought the whole bake file in, about 440 MB
    on thesis-room at 1024^2)."""
    from viewer.bake import BakeSettings
    from viewer.pipeline import load_view_data

    monkeypatch.setenv("DYNLIGHT_CACHE_DIR", str(tmp_path))
    settings = BakeSettings(resolution=32, samples=4, sky_rays=4, bounces=0)
    first = load_view_data("thesis-room", settings, keep=4, quantizer="affine8", progress=False)
    first.encoding("sunvis")  # encoded and cached
    data = load_view_data("thesis-room", settings, keep=4, quantizer="affine8", progress=False)
    assert data.drop_samples()

    def read_back():
        raise AssertionError("the bake was read back")

    data.bake._reload = read_back
    meta, arrays = data.encoding("sunvis")
    assert meta["N"] == 4 and arrays["rest_coeffs"].shape[0] == meta["K"]


def test_no_dark_line_where_the_samples_are_clipped():
    """The Cornell box's short box top: its lamp and the sun overexpose it (every sample clipped at
    code 255) while the tall box's shadow moves across it. A clipped sample only bounds the rest
    from below; coded as 1 - analytic, the rest held the shadow's edge, and between samples, where
    V_sun had moved on, the sum fell below 1 along a moving line. The truth (the same bake at 4 x the
    rate) is clipped there at every phase, so sunvis must be too."""
    from viewer.bake import BakeSettings, bake
    from viewer.scene import load_scene
    from tests.conftest import ROOT

    scene = load_scene(str(ROOT / "assets" / "levels" / "cornell-box" / "CornellBox.glb"), warn=lambda line: None)
    n, factor = 16, 4
    base = bake(scene, BakeSettings(resolution=64, samples=n, bounces=0), progress=False)
    truth = bake(scene, BakeSettings(resolution=64, samples=n * factor, bounces=0), progress=False)
    decoded = _decoded(base)
    covered = base.arrays["mask"].reshape(-1).astype(bool)
    samples = base.arrays["samples"].reshape(n, -1, 3)
    clipped_at = samples.min(axis=2) == 255  # (N, T) clipped in every channel
    assert clipped_at[:, covered].mean() > 0.05  # the premise: a good share of the box is overexposed
    dark = 0
    for j in range(n * factor):
        if j % factor == 0:
            continue
        i = j // factor
        # clipped at both neighbouring samples and in the truth between them
        held = covered & clipped_at[i] & clipped_at[(i + 1) % n] & (truth.arrays["samples"][j].reshape(-1, 3).min(axis=1) == 255)
        out = decoded.expand(j / (n * factor)).reshape(-1, 3)
        dark += int((held & (out.min(axis=1) < 235)).sum())
    assert dark == 0
    for i in range(n):  # and at the bake's own phases it still gives the samples back
        out = decoded.expand(i / n).reshape(-1, 3)
        assert np.abs(out[covered] - samples[i][covered]).max() < 16
