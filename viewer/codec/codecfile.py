"""Encoded files (docs/formats.md "dynlight-coeffs"): encode a bake with a codec, read and validate, expand.

The container, the same for every codec (viewer/codec/registry.py): ``meta`` holds ``format``,
``version``, ``codec`` and ``codec_version`` (which codec made the file, in which version of its
maths: a file of another version is refused), ``transform``, the codec's options (for the layered
codecs ``K``, ``quantizer``, ``prefilter``), ``N``, ``H``, ``W`` and ``bake`` (the source bake's
meta); the arrays are the codec's and, copied from the bake so that a viewer needs only the scene
and this file, ``mask`` (H, W) bool and ``uv`` (F, 3, 2) float32.

The layered codecs (``nearest``, ``lerp``, ``dct``) store ``coeffs`` (K, H, W, 3) in the
quantizer's dtype and the quantizer's parameters (``scale``/``offset`` (K, 3) float32 for affine8,
``q_table`` (K,) float32 for thesis), with ``center`` (added to every rebuilt value: 128 for the
DCT, run over the stored sample values 0..255 minus 128 as the thesis did), ``value_range``
[0, 255] and ``clipped`` (how many values the quantizer clipped to its type's range; 0 for every
combination encoding accepts) in the meta.

``encode_bake``, ``check_encode_options``, ``decoded_coeffs`` and
``expand(meta, coeffs, phase)`` are the DCT's own entry points (the viewer's cpu-idct and gpu-idct
modes).
"""

from __future__ import annotations

import numpy as np

from viewer.assets import read_npz
from viewer.codec.dct import reconstruct
from viewer.codec.quantize import QUANTIZERS
from viewer.codec.registry import CODECS, get_codec
from viewer.errors import UserError

COEFFS_FORMAT = "dynlight-coeffs"
COEFFS_VERSION = 1
TRANSFORM = "dct2-ortho"  # the dct codec's
CENTER = 128.0  # the dct codec's (viewer/codec/codecs/dct.py)
CONTAINER_KEYS = {"format", "version", "codec", "codec_version", "bake", "N", "H", "W"}  # no codec option's name


def encode(codec_name: str, bake_meta: dict, bake_arrays: dict, options: dict | None = None,
           progress=None) -> tuple[dict, dict]:
    """Encode a bake (meta, arrays as read) with the codec ``codec_name`` and its ``options``
    (missing ones default). Returns (meta, arrays) of an encoded file."""
    codec = get_codec(codec_name)
    codec.check_needs(bake_arrays.keys(), "the bake")
    options = codec.options(bake_arrays["samples"].shape[0], **(options or {}))
    clash = CONTAINER_KEYS & set(options)
    if clash:
        raise ValueError(f"codec {codec.name!r}: options named as the container's meta keys: {sorted(clash)}")
    own_meta, own_arrays = codec.encode(bake_meta, bake_arrays, options, progress=progress)
    meta = {"format": COEFFS_FORMAT, "version": COEFFS_VERSION, "codec": codec.name,
            "codec_version": codec.version, **own_meta, **options, "bake": bake_meta}
    arrays = dict(own_arrays)
    arrays["mask"] = bake_arrays["mask"]
    arrays["uv"] = bake_arrays["uv"]
    return meta, arrays


def file_codec(path, meta: dict, codec: str | None = None):
    """The codec that made the encoded file ``path`` (its meta), checked: the container's format and
    version, a known codec, the version this dynlight has of it, and ``codec`` where one is asked."""
    if meta.get("format") != COEFFS_FORMAT:
        raise UserError(f"encoded file {path} has format {meta.get('format')!r}, expected {COEFFS_FORMAT!r}")
    if meta.get("version") != COEFFS_VERSION:
        raise UserError(f"encoded file {path} has version {meta.get('version')!r}; expected {COEFFS_VERSION}")
    name = meta.get("codec")
    if name is None:
        raise UserError(f"encoded file {path} records no codec (made by an older dynlight): encode it again")
    if not isinstance(name, str):
        raise UserError(f"encoded file {path} names codec {name!r}, not a name")
    found = CODECS.get(name)
    if found is None:
        raise UserError(f"encoded file {path} was made by codec {name!r}, which this dynlight does not have")
    if codec is not None and name != codec:
        raise UserError(f"encoded file {path} was made by codec {name!r}, not {codec!r} as asked")
    version = meta.get("codec_version")
    if version != found.version:
        raise UserError(f"encoded file {path} is from version {version!r} of codec {name!r}; this dynlight's is "
                        f"version {found.version}: encode it again")
    return found


