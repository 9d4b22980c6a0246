"""dynlight: lightmaps for a light that moves along a fixed, looping path.

Pipeline: scene -> bake (one lightmap per sun sample) -> encode (temporal DCT) -> view.
See README.md and docs/formats.md for the contracts.
"""

__version__ = "0.1.0"
