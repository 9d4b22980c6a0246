"""Temporal codec: DCT along time, truncation to K, quantization, prefilter, sigmoid.

See dct.py (transform and reconstruction), quantize.py (quantizers), prefilter.py (the
5x5 blur moved onto the coefficient layers) and sigmoid.py (eq. 4.2).
"""

from viewer.codec.dct import encode_samples, forward, reconstruct, weights
from viewer.codec.quantize import QUANTIZERS, THESIS_Q
from viewer.codec.sigmoid import sigmoid

__all__ = ["encode_samples", "forward", "reconstruct", "weights", "QUANTIZERS", "THESIS_Q", "sigmoid"]
