"""Dilation: fill the unused texels around charts from the nearest used texel.

Plain image functions (as in ands/lightmapper's post-processing). The nearest-texel map
depends only on the coverage mask, so a bake computes it once and applies it to every
sample with one gather.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def nearest_covered(mask: np.ndarray) -> np.ndarray:
    """For every texel, the flat index of the nearest covered texel. (H, W) bool -> (H*W,) int64.

    Covered texels map to themselves. Euclidean distance; ties resolved by scipy's
    deterministic transform.
    """
    if not mask.any():
        raise ValueError("no covered texels to dilate from")
    _, (iy, ix) = ndimage.distance_transform_edt(~mask, return_indices=True)
    return (iy * mask.shape[1] + ix).reshape(-1).astype(np.int64)


def dilate(image: np.ndarray, mask: np.ndarray, nearest: np.ndarray | None = None) -> np.ndarray:
    """Copy of ``image`` (H, W, ...) with every unused texel set to its nearest covered texel."""
    if nearest is None:
        nearest = nearest_covered(mask)
    h, w = mask.shape
    flat = image.reshape((h * w,) + image.shape[2:])
    return flat[nearest].reshape(image.shape)
