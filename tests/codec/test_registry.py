"""The temporal-codec interface: every codec against the truth between samples,
its versions in files and the cache, the bad inputs; the quality report's ringing and worst-phase
columns (item 4) on made-up signals."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import run_cli
from viewer import cli
from viewer.assets import write_npz
from viewer.bake.bakefile import read_bake
from viewer.codec.codecfile import decode, decoded_coeffs, encode, encode_bake, expand, read_coeffs, read_encoded
from viewer.codec.codecs.lerp import LerpCodec
from viewer.codec.registry import CODECS, DEFAULT_CODEC, get_codec
from viewer.errors import UserError
from viewer.quality import Method, evaluate, method_from_row, ringing_texels
from viewer.codec.base import ReportRow

FACTOR = 4  # truth phases per sample
TRUTH_SAMPLES = 64  # -> N = 16 samples for the codecs


@pytest.fixture(scope="module")
def truth(tmp_path_factory):
    """thesis-room at 48^2 baked at 64 phases (direct light): every 4th lightmap is the 16-sample bake
    the codecs encode, the other three of every four lie between its samples."""
    out = tmp_path_factory.mktemp("truth") / "truth.npz"
    proc = run_cli("bake", "--resolution", "48", "--samples", TRUTH_SAMPLES, "--bounces", "0", "--quiet", "--out", out)
    assert proc.returncode == 0, proc.stderr
    meta, arrays = read_bake(out)
    n = TRUTH_SAMPLES // FACTOR
    base = dict(arrays, samples=arrays["samples"][::FACTOR], phase=arrays["phase"][::FACTOR],
                toward_sun=arrays["toward_sun"][::FACTOR])
    return meta, arrays, dict(meta, N=n), base


def between_phases(n: int):
    """Truth indices strictly between samples, the wrap interval (after sample N-1) left out."""
    j = np.arange(n * FACTOR)
    return j[(j % FACTOR != 0) & (j < (n - 1) * FACTOR)]


def rebuild(codec_name, base_meta, base, options, phases):
    meta, arrays = encode(codec_name, base_meta, base, options)
    return decode(meta, arrays).expand(phases), meta, arrays


def test_the_registry_holds_every_codec_with_names_and_versions():
    from viewer.codec.registry import CODEC_MODULES

    assert list(CODECS) == ["nearest", "lerp", "dct", "pca", "sunvis"] == list(CODEC_MODULES)
    assert DEFAULT_CODEC == "dct"
    assert {name: codec.rule for name, codec in CODECS.items()} == {
        "nearest": "linear", "lerp": "linear", "dct": "linear", "pca": "per-texel", "sunvis": "per-texel"}
    for name, codec in CODECS.items():
        assert codec.name == name and get_codec(name) is codec
        assert codec.name and isinstance(codec.version, int) and codec.version >= 1
        assert codec.rule in ("linear", "per-texel") and "samples" in codec.needs
    with pytest.raises(UserError, match="unknown codec 'jpeg'"):
        get_codec("jpeg")


def test_nearest_and_lerp_between_samples_follow_their_rules_exactly(truth):
    meta, arrays, base_meta, base = truth
    n = base_meta["N"]
    samples = arrays["samples"].astype(np.float32)
    j = between_phases(n)
    phases = j / (n * FACTOR)
    got, _, _ = rebuild("nearest", base_meta, base, {}, phases)
    nearest = (np.floor(j / FACTOR + 0.5).astype(int) % n) * FACTOR
    assert np.array_equal(got, samples[nearest])
    got, _, _ = rebuild("lerp", base_meta, base, {}, phases)
    i0, t = j // FACTOR, (j % FACTOR / FACTOR).astype(np.float32)[:, None, None, None]
    expected = samples[i0 * FACTOR] * (1 - t) + samples[(i0 + 1) * FACTOR] * t
    assert np.abs(got - expected).max() <= 1e-3
    # lerp-N/4: keyframes every 4th sample, its own phase grid
    got, meta4, _ = rebuild("lerp", base_meta, base, {"K": n // 4}, phases)
    assert meta4["K"] == n // 4
    x = j / (4 * FACTOR)
    k0, t = np.floor(x).astype(int), (x - np.floor(x)).astype(np.float32)[:, None, None, None]
    expected = samples[k0 * 4 * FACTOR] * (1 - t) + samples[((k0 + 1) % (n // 4)) * 4 * FACTOR] * t
    assert np.abs(got - expected).max() <= 1e-3


def _between_mse(got, truth_samples, j, mask):
    return float(((got - truth_samples[j].astype(np.float32))[:, mask] ** 2).mean())


def test_every_codec_against_the_truth_between_samples(truth):
    """Between samples the truth was never seen by a codec. Interpolating beats holding the nearest
    sample; the DCT with every coefficient interpolates about as well as lerp (its error is the
    light's own curvature, not the codec's); fewer coefficients or keyframes lose, in order. A codec
    rebuilding at the wrong phase (half a sample off) loses most of that."""
    meta, arrays, base_meta, base = truth
    n, mask = base_meta["N"], arrays["mask"]
    j = between_phases(n)
    phases = j / (n * FACTOR)
    mse = {}
    for name, codec, options in [("nearest", "nearest", {}), ("lerp", "lerp", {}), ("lerp-4", "lerp", {"K": n // 4}),
                                 ("dct-N", "dct", {"K": n, "quantizer": "float16"}),
                                 ("dct-N/2", "dct", {"K": n // 2, "quantizer": "float16"}),
                                 ("dct-N/2 affine8", "dct", {"K": n // 2}),
                                 ("dct-N/4", "dct", {"K": n // 4, "quantizer": "float16"})]:
        got, _, _ = rebuild(codec, base_meta, base, options, phases)
        mse[name] = _between_mse(got, arrays["samples"], j, mask)
        if name == "dct-N":
            off, _, _ = rebuild(codec, base_meta, base, options, phases + 0.5 / n)
            mse["dct-N, half a sample late"] = _between_mse(off, arrays["samples"], j, mask)
    psnr = {k: 10 * np.log10(255 ** 2 / v) for k, v in mse.items()}
    assert psnr["lerp"] > psnr["nearest"] + 3
    assert abs(psnr["dct-N"] - psnr["lerp"]) < 2 and psnr["dct-N"] > psnr["nearest"] + 2
    assert psnr["dct-N"] > psnr["dct-N/2"] > psnr["dct-N/4"]
    assert psnr["dct-N/2"] > psnr["dct-N/2 affine8"] > psnr["dct-N/2"] - 1  # the quantizer costs a little
    assert psnr["lerp"] > psnr["lerp-4"] + 3
    assert psnr["dct-N"] > psnr["dct-N, half a sample late"] + 3


def test_the_dct_codec_is_the_thesis_dct_unchanged(small_bake, tmp_path):
    """encode_bake (the viewer's, and the golden images') is the dct codec; its reference decode is
    the DCT's expand bit for bit, and `dynlight expand` writes the same image as before."""
    meta, arrays = small_bake
    for quant, prefilter in (("thesis", "blur5"), ("affine8", "none"), ("float16", "blur5")):
        cmeta, carrays = encode_bake(meta, arrays, 8, quant, prefilter)
        gmeta, garrays = encode("dct", meta, arrays, {"K": 8, "quantizer": quant, "prefilter": prefilter})
        assert cmeta == gmeta and cmeta["codec"] == "dct" and cmeta["codec_version"] == get_codec("dct").version
        assert all(np.array_equal(carrays[k], garrays[k]) for k in carrays)
        for phase in (0.0, 0.3718, np.array([0.1, 0.55, 0.97])):
            assert np.array_equal(decode(cmeta, carrays).expand(phase), expand(cmeta, decoded_coeffs(cmeta, carrays), phase))


