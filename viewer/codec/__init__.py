"""Temporal codecs: the interface (base.py), the registry (registry.py) and one module per codec
(codecs/: nearest, lerp, dct, pca, sunvis), the encoded files (codecfile.py); the DCT encoding of a
bake (dct.py, on the basis of viewer/signal/dct.py), the per-tile principal components (pca.py),
quantizers (quantize.py), the 5x5 blur moved onto the coefficient layers (prefilter.py) and the
contrast curve of eq. 4.2 (sigmoid.py).
"""

from viewer.codec.dct import encode_samples, forward, reconstruct, weights
from viewer.codec.quantize import QUANTIZERS, THESIS_Q
from viewer.codec.sigmoid import sigmoid

__all__ = ["encode_samples", "forward", "reconstruct", "weights", "QUANTIZERS", "THESIS_Q", "sigmoid"]
