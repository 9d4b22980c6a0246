"""Codec ``lerp``: K keyframes (every (N/K)-th sample), the two around the phase mixed linearly
(thesis 4.3, eq. 4.1). Periodic: after the last keyframe it blends into keyframe 0, as the
thesis's ``(sample1 + 1) % 128`` did (and as the viewer's `lerp` mode does, with K = N)."""

from __future__ import annotations

import numpy as np

from viewer.codec.base import LayeredCodec, ReportRow
from viewer.errors import UserError


def sample_pair(phase: float, n: int) -> tuple[int, int, float]:
    """(sample before, sample after, mix) at ``phase`` in [0, 1) over ``n`` evenly spaced samples;
    after the last sample it wraps to 0. The one definition of the lerp rule (the viewer's mode too)."""
    x = phase * n
    i0 = int(np.floor(x)) % n
    return i0, (i0 + 1) % n, float(x - np.floor(x))


def keyframes(samples: np.ndarray, k: int) -> np.ndarray:
    """(K, H, W, 3) float32: every (N / K)-th of the (N, H, W, 3) samples."""
    return samples[::samples.shape[0] // k].astype(np.float32)


class KeyframeCodec(LayeredCodec):
    """Shared by ``nearest`` and ``lerp``: the layers are K of the N samples, stored as they are."""

    quantizers = ("uint8",)
    transform = ""

    def default_layers(self, n: int) -> int:
        return n

    def check_layers(self, n, k):
        super().check_layers(n, k)
        if n % k:
            raise UserError(f"the {self.name} codec keeps every (N / K)-th sample: --coeffs must divide N = {n}, "
                            f"got {k}")

    def check_file_options(self, path, meta):
        if meta["N"] % meta["K"]:
            raise UserError(f"encoded file {path}: K = {meta['K']} keyframes do not divide N = {meta['N']}")

    def layers(self, samples, options, progress=None):
        out = keyframes(samples, options["K"])
        if progress is not None:
            progress(samples.shape[1])
        return out


class LerpCodec(KeyframeCodec):
    name = "lerp"
    version = 1
    transform = "lerp-periodic"

    def report_rows(self, n):  # every sample, every 4th, every 16th
        return [ReportRow(f"lerp-{n // s}", {"K": n // s}) for s in (1, 4, 16)]

    def weights(self, meta, arrays, phase):
        k = meta["K"]
        x = np.asarray(phase, dtype=np.float64) * k
        i0 = np.floor(x).astype(np.int64) % k
        t = x - np.floor(x)
        w = np.zeros(x.shape + (k,))
        np.put_along_axis(w, i0[..., None], (1.0 - t)[..., None], axis=-1)
        i1 = ((i0 + 1) % k)[..., None]
        np.put_along_axis(w, i1, np.take_along_axis(w, i1, axis=-1) + t[..., None], axis=-1)
        return w


CODEC = LerpCodec()
