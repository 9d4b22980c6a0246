"""The PCA codec's maths (viewer/codec/pca.py): exactness on low-rank light, the rebuild between
samples and in the wrap interval, per-tile bases, the stored bytes."""

from __future__ import annotations

import numpy as np
import pytest

from viewer.codec import dct, pca


def _two_region_samples(n=32, h=16, w=16, seed=0):
    """Left half: rank-2 light (a sunrise ramp and a shadow step at a per-texel time); right half a
    different rank-2 pair. Codes 0..255."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / n
    left = np.stack([40 + 150 * np.sin(np.pi * t), 60 * (t > 0.3)], axis=1)  # (N, 2)
    right = np.stack([30 + 100 * t, 80 * np.cos(2 * np.pi * t) ** 2], axis=1)
    a = rng.random((h, w, 3, 2)) * [1.0, 1.0]
    out = np.empty((n, h, w, 3))
    out[:, :, : w // 2] = np.einsum("nk,hwck->nhwc", left, a[:, : w // 2])
    out[:, :, w // 2:] = np.einsum("nk,hwck->nhwc", right, a[:, w // 2:])
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def test_rank_two_tiles_are_rebuilt_within_the_quantizer_step():
    """Two tiles, each holding rank-2 light: 2 layers per tile rebuild every sample to within the
    8-bit coefficients' rounding (half a step per layer) plus the 8-bit samples' own rounding."""
    s = _two_region_samples()
    mask = np.ones(s.shape[1:3], bool)
    enc = pca.fit(s, mask, layers=3, tiles=2)  # 2 x 2 tiles: each lies in one half
    bound = 0.5 * np.abs(enc["basis"].astype(np.float32)).max(axis=1) * enc["step"]  # (tiles, L)
    worst = bound.sum(axis=1).max() + 1.0  # + the samples' rounding (the rank-2 fit sees rounded codes)
    for i in range(len(s)):
        err = np.abs(pca.expand(enc, i) - s[i]).max()
        assert err <= worst, (i, err, worst)
    assert worst < 3.0


def test_per_tile_bases_beat_a_global_one_and_the_dct_with_as_many_layers():
    s = _two_region_samples()
    mask = np.ones(s.shape[1:3], bool)
    n = len(s)

    def mse_at_samples(rebuild):
        return np.mean([(rebuild(i) - s[i]) ** 2 for i in range(n)])

    tiles = pca.fit(s, mask, layers=2, tiles=2)
    glob = pca.fit(s, mask, layers=2, tiles=1)
    coeffs = dct.encode_samples(s, 2, 128.0)
    e_tiles = mse_at_samples(lambda i: pca.expand(tiles, i))
    e_glob = mse_at_samples(lambda i: pca.expand(glob, i))
    e_dct = mse_at_samples(lambda i: dct.reconstruct(coeffs, i, n) + 128.0)
    assert e_tiles < 0.25 * e_glob, (e_tiles, e_glob)
    assert e_glob < e_dct, (e_glob, e_dct)  # the best rank-2 basis of the data beats a fixed cosine pair


def test_between_samples_is_lerp_of_the_rebuilt_samples():
    s = _two_region_samples()
    enc = pca.fit(s, np.ones(s.shape[1:3], bool), layers=4, tiles=2)
    for x in (0.25, 5.5, 17.9, 30.01):
        i = int(np.floor(x))
        f = x - i
        want = (1 - f) * pca.expand(enc, i) + f * pca.expand(enc, i + 1)
        np.testing.assert_allclose(pca.expand(enc, x), want, atol=1e-3)


def test_the_wrap_interval_continues_the_last_two_samples():
    """Past the last sample the light goes on as the last two samples point (toward sunset), not
    toward sample 0 (sunrise)."""
    n = 16
    ramp = np.linspace(200, 50, n)  # light falling toward sunset
    s = np.broadcast_to(ramp[:, None, None, None], (n, 4, 4, 3)).round().astype(np.uint8).copy()
    enc = pca.fit(s, np.ones((4, 4), bool), layers=1, tiles=1)
    step = ramp[-1] - ramp[-2]
    for u in (0.25, 0.5, 0.99):
        got = pca.expand(enc, n - 1 + u)
        np.testing.assert_allclose(got, ramp[-1] + u * step, atol=1.0)
        assert np.all(got < ramp[-1])  # never blends back toward sunrise's 200


def test_uncovered_texels_do_not_shape_the_basis():
    """The basis is fitted to covered texels only: garbage in uncovered texels changes nothing
    of the covered texels' rebuild."""
    s = _two_region_samples()
    mask = np.zeros(s.shape[1:3], bool)
    mask[2:14, 2:14] = True
    noisy = s.copy()
    noisy[:, ~mask] = np.random.default_rng(3).integers(0, 256, size=noisy[:, ~mask].shape, dtype=np.uint8)
    a = pca.fit(s, mask, layers=2, tiles=2)
    b = pca.fit(noisy, mask, layers=2, tiles=2)
    for i in (0, 7, 20):
        np.testing.assert_allclose(pca.expand(a, i)[mask], pca.expand(b, i)[mask], atol=1e-3)


