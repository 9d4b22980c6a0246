"""The DCT along time: the basis that the bake's bounce light and the DCT codec both use.

A texel's values over the cycle are a signal x_0 .. x_{N-1}. The DCT-II (``scipy.fft.dct``,
type 2, ``norm="ortho"``, O(N log N)) gives coefficients X_0 .. X_{N-1}; the first K are kept.
The signal is rebuilt at a fractional sample index x in [0, N) by the DCT-III:

    s(x) = sum_{k<K} c_k X_k cos(pi (x + 1/2) k / N),   c_0 = sqrt(1/N), c_k = sqrt(2/N)

:func:`weights` is the single definition of that basis; the GPU path mirrors it (its GLSL copy
is tested against it). A reconstruction is one matrix product, ``weights(x) @ coeffs``.

At integer x this is exactly the inverse DCT. Between x = N - 1 and N the basis continues
into its *mirrored* extension (the DCT-II assumes an even extension about x = N - 1/2), so
s(N - 1/2 + u) = s(N - 1/2 - u): past the last sample the light holds near the last sample
and then jumps back to sample 0 when the cycle wraps (see docs/quality.md).
"""

from __future__ import annotations

import numpy as np
import scipy.fft


def forward(signal: np.ndarray, keep: int | None = None) -> np.ndarray:
    """Orthonormal DCT-II along axis 0. (N, ...) -> (keep or N, ...) float32."""
    coeffs = scipy.fft.dct(np.asarray(signal, dtype=np.float32), type=2, norm="ortho", axis=0)
    return coeffs[:keep] if keep is not None else coeffs


def weights(index, n: int, k: int) -> np.ndarray:
    """DCT-III weights at fractional sample index/indices. scalar -> (k,), (P,) -> (P, k) float64."""
    x = np.asarray(index, dtype=np.float64)
    kk = np.arange(k, dtype=np.float64)
    scale = np.where(kk == 0, np.sqrt(1.0 / n), np.sqrt(2.0 / n))
    return scale * np.cos(np.pi * (x[..., None] + 0.5) * kk / n)


def reconstruct(coeffs: np.ndarray, index, n: int) -> np.ndarray:
    """Signal at fractional index/indices from (K, ...) coefficients.

    scalar index -> (...) ; (P,) indices -> (P, ...); float32.
    """
    k = coeffs.shape[0]
    w = weights(index, n, k).astype(np.float32)
    flat = coeffs.reshape(k, -1).astype(np.float32, copy=False)
    out = w @ flat
    return out.reshape(np.shape(index) + coeffs.shape[1:])
