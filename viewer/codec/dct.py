"""The DCT codec's transform of the bake's samples: the basis (forward, weights, reconstruct) is
viewer/signal/dct.py, shared with the bake; here the encoding of a whole bake along time.
"""

from __future__ import annotations

import numpy as np

from viewer.signal.dct import forward, reconstruct, weights  # noqa: F401 (the codec's face)


def encode_samples(samples: np.ndarray, keep: int, center: float, progress=None,
                   rows_per_chunk: int = 32) -> np.ndarray:
    """DCT of (N, H, W, C) uint8 samples (minus ``center``) along time, first ``keep`` kept.

    Works in bands of rows so memory stays ~N * rows * W * C * 4 bytes. -> (keep, H, W, C) float32.
    """
    n, h = samples.shape[:2]
    out = np.empty((keep,) + samples.shape[1:], dtype=np.float32)
    for r0 in range(0, h, rows_per_chunk):
        band = samples[:, r0:r0 + rows_per_chunk].astype(np.float32)
        band -= np.float32(center)
        out[:, r0:r0 + rows_per_chunk] = forward(band, keep)
        if progress is not None:
            progress(min(rows_per_chunk, h - r0))
    return out