def test_weights_fold_the_quantizer_and_the_bias():
    """value = bias[tile] + sum_l weight[tile, l] q_l, the form the GPU expands."""
    s = _two_region_samples()
    enc = pca.fit(s, np.ones(s.shape[1:3], bool), layers=3, tiles=2)
    weight, bias = pca.weights(enc, 9.3)
    tid = pca.tile_index(16, 16, 2)
    q = enc["coeffs"].astype(np.float32)  # (L, H, W, 3)
    manual = np.einsum("lhwc,hwl->hwc", q, weight[tid]) + bias[tid][..., None]
    np.testing.assert_allclose(manual, pca.expand(enc, 9.3), atol=1e-4)


def test_stored_bytes_count_the_tables():
    s = _two_region_samples()
    enc = pca.fit(s, np.ones(s.shape[1:3], bool), layers=3, tiles=2)
    n, h, w, _ = s.shape
    layers_bytes = 3 * h * w * 3
    tables = 4 * (n * 3 * 2 + n * 2 + 3 * 4 * 2)  # basis and mean float16, offset and step float32
    assert pca.stored_bytes(enc) == layers_bytes + tables


def test_bad_layer_counts_are_refused():
    s = _two_region_samples(n=8)
    with pytest.raises(ValueError, match="1..8"):
        pca.fit(s, np.ones(s.shape[1:3], bool), layers=9)
    with pytest.raises(ValueError):
        pca.fit(s, np.ones(s.shape[1:3], bool), layers=0)


# --- the codec in files and on the GPU --------------------------------------------------------------

def test_the_pca_codec_round_trips_through_a_file_and_refuses_bad_options(small_bake, tmp_path):
    from viewer.assets import write_npz
    from viewer.codec.codecfile import encode, read_encoded
    from viewer.codec.registry import get_codec
    from viewer.errors import UserError

    meta, arrays = small_bake
    m, a = encode("pca", meta, arrays, {"K": 6})
    assert m["codec"] == "pca" and m["K"] == 6 and m["tiles"] == get_codec("pca").options(16)["tiles"]
    path = tmp_path / "enc.npz"
    write_npz(path, a, m)
    m2, a2 = read_encoded(path, codec="pca")
    codec = get_codec("pca")
    for phase in (0.0, 0.37, 0.99):
        np.testing.assert_array_equal(codec.decode(m2, a2).expand(phase), codec.decode(m, a).expand(phase))
    with pytest.raises(UserError, match="affine8"):
        codec.options(16, quantizer="thesis")
    with pytest.raises(UserError, match="prefilter"):
        codec.options(16, prefilter="blur5")
    with pytest.raises(UserError, match=r"\[1, 16\]"):
        codec.options(16, K=17)
    bad = dict(a, basis=a["basis"][:, :, :-1])
    write_npz(tmp_path / "bad.npz", bad, m)
    with pytest.raises(UserError, match="basis"):
        read_encoded(tmp_path / "bad.npz", codec="pca")


def test_the_memory_for_another_atlas_scales_the_layers_not_the_tiles(small_bake):
    from viewer.codec.codecfile import encode
    from viewer.codec.registry import get_codec

    meta, arrays = small_bake
    m, a = encode("pca", meta, arrays, {"K": 4})
    codec = get_codec("pca")
    tables = pca.stored_bytes(a) - a["coeffs"].nbytes
    assert codec.bytes_for_atlas(m, a, 1024, 1024) == 4 * 1024 * 1024 * 3 + tables
    assert codec.bytes_for_atlas(m, a, m["H"], m["W"]) == pca.stored_bytes(a)


@pytest.mark.parametrize("index", [0, 5, 9.0, 15, 16])  # 16: the keyframe at phase 1.0, past the last sample
def test_the_gpu_expansion_equals_the_python_rebuild(renderer, ctx, index):
    """The `pca` mode's keyframe (pca_expand.glsl) against the codec's reference rebuild, texel for
    texel: within one 8-bit step of the RGBA8 keyframe."""
    from viewer.render.modes import FrameState

    mode = renderer.mode("pca")
    n = renderer.data.samples
    phase = index / n
    w, h = mode.size
    mode.rebuild_rows(0, phase, 0, h, FrameState(phase=phase))
    got = np.frombuffer(mode.slots[0].read(), np.uint8).reshape(h, w, 4)[..., :3].astype(np.float32)
    meta, arrays = renderer.data.encoding("pca")
    want = pca.expand({k: arrays[k] for k in ("coeffs", "basis", "mean", "offset", "step")}, phase * n)
    want = np.clip(want, 0, 255)
    assert np.abs(got - want).max() <= 1.0, np.abs(got - want).max()
    assert want.std() > 5  # a real picture, not a blank one