def test_restrict_is_the_same_light_on_fewer_texels(truth):
    meta, arrays, base_meta, base = truth
    texels = np.flatnonzero(arrays["mask"].reshape(-1))[::7]
    phases = np.array([0.02, 0.4, 0.93])
    for name, options in (("nearest", {}), ("lerp", {"K": 4}), ("dct", {"K": 8})):
        cmeta, carrays = encode(name, base_meta, base, options)
        d = decode(cmeta, carrays)
        full = d.expand(phases)
        assert full.shape == (3, 48, 48, 3) and d.expand(0.4).shape == (48, 48, 3)
        assert np.allclose(d.restrict(texels).expand(phases), full.reshape(3, -1, 3)[:, texels], atol=1e-4)


# --- files: codec and version ---------------------------------------------------------------

def one_line_error(proc, text):
    lines = proc.stderr.strip().splitlines()
    return proc.returncode == 2 and len(lines) == 1 and text in lines[0]


def test_encode_codec_cli_writes_each_codec_and_expand_rebuilds_it(small_bake_path, tmp_path):
    _, barrays = read_bake(small_bake_path)
    for codec, extra in (("lerp", ["--coeffs", "8"]), ("nearest", []), ("dct", ["--coeffs", "16", "--quant", "float16"])):
        out = tmp_path / f"{codec}.npz"
        proc = run_cli("encode", small_bake_path, "--codec", codec, *extra, "--quiet", "--out", out)
        assert proc.returncode == 0, proc.stderr
        meta, arrays = read_encoded(out, codec=codec)
        assert meta["codec"] == codec and meta["codec_version"] == CODECS[codec].version
        assert meta["transform"] == CODECS[codec].transform and meta["N"] == 16
        npy = tmp_path / f"{codec}.npy"
        assert run_cli("expand", out, "--codec", codec, "--phase", "0.25", "--out", npy).returncode == 0
        image = np.load(npy, allow_pickle=False)
        sample = barrays["samples"][4].astype(np.float32)  # phase 0.25 of 16 samples: keyframe 2 of lerp's 8
        # keyframes are the samples themselves; the DCT with every coefficient in float16 within a code
        assert np.abs(image - sample)[barrays["mask"]].max() <= (1.0 if codec == "dct" else 0.0)
    meta, arrays = read_encoded(tmp_path / "lerp.npz")
    assert meta["K"] == 8 and arrays["coeffs"].dtype == np.uint8 and meta["quantizer"] == "uint8"


