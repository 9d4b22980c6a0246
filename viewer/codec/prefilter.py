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
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from viewer.bake.dilate import nearest_covered

BLUR_SIZE = 5  # texels, the thesis's kernel

PREFILTERS = ("none", "blur5")


def box_blur(layers: np.ndarray, size: int = BLUR_SIZE) -> np.ndarray:
    """size x size box blur of each (H, W) plane of (K, H, W, C) float32 layers, clamp-to-edge."""
    return ndimage.uniform_filter(layers.astype(np.float32, copy=False), size=(1, size, size, 1), mode="nearest")


def chart_box_blur(layers: np.ndarray, chart: np.ndarray, size: int = BLUR_SIZE) -> np.ndarray:
    """size x size box blur of (K, H, W, C) layers within charts: each texel averages the texels of
    its window whose ``chart`` (H, W) label equals its own (texels outside the image never count).

    Texels whose whole window lies in their chart get the plain box (fast, separable); only those
    near a chart border are summed tap by tap.
    """
    layers = layers.astype(np.float32, copy=False)
    k, h, w, c = layers.shape
    r = size // 2
    out = box_blur(layers, size)
    lo = ndimage.minimum_filter(chart, size=size, mode="constant", cval=np.iinfo(np.int32).min)
    hi = ndimage.maximum_filter(chart, size=size, mode="constant", cval=np.iinfo(np.int32).max)
    border = np.flatnonzero((lo != chart) | (hi != chart))  # windows that hold another chart or the edge
    if not len(border):
        return out
    y, x = border // w, border % w
    label = chart.reshape(-1)[border]
    flat = layers.reshape(k, h * w, c)
    total = np.zeros((k, len(border), c), dtype=np.float64)
    count = np.zeros(len(border), dtype=np.float64)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            yy, xx = y + dy, x + dx
            inside = (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w)
            tap = np.clip(yy, 0, h - 1) * w + np.clip(xx, 0, w - 1)
            same = inside & (chart.reshape(-1)[tap] == label)
            total += flat[:, tap] * same[None, :, None]
            count += same
    out.reshape(k, h * w, c)[:, border] = (total / count[None, :, None]).astype(np.float32)
    return out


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
