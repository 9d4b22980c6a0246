"""The temporal codecs by name: ``dynlight encode --codec NAME``, the cache, the quality report.

Each codec is one module of viewer/codec/codecs/ defining ``CODEC`` (viewer/codec/base.py);
``CODEC_MODULES`` lists them in the order of the quality report's rows. A new codec is one new
module and its name here (plus, where it needs one, a shader and a render mode).
"""

from __future__ import annotations

import importlib

from viewer import constants
from viewer.codec.base import TemporalCodec
from viewer.errors import UserError

CODEC_MODULES = ("nearest", "lerp", "dct", "pca", "sunvis")  # viewer/codec/codecs/<module>.py
DEFAULT_CODEC = "dct"  # `dynlight encode`'s and the viewer's (docs/formats.md: until a better one wins)

CODECS: dict[str, TemporalCodec] = {}


def register(codec: TemporalCodec) -> TemporalCodec:
    """Add ``codec`` to CODECS (its name must be new, its version a positive integer)."""
    if not codec.name or codec.name in CODECS:
        raise ValueError(f"codec name {codec.name!r} is empty or taken")
    if not isinstance(codec.version, int) or isinstance(codec.version, bool) or codec.version < 1:
        raise ValueError(f"codec {codec.name!r}: version must be a positive integer, got {codec.version!r}")
    if codec.rule not in ("linear", "per-texel"):
        raise ValueError(f"codec {codec.name!r}: rule must be 'linear' or 'per-texel', got {codec.rule!r}")
    CODECS[codec.name] = codec
    return codec


for _module in CODEC_MODULES:
    register(importlib.import_module(f"viewer.codec.codecs.{_module}").CODEC)


def _accepted(codec: TemporalCodec, key: str, names, n: int) -> tuple[str, ...]:
    default = codec.options(n).get(key)
    if default is None:
        return ()
    taken = [default]
    for name in names:
        if name != default:
            try:
                codec.options(n, **{key: name})
            except UserError:
                continue
            taken.append(name)
    return tuple(taken)


def accepted_quantizers(codec: TemporalCodec, n: int = constants.SAMPLES) -> tuple[str, ...]:
    """The quantizers (viewer/codec/quantize.py) ``codec`` takes for a bake of ``n`` samples, its
    default first: asked of the codec's own ``options``, so that help and messages follow it."""
    from viewer.codec.quantize import QUANTIZERS

    return _accepted(codec, "quantizer", QUANTIZERS, n)


def accepted_prefilters(codec: TemporalCodec, n: int = constants.SAMPLES) -> tuple[str, ...]:
    """The prefilters (viewer/codec/prefilter.py) ``codec`` takes, its default first (as above)."""
    from viewer.codec.prefilter import PREFILTERS

    return _accepted(codec, "prefilter", PREFILTERS, n)


def get_codec(name: str) -> TemporalCodec:
    """The codec named ``name``; a one-line error for an unknown name."""
    codec = CODECS.get(name)
    if codec is None:
        raise UserError(f"unknown codec {name!r}: use one of {', '.join(CODECS)}")
    return codec