def test_the_default_codec_is_the_dct_as_before(small_bake_path, tmp_path):
    out = tmp_path / "c.npz"
    assert run_cli("encode", small_bake_path, "--coeffs", "8", "--quiet", "--out", out).returncode == 0
    meta, _ = read_encoded(out, codec="dct")
    assert (meta["K"], meta["quantizer"], meta["prefilter"], meta["transform"]) == (8, "affine8", "none", "dct2-ortho")


@pytest.mark.parametrize("change, text", [
    (lambda m: m.update(codec_version=m["codec_version"] + 1), "version 2 of codec 'dct'; this dynlight's is version 1"),
    (lambda m: m.pop("codec_version"), "version None of codec 'dct'"),
    (lambda m: m.pop("codec"), "records no codec"),
    (lambda m: m.update(codec="wavelet"), "codec 'wavelet', which this dynlight does not have"),
    (lambda m: m.update(codec="lerp"), "transform"),  # a DCT file that says it is lerp's
])
def test_an_encoded_file_of_another_codec_version_is_one_line(small_bake_path, tmp_path, change, text):
    good = tmp_path / "good.npz"
    assert run_cli("encode", small_bake_path, "--coeffs", "4", "--quiet", "--out", good).returncode == 0
    meta, arrays = read_coeffs(good)
    change(meta)
    bad = tmp_path / "bad.npz"
    write_npz(bad, arrays, meta)
    out = tmp_path / "x.png"
    assert one_line_error(run_cli("expand", bad, "--phase", "0.1", "--out", out), text)
    assert not out.exists()


def test_expand_refuses_a_file_of_another_codec_than_asked(small_bake_path, tmp_path):
    coded = tmp_path / "c.npz"
    assert run_cli("encode", small_bake_path, "--codec", "lerp", "--quiet", "--out", coded).returncode == 0
    out = tmp_path / "x.png"
    assert one_line_error(run_cli("expand", coded, "--codec", "dct", "--phase", "0.1", "--out", out),
                          "made by codec 'lerp', not 'dct' as asked")
    assert one_line_error(run_cli("expand", coded, "--codec", "jpeg", "--phase", "0.1", "--out", out), "unknown codec")
    assert not out.exists()


