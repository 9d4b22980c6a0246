import numpy as np

from viewer.color import decode_u8, encode_u8, srgb_eotf, srgb_oetf


def test_transfer_curve_round_trips():
    x = np.linspace(0, 1, 10001)
    assert np.allclose(srgb_eotf(srgb_oetf(x)), x, atol=1e-12)
    assert srgb_oetf(0.0) == 0.0 and np.isclose(srgb_oetf(1.0), 1.0)
    assert (np.diff(srgb_oetf(x)) > 0).all()


def test_table_encoding_is_within_one_code_of_exact_rounding():
    x = np.random.default_rng(0).random(200000)
    exact = np.round(255 * srgb_oetf(x)).astype(int)
    assert np.abs(encode_u8(x).astype(int) - exact).max() <= 1
    assert encode_u8(np.array([0.0, 1.0, -0.5, 2.0])).tolist() == [0, 255, 0, 255]


def test_every_code_decodes_and_encodes_back():
    codes = np.arange(256, dtype=np.uint8)
    assert (encode_u8(decode_u8(codes).astype(np.float64)) == codes).all()
