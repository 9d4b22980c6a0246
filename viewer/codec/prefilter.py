"""Prefilters applied to the coefficient layers before quantization.

The thesis blurs each rebuilt lightmap with a 5x5 box (all weights 1/25) to hide the wavy
pattern of its quantized IDCT. Blur and IDCT are both linear, so blurring the K coefficient
layers once gives the same picture with no runtime cost: IDCT(blur(C)) = blur(IDCT(C)).

The box runs over the dilated atlas with clamp-to-edge borders, like a shader's 25 texel
fetches; the atlas padding keeps a 5x5 window of any chart texel inside its own chart
(tests/test_atlas_gbuffer.py). Afterwards the unused texels are dilated again from the
nearest covered texel, so that bilinear fetches at chart borders stay inside the chart.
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


def apply_prefilter(name: str, layers: np.ndarray, mask: np.ndarray) -> np.ndarray:
    if name == "none":
        return layers
    if name == "blur5":
        blurred = box_blur(layers)
        nearest = nearest_covered(mask)
        k, h, w, c = blurred.shape
        return blurred.reshape(k, h * w, c)[:, nearest].reshape(k, h, w, c)
    raise ValueError(f"unknown prefilter {name!r}: use one of {', '.join(PREFILTERS)}")
