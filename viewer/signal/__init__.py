"""Representations of a texel's light over the cycle that the bake and the codecs share, GL-free and
below both in the layers: the DCT basis along time (dct.py) and the sun-visibility transitions as
stored and evaluated (transitions.py)."""