@pytest.mark.parametrize("args, text", [
    (["--codec", "jpeg"], "unknown codec 'jpeg'"),
    (["--codec", "lerp", "--coeffs", "5"], "must divide N = 16"),
    (["--codec", "lerp", "--quant", "thesis"], "takes the quantizer uint8, not 'thesis'"),
    (["--codec", "nearest", "--prefilter", "blur5"], "takes the prefilter none, not 'blur5'"),
    (["--codec", "dct", "--quant", "uint8"], "not 'uint8'"),
    (["--codec", "dct", "--coeffs", "17"], "--coeffs must be in [1, N] = [1, 16]"),
])
def test_bad_codec_options_are_one_line_and_write_nothing(small_bake_path, tmp_path, args, text):
    out = tmp_path / "c.npz"
    assert one_line_error(run_cli("encode", small_bake_path, *args, "--out", out), text)
    assert not out.exists()


class _NeedsTransitions(LerpCodec):
    name = "needs-transitions"
    needs = ("samples", "mask", "uv", "sun_transitions")


def test_a_codec_asked_of_a_bake_without_its_keys_is_one_line_and_writes_nothing(small_bake_path, tmp_path,
                                                                                   monkeypatch, capsys):
    monkeypatch.setitem(CODECS, _NeedsTransitions.name, _NeedsTransitions())
    out = tmp_path / "c.npz"
    assert cli.main(["encode", str(small_bake_path), "--codec", _NeedsTransitions.name, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs bake key 'sun_transitions', which bake file" in err[0], err
    assert not out.exists() and not list(tmp_path.iterdir())
    meta, arrays = read_bake(small_bake_path)
    with pytest.raises(UserError, match="sun_transitions"):
        encode(_NeedsTransitions.name, meta, arrays)
    monkeypatch.setattr(_NeedsTransitions, "needs", ("samples", "mask", "uv", "chart"))  # a key the bake has
    assert encode(_NeedsTransitions.name, meta, arrays)[0]["codec"] == _NeedsTransitions.name


# --- the cache against a codec version change ------------------------------------------------

@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    from viewer import cache

    folder = tmp_path / "cache"
    folder.mkdir()
    monkeypatch.setenv("DYNLIGHT_CACHE_DIR", str(folder))
    monkeypatch.setattr(cache, "_in_use", set())
    return folder


def test_the_cache_encodes_again_when_the_codec_version_changes(small_bake, cache_dir, monkeypatch):
    from viewer.pipeline import cached_encoding

    meta, arrays = small_bake
    bake_path = cache_dir / "bake-small.npz"
    logs = []
    options = {"K": 8, "quantizer": "affine8", "prefilter": "none"}
    path1, m1, _ = cached_encoding(bake_path, meta, arrays, "dct", options, progress=False, log=logs.append)
    assert m1["codec_version"] == 1 and path1.exists() and "-dct-v1-k8-affine8-none" in path1.name
    path, m, _ = cached_encoding(bake_path, meta, arrays, "dct", options, progress=False, log=logs.append)
    assert (path, m) == (path1, m1) and sum("encode:" in line for line in logs) == 1  # served from the cache
    monkeypatch.setattr(CODECS["dct"], "version", 2)  # the codec's maths changed
    path2, m2, _ = cached_encoding(bake_path, meta, arrays, "dct", options, progress=False, log=logs.append)
    assert m2["codec_version"] == 2 and sum("encode:" in line for line in logs) == 2  # encoded again
    assert read_encoded(path2)[0]["codec_version"] == 2


def test_a_cache_entry_of_another_version_under_the_current_name_is_encoded_again(small_bake, cache_dir, capsys):
    """Even where the name says the current version, the meta decides: never a stale serve."""
    from viewer.pipeline import cached_encoding

    meta, arrays = small_bake
    bake_path = cache_dir / "bake-small.npz"
    options = {"K": 4, "quantizer": "float16", "prefilter": "none"}
    path, m, a = cached_encoding(bake_path, meta, arrays, "dct", options, progress=False, log=lambda s: None)
    stale = dict(m, codec_version=m["codec_version"] + 1)
    write_npz(path, dict(a, coeffs=np.zeros_like(a["coeffs"])), stale)  # other maths, other values
    path2, m2, a2 = cached_encoding(bake_path, meta, arrays, "dct", options, progress=False, log=lambda s: None)
    assert path2 == path and m2 == m and np.array_equal(a2["coeffs"], a["coeffs"])
    assert "version 2 of codec 'dct'" in capsys.readouterr().err and read_encoded(path)[0] == m


# --- the quality report's new columns ------------------------------------------------------

def _synthetic_truth(n: int, factor: int, steps: np.ndarray, lo: int = 40, hi: int = 200):
    """A made-up truth: one row of texels, each a step from ``lo`` up to ``hi`` at its own phase
    (``steps``, (T,)), sampled at n * factor phases; -> (truth (P, 1, T, 3) uint8, bake meta, base arrays)."""
    phases = np.arange(n * factor) / (n * factor)
    values = np.where(phases[:, None] >= steps[None, :], hi, lo).astype(np.uint8)  # (P, T)
    truth = np.repeat(values[:, None, :, None], 3, axis=3)
    t = len(steps)
    base = {"samples": truth[::factor], "mask": np.ones((1, t), bool), "uv": np.zeros((1, 3, 2), np.float32)}
    return truth, {"N": n}, base


def _report(codec, options, truth, base, n, factor):
    t = base["mask"].size
    method = method_from_row(get_codec(codec), ReportRow("m", options), {"N": n}, base, np.arange(t))
    geometry = {"covered": np.arange(t), "mask": base["mask"], "h": 1, "w": t}
    return evaluate(method, truth, geometry, n, factor)


def test_ringing_counts_what_leaves_the_two_samples_range_by_more_than_4_codes():
    before = np.full((1, 4, 3), 100, np.float32)
    after = np.full((1, 4, 3), 150, np.float32)
    got = np.array([[[96, 100, 100], [154, 150, 150], [95.9, 120, 120], [120, 120, 154.1]]], np.float32)
    assert ringing_texels(got, before, after).tolist() == [2]  # 4 codes out is not ringing; 4.1 is
    assert ringing_texels(got, after, before).tolist() == [2]  # either order


def test_a_step_rings_through_a_truncated_dct_and_not_through_lerp():
    n, factor = 32, 8
    rng = np.random.default_rng(3)
    steps = rng.uniform(0.1, 0.85, size=64)  # steps between samples, away from the wrap
    truth, _, base = _synthetic_truth(n, factor, steps)
    dct = _report("dct", {"K": n // 2, "quantizer": "float16"}, truth, base, n, factor)
    lerp = _report("lerp", {}, truth, base, n, factor)
    nearest = _report("nearest", {}, truth, base, n, factor)
    full = _report("dct", {"K": n, "quantizer": "float16"}, truth, base, n, factor)
    assert lerp["ringing_share"] == 0.0 and nearest["ringing_share"] == 0.0
    # K = N/2 rings on every texel over several intervals either side of its step (Gibbs: ~9 % of a
    # 160-code step, 14 codes, decaying away from it): about a third of all texels and phases (0.36)
    assert dct["ringing_share"] > 0.2
    # every coefficient rings less, but still: between samples the cosine series overshoots the step
    assert 0.05 < full["ringing_share"] < dct["ringing_share"]
    assert dct["ringing_codes"] == 4


def test_the_worst_phase_outside_the_wrap_leaves_the_wrap_out():
    """A signal that is bright at sunset and dark at sunrise: lerp's periodic blend over the wrap
    interval is its worst phase; outside the wrap its worst is elsewhere and much better."""
    n, factor = 16, 4
    truth, _, base = _synthetic_truth(n, factor, np.array([0.3, 0.52, 0.71]))
    lerp = _report("lerp", {}, truth, base, n, factor)
    wrap_start = (n - 1) / n
    assert lerp["worst"]["phase"] > wrap_start
    assert lerp["worst_nowrap"]["phase"] <= wrap_start
    assert lerp["worst_nowrap"]["psnr_db"] > lerp["worst"]["psnr_db"] + 3


def test_method_at_is_the_codecs_expand():
    n, factor = 16, 4
    truth, _, base = _synthetic_truth(n, factor, np.array([0.33]))
    method = method_from_row(get_codec("dct"), ReportRow("m", {"K": 8}), {"N": n}, base, np.arange(1))
    assert isinstance(method, Method) and method.family == "dct" and method.layers == 8
    meta, arrays = encode("dct", {"N": n}, base, {"K": 8})
    phases = np.array([0.1, 0.5])
    assert np.array_equal(method.at(phases), decode(meta, arrays).expand(phases).reshape(2, -1, 3))
