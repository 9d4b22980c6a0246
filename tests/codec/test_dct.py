"""The temporal codec against references (scipy, analytic cases)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.fft

from tests.conftest import run_cli
from viewer.assets import write_npz
from viewer.bake.bakefile import read_bake
from viewer.codec import QUANTIZERS, THESIS_Q, forward, reconstruct, sigmoid, weights
from viewer.codec.codecfile import decoded_coeffs, encode_bake, expand, read_coeffs
from viewer.codec.prefilter import apply_prefilter, chart_box_blur
from viewer.codec.sigmoid import contrast_a
from viewer.light import hour

RNG = np.random.default_rng(7)


def test_forward_equals_scipy():
    x = RNG.normal(size=(128, 5, 3)).astype(np.float32)
    ref = scipy.fft.dct(x.astype(np.float64), type=2, norm="ortho", axis=0)
    assert np.allclose(forward(x), ref, atol=1e-4)
    assert np.allclose(forward(x, 32), ref[:32], atol=1e-4)


def test_weights_are_the_orthonormal_dct3_basis():
    n = 16
    w = weights(np.arange(n), n, n)  # (n, n): row = sample index
    assert np.allclose(w @ w.T, np.eye(n), atol=1e-12)  # orthonormal
    assert np.allclose(w[:, 0], np.sqrt(1 / n))


def test_reconstruction_at_integers_is_the_inverse_dct():
    x = RNG.normal(size=(64, 7)).astype(np.float32)
    c = forward(x)
    assert np.allclose(reconstruct(c, np.arange(64), 64), x, atol=1e-4)
    k = 20
    ref = scipy.fft.idct(np.concatenate([c[:k], np.zeros((64 - k, 7), np.float32)]), type=2, norm="ortho", axis=0)
    assert np.allclose(reconstruct(c[:k], np.arange(64), 64), ref, atol=1e-4)
    assert np.allclose(reconstruct(c, 10.0, 64), x[10], atol=1e-4)


def test_half_integer_index_lies_between_neighbours_for_a_smooth_signal():
    n = 128
    t = np.arange(n)
    signal = (120 + 60 * np.tanh((t - 50) / 25.0) + 0.002 * t ** 2)[:, None].astype(np.float32)
    c = forward(signal)
    for i in range(0, n - 1, 7):
        mid = float(reconstruct(c, i + 0.5, n)[0])
        lo, hi = sorted((signal[i, 0], signal[i + 1, 0]))
        assert lo - 1e-3 <= mid <= hi + 1e-3


def test_float16_with_k_equal_n_rebuilds_within_one_code(small_bake):
    meta, arrays = small_bake
    cmeta, carrays = encode_bake(meta, arrays, keep=meta["N"], quantizer="float16")
    c = decoded_coeffs(cmeta, carrays)
    rebuilt = expand(cmeta, c, arrays["phase"].astype(np.float64))
    assert np.abs(rebuilt - arrays["samples"].astype(np.float32)).max() <= 1.0


def test_thesis_table_in_zigzag_order():
    assert THESIS_Q[:7].tolist() == [52, 55, 63, 62, 59, 61, 66]
    assert len(THESIS_Q) == 64 and THESIS_Q[-1] == 94


@pytest.mark.parametrize("name", list(QUANTIZERS))
def test_quantizers_keep_their_error_bound(name):
    k = 24
    coeffs = (RNG.normal(size=(k, 16, 16, 3)) * np.linspace(900, 20, k)[:, None, None, None]).astype(np.float32)
    if name == "thesis":  # keep inside the signed byte's range
        coeffs = np.clip(coeffs, -127 * THESIS_Q[:k, None, None, None], 127 * THESIS_Q[:k, None, None, None])
    if name == "uint8":  # sample codes: inside 0..255
        coeffs = np.clip(coeffs / 8 + 127.5, 0, 255)
    q = QUANTIZERS[name]
    stored = q.encode(coeffs)
    assert stored["coeffs"].dtype == q.dtype
    err = np.abs(q.decode(stored) - coeffs).max(axis=(1, 2))  # (k, 3)
    bound = q.error_bound(stored)
    assert (err <= bound + 1e-6).all()
    assert (err > 0).any()  # it really quantizes


def test_affine8_beats_thesis_on_real_coefficients(small_bake):
    meta, arrays = small_bake
    errors = {}
    for name in ("thesis", "affine8"):
        cmeta, carrays = encode_bake(meta, arrays, keep=16, quantizer=name)
        exact_meta, exact = encode_bake(meta, arrays, keep=16, quantizer="float16")
        errors[name] = np.abs(decoded_coeffs(cmeta, carrays) - decoded_coeffs(exact_meta, exact)).mean()
    assert errors["affine8"] < errors["thesis"] / 4


def test_sigmoid_fixed_points_and_shape():
    for curve in ("monotone", "thesis"):
        for t in np.linspace(6, 18, 49):
            assert sigmoid(0.0, t, curve) == 0.0
            assert sigmoid(0.5, t, curve) == pytest.approx(0.5)
            assert sigmoid(1.0, t, curve) == pytest.approx(1.0)
        x = np.linspace(0, 1, 101)
        assert sigmoid(0.75, 12.0, curve) > 0.75 and sigmoid(0.25, 12.0, curve) < 0.25  # more contrast at noon
        assert sigmoid(0.75, 6.0, curve) < 0.75 and sigmoid(0.25, 6.0, curve) > 0.25  # less at the ends of the day
        assert np.allclose(sigmoid(x, 9.0, curve), sigmoid(x, 15.0, curve))  # symmetric about noon
    assert hour(0.5) == 12.0


def test_sigmoid_equals_the_thesis_cubic_with_corrected_b():
    for t in (6.0, 8.5, 12.0, 17.0):
        a = contrast_a(t, "thesis")
        x = np.linspace(0.2, 0.8, 13)  # where no clipping happens
        cubic = a * x ** 3 + (-1.5 * a) * x ** 2 + (a / 2 + 1) * x
        assert np.allclose(sigmoid(x, t, "thesis"), np.clip(cubic, 0, 1))


def test_the_default_curve_is_the_monotone_one_and_equals_the_thesis_where_it_is_monotonic():
    x = np.linspace(0, 1, 257)
    assert np.array_equal(sigmoid(x, 12.0), sigmoid(x, 12.0, "monotone"))
    assert contrast_a(12.0, "thesis") == pytest.approx(-4.8, abs=0.02) and contrast_a(12.0) == -2.0
    for t in (6.0, 8.0, 10.0, 14.0, 18.0):  # a(t) within [-2, 4]: the two curves are the same
        assert -2.0 <= contrast_a(t, "thesis") <= 4.0
        assert np.array_equal(sigmoid(x, t, "monotone"), sigmoid(x, t, "thesis"))
    with pytest.raises(ValueError):
        sigmoid(x, 12.0, "on")


def test_sigmoid_monotonicity_every_minute_of_the_day():
    x = np.linspace(0, 1, 2001)
    for t in np.arange(6 * 60, 18 * 60 + 1) / 60.0:  # every minute from 6:00 to 18:00
        y = sigmoid(x, t, "monotone")
        # strictly increasing: no two values crushed together, no dip clipped away
        assert (np.diff(y) > 0).all(), t
        assert (sigmoid(x, t, "thesis")[1:] >= sigmoid(x, t, "thesis")[:-1]).all(), t  # clipping: non-decreasing
    # the thesis's curve at noon is not monotonic: its cubic dips below black and comes back
    # (clipped: every x up to ~0.23 is crushed to 0) and rises above white and comes back
    thesis_noon = sigmoid(x, 12.0, "thesis")
    crushed = x[(thesis_noon == 0.0)]
    assert crushed.max() == pytest.approx(0.23, abs=0.01)
    assert (x[thesis_noon == 1.0].min() == pytest.approx(0.77, abs=0.01))
    assert (sigmoid(x[1:], 12.0, "monotone") > 0).all()
    # the unclipped cubic (the same a(t), no clip) shows the dip: f(0.1) < 0 = f(0)
    a = contrast_a(12.0, "thesis")
    assert 0.1 + a * 0.1 * (0.1 - 0.5) * (0.1 - 1.0) < 0.0
    # where the thesis's cubic is not monotonic: a(t) < -2, between about 10:29 and 13:31
    hours = np.arange(6 * 60, 18 * 60 + 1) / 60.0
    bad = [t for t in hours if contrast_a(t, "thesis") < -2.0]
    assert min(bad) == pytest.approx(10 + 29 / 60, abs=1 / 60) and max(bad) == pytest.approx(13 + 31 / 60, abs=1 / 60)


def test_blur_prefilter_commutes_with_the_idct(small_bake):
    meta, arrays = small_bake
    exact_meta, exact = encode_bake(meta, arrays, keep=8, quantizer="float16")
    blur_meta, blurred = encode_bake(meta, arrays, keep=8, quantizer="float16", prefilter="blur5")
    c, cb = decoded_coeffs(exact_meta, exact), decoded_coeffs(blur_meta, blurred)
    mask = arrays["mask"]
    for phase in (0.2, 0.37):
        runtime = chart_box_blur(expand(exact_meta, c, phase)[None] - 128.0, arrays["chart"])[0] + 128.0
        pre = expand(blur_meta, cb, phase)
        # equal on covered texels (up to float16 and clipping at 0/255)
        assert np.abs(runtime[mask] - pre[mask]).max() < 0.6
    # and the prefilter really blurs
    assert np.abs(cb - c).max() > 1.0
    assert apply_prefilter("none", c, mask) is c


def test_chart_blur_never_mixes_charts_and_is_the_box_inside_them():
    rng = np.random.default_rng(5)
    chart = np.zeros((20, 24), np.int32)
    chart[:, 12:] = 1  # two charts side by side, no gap
    chart[3:6, 3:6] = 2
    layers = rng.normal(size=(2, 20, 24, 3)).astype(np.float32)
    layers[:, :, 12:] += 100.0  # chart 1 is far brighter
    out = chart_box_blur(layers, chart)
    assert out[:, :, :12].max() < 50 and out[:, :, 12:].min() > 50  # nothing crosses the seam
    # deep inside chart 0 (5x5 window all chart 0): the plain 5x5 box
    assert np.allclose(out[:, 10, 8], layers[:, 8:13, 6:11].mean(axis=(1, 2)), atol=1e-5)
    # at an image corner of chart 0: the mean of the 3x3 of the window that lies in the image
    assert np.allclose(out[:, 0, 0], layers[:, 0:3, 0:3].mean(axis=(1, 2)), atol=1e-5)
    # a texel of chart 2 averages chart 2 only (the 3x3 block)
    assert np.allclose(out[:, 4, 4], layers[:, 3:6, 3:6].mean(axis=(1, 2)), atol=1e-5)
    # a constant stays constant within each chart
    flat = np.where(chart[None, :, :, None] == 1, 7.0, -3.0).astype(np.float32).repeat(3, axis=3)
    assert np.allclose(chart_box_blur(flat, chart), flat)


def test_encode_and_expand_cli(small_bake_path, tmp_path):
    coded = tmp_path / "c.npz"
    proc = run_cli("encode", small_bake_path, "--coeffs", "8", "--quant", "affine8", "--quiet", "--out", coded)
    assert proc.returncode == 0, proc.stderr
    meta, arrays = read_coeffs(coded)
    assert meta["K"] == 8 and meta["quantizer"] == "affine8" and arrays["coeffs"].shape[0] == 8
    npy, png = tmp_path / "e.npy", tmp_path / "e.png"
    assert run_cli("expand", coded, "--phase", "0.25", "--out", npy).returncode == 0
    assert run_cli("expand", coded, "--phase", "0.25", "--out", png).returncode == 0
    image = np.load(npy, allow_pickle=False)
    assert image.dtype == np.float32 and image.shape == arrays["coeffs"].shape[1:]
    bmeta, barrays = read_bake(small_bake_path)
    sample = barrays["samples"][4].astype(np.float32)  # phase 0.25 of 16 samples
    m = barrays["mask"]
    assert np.abs(image[m] - sample[m]).mean() < 6.0
    from PIL import Image
    assert np.abs(np.asarray(Image.open(png)).astype(np.float32) - image).max() <= 0.5 + 1e-4


def one_line_error(proc, text):
    lines = proc.stderr.strip().splitlines()
    return proc.returncode == 2 and len(lines) == 1 and text in lines[0]


def test_bad_encode_and_expand_input(small_bake_path, tmp_path):
    out = tmp_path / "c.npz"
    assert one_line_error(run_cli("encode", small_bake_path, "--coeffs", "99", "--out", out), "--coeffs")
    assert one_line_error(run_cli("encode", small_bake_path, "--quant", "jpeg", "--out", out), "quantizer")
    assert one_line_error(run_cli("encode", small_bake_path, "--prefilter", "blur9", "--out", out), "prefilter")
    assert one_line_error(run_cli("encode", tmp_path / "nothing.npz", "--out", out), "not found")
    assert not out.exists()
    # a bake file is not an encoded file
    assert one_line_error(run_cli("expand", small_bake_path, "--phase", "0.1", "--out", tmp_path / "x.png"), "format")
    good = tmp_path / "good.npz"
    assert run_cli("encode", small_bake_path, "--coeffs", "4", "--quiet", "--out", good).returncode == 0
    assert one_line_error(run_cli("expand", good, "--phase", "1.5", "--out", tmp_path / "x.png"), "--phase")
    assert one_line_error(run_cli("expand", good, "--phase", "0.5", "--out", tmp_path / "x.jpg"), ".png or .npy")


@pytest.mark.parametrize("change, text", [
    (lambda m, a: m.update(K=m["N"] + 1), "K ="),
    (lambda m, a: a.update(coeffs=a["coeffs"][:, :-1]), "meta says"),
    (lambda m, a: a.update(coeffs=a["coeffs"][:2]), "shape"),
    (lambda m, a: a.pop("scale"), "scale"),
    (lambda m, a: a.update(coeffs=a["coeffs"].astype(np.float16)), "uint8"),
    (lambda m, a: m.update(quantizer="mp3"), "quantizer"),
    (lambda m, a: m.update(format="dynlight-bake"), "format"),
    (lambda m, a: m.pop("center"), "center"),
    (lambda m, a: m.update(prefilter="blur9"), "prefilter"),
    (lambda m, a: a.pop("uv"), "uv"),
])
def test_corrupt_or_mismatched_coeff_files(small_bake_path, tmp_path, change, text):
    good = tmp_path / "good.npz"
    assert run_cli("encode", small_bake_path, "--coeffs", "4", "--quiet", "--out", good).returncode == 0
    meta, arrays = read_coeffs(good)
    change(meta, arrays)
    bad = tmp_path / "bad.npz"
    write_npz(bad, arrays, meta)
    assert one_line_error(run_cli("expand", bad, "--phase", "0.1", "--out", tmp_path / "x.png"), text)


def test_non_finite_float16_coefficients_are_refused(small_bake_path, tmp_path):
    good = tmp_path / "good.npz"
    assert run_cli("encode", small_bake_path, "--coeffs", "4", "--quant", "float16", "--quiet", "--out", good).returncode == 0
    meta, arrays = read_coeffs(good)
    arrays["coeffs"][0, 0, 0, 0] = np.nan
    bad = tmp_path / "bad.npz"
    write_npz(bad, arrays, meta)
    assert one_line_error(run_cli("expand", bad, "--phase", "0.1", "--out", tmp_path / "x.png"), "non-finite")


def test_chart_blur_against_brute_force():
    rng = np.random.default_rng(11)
    chart = rng.integers(0, 4, size=(13, 17)).astype(np.int32)  # many small charts, as in a level
    layers = rng.normal(size=(3, 13, 17, 3)).astype(np.float32)
    out = chart_box_blur(layers, chart)
    for y in range(13):
        for x in range(17):
            ys, xs = slice(max(0, y - 2), y + 3), slice(max(0, x - 2), x + 3)
            same = chart[ys, xs] == chart[y, x]
            expected = layers[:, ys, xs][:, same].mean(axis=1)
            assert np.allclose(out[:, y, x], expected, atol=1e-5), (y, x)