def _expect(path, meta: dict, headers: dict, codec: str | None) -> list[str]:
    """Check an encoded file's meta and declared shapes and dtypes (before reading); the keys to read."""
    found = file_codec(path, meta, codec)
    keys = found.expect(path, meta, headers)
    h, w = meta.get("H"), meta.get("W")
    mask = headers.get("mask")
    if mask is None or mask.dtype != np.bool_ or mask.shape != (h, w):
        raise UserError(f"encoded file {path}: 'mask' must be ({h}, {w}) bool")
    uv = headers.get("uv")
    if uv is None or uv.dtype != np.float32 or len(uv.shape) != 3 or uv.shape[1:] != (3, 2):
        raise UserError(f"encoded file {path} lacks a (F, 3, 2) float32 'uv' array")
    return [*keys, "mask", "uv"]


def read_encoded(path, codec: str | None = None) -> tuple[dict, dict]:
    """Read and validate an encoded file (of the codec named ``codec``, if given); raises UserError
    with one line if anything is off.

    The meta and every member's declared shape and dtype are checked before any data is read
    (viewer/assets.py read_npz), the values (finite) after."""
    meta, arrays = read_npz(path, kind="encoded file", expect=lambda m, h: _expect(path, m, h, codec))
    get_codec(meta["codec"]).check_values(path, meta, arrays)
    if not np.isfinite(arrays["uv"]).all():
        raise UserError(f"encoded file {path}: 'uv' holds non-finite values")
    return meta, arrays


def read_coeffs(path) -> tuple[dict, dict]:
    """An encoded file of any codec (read_encoded)."""
    return read_encoded(path)


def decode(meta: dict, arrays: dict):
    """The Python reference rebuild of an encoding (viewer/codec/base.py Decoded): ``.expand(phase)``."""
    return get_codec(meta["codec"]).decode(meta, arrays)


# --- the DCT's entry points (the viewer's modes and older callers) -------------------------------

def check_encode_options(n: int, keep: int, quantizer: str, prefilter: str) -> None:
    get_codec("dct").options(n, K=keep, quantizer=quantizer, prefilter=prefilter)


def encode_bake(bake_meta: dict, bake_arrays: dict, keep: int, quantizer: str = "affine8",
                prefilter: str = "none", progress=None) -> tuple[dict, dict]:
    """Encode a bake's samples with the DCT. Returns (meta, arrays) of an encoded file."""
    return encode("dct", bake_meta, bake_arrays,
                  {"K": keep, "quantizer": quantizer, "prefilter": prefilter}, progress=progress)


def decoded_coeffs(meta: dict, arrays: dict) -> np.ndarray:
    """(K, H, W, 3) float32 layers after undoing the quantizer (a layered codec's file)."""
    return QUANTIZERS[meta["quantizer"]].decode(arrays)


def expand(meta: dict, coeffs: np.ndarray, phase) -> np.ndarray:
    """A DCT encoding's lightmap(s) at phase(s) in the samples' value range [0, 255], float32.

    ``coeffs`` from :func:`decoded_coeffs`; scalar phase -> (H, W, 3), (P,) -> (P, H, W, 3).
    """
    index = np.asarray(phase, dtype=np.float64) * meta["N"]
    out = reconstruct(coeffs, index, meta["N"])
    out += np.float32(meta["center"])
    return np.clip(out, 0.0, 255.0, out=out)
