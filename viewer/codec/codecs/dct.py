"""Codec ``dct``: the thesis's temporal codec (its preset: K = 32 of N = 128, eq. 3.7's quantizer).

An orthonormal DCT-II along time over the stored sample codes minus 128 (viewer/codec/dct.py),
the first K coefficients kept, a prefilter (``blur5``: the thesis's 5x5 box moved onto the layers)
and a quantizer (``thesis``, ``affine8``, ``float16``; viewer/codec/quantize.py). The weights at a
phase are the DCT-III basis at the fractional sample index phase * N (viewer.codec.dct.weights, the
one definition the shaders mirror); past the last sample it continues into the mirrored extension.
"""

from __future__ import annotations

from viewer.codec import dct, quantize
from viewer.codec.base import LayeredCodec, ReportRow
from viewer.errors import UserError

CENTER = 128.0  # subtracted before the transform, added back after (the thesis's "- 128")
DEFAULT_K = 32  # `dynlight encode`'s default K (the thesis's)
THESIS_TABLE_ENTRIES = 64  # the 8x8 table of eq. 3.7


class DctCodec(LayeredCodec):
    name = "dct"
    version = 1
    transform = "dct2-ortho"
    center = CENTER
    quantizers = ("affine8", "thesis", "float16")
    prefilters = ("none", "blur5")

    def default_layers(self, n: int) -> int:
        return DEFAULT_K

    def check_quantizer_limits(self, n: int, k: int, quantizer: str) -> None:
        if quantizer == "thesis" and k > THESIS_TABLE_ENTRIES:
            raise UserError(f"the thesis quantizer has {THESIS_TABLE_ENTRIES} table entries; --coeffs {k} is too many")
        if quantizer == "thesis" and n > quantize.thesis_max_samples(k):
            limit = quantize.thesis_max_samples(k)
            raise UserError(f"the thesis quantizer supports N <= {limit} samples (its int8 DC term "
                            f"clips above: a white texel would decode darker), got N = {n}: use --quant affine8 or "
                            "float16, or fewer --samples")

    def work_bytes(self, n, h, w, options):
        return n * 32 * w * 3 * 4 * 2  # encode_samples' band of rows_per_chunk = 32, float32, with scipy's copy

    def layers(self, samples, options, progress=None):
        return dct.encode_samples(samples, options["K"], CENTER, progress=progress)

    def report_rows(self, n):
        rows = []
        for quant in ("thesis", "affine8", "float16"):
            for prefilter in ("none", "blur5"):
                for use_sigmoid in (False, True):
                    name = f"dct-{DEFAULT_K}/{quant}" + ("+blur" if prefilter == "blur5" else "") + \
                           ("+sigmoid" if use_sigmoid else "")
                    rows.append(ReportRow(name, {"K": DEFAULT_K, "quantizer": quant, "prefilter": prefilter},
                                          sigmoid=use_sigmoid, notes=f"{quant}, prefilter {prefilter}"))
        for k in (8, 16, 64):
            rows.append(ReportRow(f"dct-{k}/affine8", {"K": k, "quantizer": "affine8", "prefilter": "none"},
                                  notes="affine8, prefilter none"))
        return rows

    def weights(self, meta, arrays, phase):
        import numpy as np

        n = meta["N"]
        return dct.weights(np.asarray(phase, dtype=np.float64) * n, n, meta["K"])


CODEC = DctCodec()
