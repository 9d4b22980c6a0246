"""Temporal codecs: the interface (base.py), the registry (registry.py) and one module per codec
(codecs/: nearest, lerp, dct), the encoded files (codecfile.py); the thesis DCT's maths: the
transform and reconstruction (dct.py), quantizers (quantize.py), the 5x5 blur moved onto the
coefficient layers (prefilter.py) and the contrast curve of eq. 4.2 (sigmoid.py).
"""

from viewer.codec.dct import encode_samples, forward, reconstruct, weights
from viewer.codec.quantize import QUANTIZERS, THESIS_Q
from viewer.codec.sigmoid import sigmoid

__all__ = ["encode_samples", "forward", "reconstruct", "weights", "QUANTIZERS", "THESIS_Q", "sigmoid"]
