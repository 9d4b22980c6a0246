"""Prefilters applied to the coefficient layers before quantization.

The thesis blurs each rebuilt lightmap with a 5x5 box (all weights 1/25) to hide the wavy
pattern of its quantized IDCT. Blur and IDCT are both linear, so blurring the K coefficient
layers once gives the same picture with no runtime cost: IDCT(blur(C)) = blur(IDCT(C)).

The box runs within each atlas chart: a texel averages the texels of its 5x5 window that belong
to its own chart (the bake's ``chart`` image, dilated like the samples), so light never bleeds
between charts that lie side by side in the atlas, whatever the padding between them. Bakes
without a ``chart`` image (made elsewhere) get the plain box over the dilated atlas with
clamp-to-edge borders, as a shader's 25 texel fetches would read. Afterwards the unused texels
are dilated again from the nearest covered texel, so that bilinear fetches at chart borders
stay inside the chart.

A change here changes the encodings of every codec with a prefilter: bump their versions
(viewer/codec/base.py), or caches serve encodings of the old maths.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from viewer.dilate import nearest_covered

BLUR_SIZE = 5  # texels, the thesis's kernel

PREFILTERS = ("none", "blur5")
LAYERS_AT_ONCE = 8  # coefficient layers corrected together (bounds the temporaries)


def box_blur(layers: np.ndarray, size: int = BLUR_SIZE) -> np.ndarray:
    """size x size box blur of each (H, W) plane of (K, H, W, C) float32 layers, clamp-to-edge."""
    return ndimage.uniform_filter(layers.astype(np.float32, copy=False), size=(1, size, size, 1), mode="nearest")


def chart_box_blur(layers: np.ndarray, chart: np.ndarray, size: int = BLUR_SIZE) -> np.ndarray:
    """size x size box blur of (K, H, W, C) layers within charts: each texel averages the texels of
    its window whose ``chart`` (H, W) label equals its own (texels outside the image never count).

    The window's sum over the whole image (separable, fast) minus the taps that fall in another
    chart: few where charts are large (thesis-room: under 1 % of all taps), a fifth of them in a
    level cut into 10,000 charts.
    """
    layers = layers.astype(np.float32, copy=False)
    k, h, w, c = layers.shape
    r = size // 2
    total = ndimage.uniform_filter(layers, size=(1, size, size, 1), mode="constant", cval=0.0) * np.float32(size * size)
    yy, xx = np.mgrid[0:h, 0:w]
    count = np.full((h, w), float(size * size), dtype=np.float32)
    flat_chart = chart.reshape(-1)
    flat, out = layers.reshape(k, h * w, c), total.reshape(k, h * w, c)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            inside = (yy + dy >= 0) & (yy + dy < h) & (xx + dx >= 0) & (xx + dx < w)
            count -= ~inside  # taps outside the image: zeros in the sum already
            t = np.flatnonzero(inside.reshape(-1))
            t = t[flat_chart[t + dy * w + dx] != flat_chart[t]]  # taps in another chart
            if not len(t):
                continue
            count.reshape(-1)[t] -= 1
            for k0 in range(0, k, LAYERS_AT_ONCE):  # bounded temporaries
                out[k0:k0 + LAYERS_AT_ONCE, t] -= flat[k0:k0 + LAYERS_AT_ONCE, t + dy * w + dx]
    total /= count[None, :, :, None]
    return total


def apply_prefilter(name: str, layers: np.ndarray, mask: np.ndarray, chart: np.ndarray | None = None) -> np.ndarray:
    """``layers`` (K, H, W, C) after the prefilter ``name``; ``chart`` (H, W) int32 the bake's chart
    image (None: the plain box over the whole atlas)."""
    if name == "none":
        return layers
    if name == "blur5":
        blurred = box_blur(layers) if chart is None else chart_box_blur(layers, chart)
        nearest = nearest_covered(mask)
        k, h, w, c = blurred.shape
        return blurred.reshape(k, h * w, c)[:, nearest].reshape(k, h, w, c)
    raise ValueError(f"unknown prefilter {name!r}: use one of {', '.join(PREFILTERS)}")
