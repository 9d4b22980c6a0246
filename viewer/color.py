"""The transfer curve of the stored samples: sRGB (IEC 61966-2-1), 8 bits.

The thesis stored its lightmaps as 8-bit BMP images from Blender, i.e. display-referred
sRGB values; dynlight does the same (``meta.encoding == "srgb8"``) so that the codec runs
over the same 0..255 values the thesis transformed. Linear light L in [0, 1] is stored as
``round(255 * srgb_oetf(L))``; the viewer decodes with :func:`srgb_eotf` before multiplying
by albedo. The GLSL copy lives in ``shaders/include/srgb.glsl``.
"""

from __future__ import annotations

import numpy as np

_LUT_SIZE = 1 << 16  # entries of the linear -> uint8 table; step 1.5e-5 keeps it exact to 1 code


def srgb_oetf(linear):
    """Linear [0, 1] -> encoded [0, 1] (float64)."""
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def srgb_eotf(encoded):
    """Encoded [0, 1] -> linear [0, 1] (float64)."""
    v = np.clip(np.asarray(encoded, dtype=np.float64), 0.0, 1.0)
    return np.where(v <= 0.04045, v / 12.92, np.power((v + 0.055) / 1.055, 2.4))


_ENCODE_LUT = np.round(255.0 * srgb_oetf((np.arange(_LUT_SIZE) + 0.5) / _LUT_SIZE)).astype(np.uint8)


ENCODE_LUT_SIZE = _LUT_SIZE


def encode_u8(linear: np.ndarray) -> np.ndarray:
    """Linear light (any shape, float) -> uint8 sRGB codes through a table (fast, exact to 1 code)."""
    index = (np.clip(linear, 0.0, 1.0) * _LUT_SIZE).astype(np.int32)
    return _ENCODE_LUT[np.minimum(index, _LUT_SIZE - 1)]


def encode_index_u8(index: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Table lookup for callers that already scaled linear light by ENCODE_LUT_SIZE.

    ``index`` integer array with values in [0, ENCODE_LUT_SIZE); the hot path of the bake.
    """
    return np.take(_ENCODE_LUT, index, out=out)


_DECODE_LUT = srgb_eotf(np.arange(256) / 255.0).astype(np.float32)


def decode_u8(codes: np.ndarray) -> np.ndarray:
    """uint8 sRGB codes -> linear light float32 (a 256-entry table)."""
    return _DECODE_LUT[np.asarray(codes, dtype=np.uint8)]
