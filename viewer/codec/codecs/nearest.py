"""Codec ``nearest``: K keyframes (every (N/K)-th sample), the one nearest to the phase, no
interpolation; periodic (past the middle of the last interval it shows keyframe 0)."""

from __future__ import annotations

import numpy as np

from viewer.codec.base import ReportRow
from viewer.codec.codecs.lerp import KeyframeCodec


def nearest_sample(phase: float, n: int) -> int:
    """The sample nearest to ``phase`` in [0, 1) over ``n`` evenly spaced samples (cyclic). The one
    definition of the nearest rule (the viewer's mode too)."""
    return int(np.floor(phase * n + 0.5)) % n


class NearestCodec(KeyframeCodec):
    name = "nearest"
    version = 1
    transform = "nearest-periodic"

    def report_rows(self, n):
        return [ReportRow(f"nearest-{n}", {"K": n})]

    def weights(self, meta, arrays, phase):
        k = meta["K"]
        x = np.asarray(phase, dtype=np.float64) * k
        i = np.floor(x + 0.5).astype(np.int64) % k
        w = np.zeros(x.shape + (k,))
        np.put_along_axis(w, i[..., None], 1.0, axis=-1)
        return w


CODEC = NearestCodec()
