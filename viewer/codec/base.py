"""The one interface of temporal codecs; viewer/codec/registry.py holds them by name.

A temporal codec turns the N samples of a bake ((N, H, W, 3) uint8 codes, one lightmap per sun
sample, docs/formats.md) and whatever other bake keys it reads into the stored arrays (layers plus
parameters) of an encoded file, and rebuilds the light at any fractional phase from them. A codec
is an instance of a :class:`TemporalCodec` subclass in a module of its own (viewer/codec/codecs/)
and declares:

* ``name``: its registry key, ``dynlight encode --codec NAME`` and the file's ``meta.codec``;
* ``version``: the file's ``meta.codec_version``. Bump it whenever the stored arrays, or the light
  rebuilt from them, change for the same bake and options: the version is part of the cache's file
  name and is checked on every read, so an encoding made by other maths is never served (a file is
  a one-line error, a cache entry is encoded again);
* ``needs``: the bake keys ``encode`` reads (``check_needs``: a bake without them is a one-line
  error before anything is read or written). Keys beyond viewer/assets.py's ``BAKE_KEYS`` must be
  read by ``read_bake`` too (``BAKE_OPTIONAL_KEYS``);
* ``options(n, **given)``: its options with the defaults filled in, checked (UserError). They are
  written as keys of the file's meta, and the cache serves an entry only where they all match;
* ``encode(bake_meta, bake_arrays, options, progress)`` -> (meta, arrays) of the codec's own
  entries (viewer/codec/codecfile.py adds the container's: format, version, codec, codec_version,
  bake, mask, uv);
* ``expect(path, meta, headers)`` and ``check_values(path, meta, arrays)``: the file's checks
  before reading any data (declared shapes and dtypes; returns the keys to read) and after;
* ``decode(meta, arrays)`` -> a :class:`Decoded`, whose ``expand(phase)`` is the Python reference
  rebuild: the one evaluation path of the quality report, ``dynlight expand`` and the tests;
* ``report_rows(n)``: the rows it adds to the quality report (``dynlight quality``), each a name
  and options, at a bake of ``n`` samples;
* ``rule``: how a phase becomes light. ``"linear"``: ``center + sum_l w_l(phase) layer_l`` with the
  weights of ``weights(meta, arrays, phase)`` over the dequantized layers (``nearest``, ``lerp``,
  ``dct``; a GPU expands the layers with these weights, each layer laid out by its quantizer,
  viewer/codec/quantize.py ``gpu_layout``). ``"per-texel"``: a rule of the codec's own per texel
  (such as visibility transitions), implemented by its Decoded's ``expand`` and its own shader.

:class:`LayeredCodec` is the linear codecs' shared base: ``coeffs`` (K, H, W, 3) layers in a
quantizer's dtype with the quantizer's parameters; a subclass gives the layers (``layers``) and the
weights (``weights``).
"""

from __future__ import annotations

import abc
import re
import sys
from dataclasses import dataclass, field

import numpy as np

from viewer.errors import UserError

VALUE_RANGE = (0.0, 255.0)  # every codec rebuilds stored sample codes (docs/formats.md), clipped to this


@dataclass(frozen=True)
class ReportRow:
    """One row of the quality report: the codec with these options (the rest default)."""

    name: str
    options: dict = field(default_factory=dict)
    sigmoid: bool = False  # method and truth both passed through eq. 4.2 (viewer/quality.py)
    notes: str = ""


class Decoded(abc.ABC):
    """A decoded encoding: the light at any phase, in the samples' codes, clipped to 0..255.

    ``shape`` is (H, W) for a whole atlas, (T,) after ``restrict``."""

    shape: tuple

    @abc.abstractmethod
    def expand(self, phase) -> np.ndarray:
        """The light at ``phase`` in [0, 1): scalar -> shape + (3,), (P,) phases -> (P,) + shape + (3,);
        float32 codes clipped to [0, 255], not rounded."""

    def restrict(self, texels: np.ndarray) -> "Decoded":
        """The same encoding over the flat texel indices ``texels`` (T,) only (the quality report's
        covered texels): ``restrict(t).expand(p) == expand(p).reshape(-1, 3)[t]``. This default
        expands whole atlases; codecs override it to work on the texels alone."""
        return _Restricted(self, np.asarray(texels))


class PerPhaseDecoded(Decoded):
    """A Decoded that rebuilds one phase at a time (``one(phase) -> shape + (3,)`` float32, clipped)."""

    @abc.abstractmethod
    def one(self, phase: float) -> np.ndarray:
        """The light at one phase: shape + (3,) float32 codes, clipped to [0, 255]."""

    def expand(self, phase):
        p = np.asarray(phase, dtype=np.float64)
        out = np.stack([self.one(x) for x in p.reshape(-1)])
        return out.reshape(p.shape + self.shape + (3,))


class _Restricted(Decoded):
    def __init__(self, full: Decoded, texels: np.ndarray):
        self.full, self.texels, self.shape = full, texels, (len(texels),)

    def expand(self, phase):
        p = np.asarray(phase, dtype=np.float64)
        out = self.full.expand(p)
        return out.reshape(p.shape + (-1, 3))[..., self.texels, :]


class TemporalCodec(abc.ABC):
    """See the module's docstring. Instances are stateless; one per codec, in the registry."""

    name: str = ""
    version: int = 0
    transform: str = ""  # meta.transform (docs/formats.md): what runs along time
    rule: str = "linear"  # "linear" (weights over layers) or "per-texel"
    needs: tuple[str, ...] = ("samples", "mask", "uv")  # bake keys encode() reads

    def check_needs(self, keys, source) -> None:
        """A one-line error unless every key this codec needs is among ``keys`` (of the bake ``source``)."""
        missing = [k for k in self.needs if k not in set(keys)]
        if missing:
            raise UserError(f"the {self.name} codec needs bake key{'s' if len(missing) > 1 else ''} "
                            f"{', '.join(repr(k) for k in missing)}, which {source} lacks (a bake made elsewhere or "
                            f"by an older dynlight?): bake it again with dynlight, or use another --codec")

    @abc.abstractmethod
    def options(self, n: int, **given) -> dict:
        """Its options for a bake of ``n`` samples, defaults filled in where ``given`` has None or
        lacks a key; raises UserError for a bad one. JSON-able values, keys of the file's meta."""

    def describe(self, options: dict) -> str:
        """The options in words, for logs."""
        return ", ".join(f"{k} = {v}" for k, v in options.items())

    def cache_tag(self, options: dict) -> str:
        """The options in a cache file's name ([A-Za-z0-9_-])."""
        text = "-".join(f"{k}{options[k]}" for k in sorted(options))
        return re.sub(r"[^\w-]", "_", text)

    @abc.abstractmethod
    def memory_bytes(self, n: int, h: int, w: int, options: dict) -> int:
        """Peak memory of encoding an (N, H, W, 3) bake with ``options`` (the bake read in full)."""

    @abc.abstractmethod
    def encode(self, bake_meta: dict, bake_arrays: dict, options: dict, progress=None) -> tuple[dict, dict]:
        """(meta entries, stored arrays) of the encoding; ``progress(rows)`` is called as rows are done."""

    @abc.abstractmethod
    def expect(self, path, meta: dict, headers: dict) -> list[str]:
        """Check an encoded file's meta and declared members (viewer/assets.py EntryHeader) before
        anything is read (UserError, one line); returns the codec's keys to read."""

    def check_values(self, path, meta: dict, arrays: dict) -> None:
        """Check the values read (finite, in range); UserError."""

    @abc.abstractmethod
    def decode(self, meta: dict, arrays: dict) -> Decoded:
        """The Python reference rebuild of an encoding (meta and arrays as read)."""

    def report_rows(self, n: int) -> list[ReportRow]:
        """Its rows in the quality report for a bake of ``n`` samples (a multiple of 16, >= 64)."""
        return []

    def stored_bytes(self, arrays: dict) -> int:
        """Bytes the encoding stores (what a viewer keeps), without the bake's mask and UVs."""
        return int(sum(a.nbytes for k, a in arrays.items() if k not in ("mask", "uv")))

    def bytes_for_atlas(self, meta: dict, arrays: dict, h: int, w: int) -> int:
        """Bytes the same encoding would store for an h x w atlas (the quality report's memory column,
        which it gives at 1024 x 1024 whatever resolution it ran at). This default scales
        ``stored_bytes`` with the texel count; a codec with tables of a fixed size says so."""
        hh, ww = (meta.get("H"), meta.get("W"))
        if not hh or not ww:
            return int(round(self.stored_bytes(arrays)))
        return int(round(self.stored_bytes(arrays) * (h * w) / (hh * ww)))


# --- linear codecs over quantized layers ----------------------------------------------------------

class LayeredCodec(TemporalCodec):
    """A linear codec over K layers: ``coeffs`` (K, H, W, 3) stored by a quantizer, with the
    quantizer's parameters; the light is ``center + weights(phase) @ layers``.

    Options (meta keys): ``K`` (layers), ``quantizer`` (viewer/codec/quantize.py; the codec's
    ``quantizers``, the first the default), ``prefilter`` (viewer/codec/prefilter.py, applied to
    the layers before quantization; the codec's ``prefilters``)."""

    rule = "linear"
    center = 0.0  # added to every rebuilt value (the DCT's "- 128")
    quantizers: tuple[str, ...] = ()
    prefilters: tuple[str, ...] = ("none",)

    @abc.abstractmethod
    def default_layers(self, n: int) -> int:
        """K where none is given, for a bake of ``n`` samples."""

    def check_layers(self, n: int, k: int) -> None:
        if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or not 1 <= k <= n:
            raise UserError(f"--coeffs must be in [1, N] = [1, {n}], got {k}")

    def check_quantizer(self, n: int, k: int, quantizer: str) -> None:
        from viewer.codec.quantize import QUANTIZERS

        if quantizer not in QUANTIZERS:
            raise UserError(f"unknown quantizer {quantizer!r}: use one of {', '.join(self.quantizers)}")
        if quantizer not in self.quantizers:
            raise UserError(f"the {self.name} codec takes the quantizer{'s' if len(self.quantizers) > 1 else ''} "
                            f"{', '.join(self.quantizers)}, not {quantizer!r}")

    def options(self, n: int, K=None, quantizer=None, prefilter=None) -> dict:
        from viewer.codec.prefilter import PREFILTERS

        k = self.default_layers(n) if K is None else K
        quantizer = self.quantizers[0] if quantizer is None else quantizer
        prefilter = self.prefilters[0] if prefilter is None else prefilter
        self.check_quantizer(n, k, quantizer)
        if prefilter not in PREFILTERS:
            raise UserError(f"unknown prefilter {prefilter!r}: use one of {', '.join(self.prefilters)}")
        if prefilter not in self.prefilters:
            raise UserError(f"the {self.name} codec takes the prefilter{'s' if len(self.prefilters) > 1 else ''} "
                            f"{', '.join(self.prefilters)}, not {prefilter!r}")
        self.check_layers(n, k)
        self.check_quantizer_limits(n, int(k), quantizer)
        return {"K": int(k), "quantizer": quantizer, "prefilter": prefilter}

    def check_quantizer_limits(self, n: int, k: int, quantizer: str) -> None:
        """Limits of a quantizer with this codec (say a table's length); UserError."""

    def describe(self, options: dict) -> str:
        return f"K = {options['K']}, {options['quantizer']}, prefilter {options['prefilter']}"

    def cache_tag(self, options: dict) -> str:
        return f"k{options['K']}-{options['quantizer']}-{options['prefilter']}"

    def memory_bytes(self, n: int, h: int, w: int, options: dict) -> int:
        """The bake file read in full (samples and ~45 bytes per texel of other arrays), the float32
        layers with two same-sized temporaries (quantizing) and one more for a prefilter, plus the
        codec's own working memory (``work_bytes``)."""
        texels = h * w
        layers = 3 + (options["prefilter"] != "none")  # float32 (K, H, W, 3) arrays alive at once
        return (150 * 2**20 + texels * (3 * n + 45) + layers * options["K"] * texels * 3 * 4
                + self.work_bytes(n, h, w, options))

    def work_bytes(self, n: int, h: int, w: int, options: dict) -> int:
        return 0

    @abc.abstractmethod
    def layers(self, samples: np.ndarray, options: dict, progress=None) -> np.ndarray:
        """(K, H, W, 3) float32 layers of (N, H, W, 3) uint8 samples, before prefilter and quantizer
        (the values the weights combine, ``center`` already taken away)."""

    @abc.abstractmethod
    def weights(self, meta: dict, arrays: dict, phase) -> np.ndarray:
        """Weights over the K layers at ``phase`` in [0, 1): scalar -> (K,), (P,) -> (P, K) float64.
        ``arrays``: the stored arrays (a codec may keep its basis there)."""

    def check_file_options(self, path, meta: dict) -> None:
        """Codec-specific checks of an encoded file's options (meta); UserError."""

    def encode(self, bake_meta, bake_arrays, options, progress=None):
        from viewer.codec.prefilter import apply_prefilter
        from viewer.codec.quantize import QUANTIZERS

        samples = bake_arrays["samples"]
        n, h, w = samples.shape[:3]
        options = self.options(n, **options)
        quantizer = options["quantizer"]
        layers = self.layers(samples, options, progress=progress)
        layers = apply_prefilter(options["prefilter"], layers, bake_arrays["mask"], bake_arrays.get("chart"))
        quant = QUANTIZERS[quantizer]
        clipped = quant.clipped(layers)
        if clipped:
            print(f"dynlight: warning: the {quantizer} quantizer clipped {clipped} of {layers.size} coefficients "
                  "(their range exceeds its type)", file=sys.stderr)
        stored = quant.encode(layers)
        meta = {
            "transform": self.transform,
            "quantizer": quantizer,
            "prefilter": options["prefilter"],
            "N": int(n),
            "K": int(options["K"]),
            "H": int(h),
            "W": int(w),
            "center": float(self.center),
            "value_range": [0, 255],
            "clipped": int(clipped),
        }
        return meta, dict(stored)

    def expect(self, path, meta, headers):
        from viewer.codec.prefilter import PREFILTERS
        from viewer.codec.quantize import QUANTIZERS

        if meta.get("transform") != self.transform:
            raise UserError(f"encoded file {path} uses transform {meta.get('transform')!r}; the {self.name} codec "
                            f"uses {self.transform!r}")
        quant = QUANTIZERS.get(meta.get("quantizer"))
        if quant is None or quant.name not in self.quantizers:
            raise UserError(f"encoded file {path} names unknown quantizer {meta.get('quantizer')!r} for the "
                            f"{self.name} codec")
        n, k = meta.get("N"), meta.get("K")
        if not isinstance(n, int) or not isinstance(k, int) or not 1 <= k <= n:
            raise UserError(f"encoded file {path} has K = {k!r}, N = {n!r}; need integers with 1 <= K <= N")
        coeffs = headers.get("coeffs")
        if coeffs is None or len(coeffs.shape) != 4 or coeffs.shape[0] != k or coeffs.shape[3] != 3:
            shape = None if coeffs is None else list(coeffs.shape)
            raise UserError(f"encoded file {path}: 'coeffs' has shape {shape}, expected [K={k}, H, W, 3]")
        if coeffs.dtype != quant.dtype:
            raise UserError(f"encoded file {path}: 'coeffs' is {coeffs.dtype}, the {quant.name} quantizer stores "
                            f"{np.dtype(quant.dtype)}")
        h, w = coeffs.shape[1:3]
        if (meta.get("H"), meta.get("W")) != (h, w):
            raise UserError(f"encoded file {path}: meta says {meta.get('H')}x{meta.get('W')}, coeffs are {h}x{w}")
        for name, (dtype, shape_of) in quant.params.items():
            a = headers.get(name)
            if a is None or a.dtype != dtype or a.shape != shape_of(k):
                raise UserError(f"encoded file {path}: the {quant.name} quantizer needs {name!r} "
                                f"{np.dtype(dtype)}{list(shape_of(k))}")
        center = meta.get("center")
        if not isinstance(center, (int, float)) or isinstance(center, bool) or not np.isfinite(center):
            raise UserError(f"encoded file {path} has no finite numeric 'center' in its meta")
        if meta.get("prefilter") not in PREFILTERS or meta.get("prefilter") not in self.prefilters:
            raise UserError(f"encoded file {path} names unknown prefilter {meta.get('prefilter')!r} for the "
                            f"{self.name} codec")
        self.check_file_options(path, meta)
        return ["coeffs", *quant.params]

    def check_values(self, path, meta, arrays):
        from viewer.codec.quantize import QUANTIZERS

        for name in QUANTIZERS[meta["quantizer"]].params:
            if not np.isfinite(arrays[name]).all():
                raise UserError(f"encoded file {path}: {name!r} holds non-finite values")
        if arrays["coeffs"].dtype.kind == "f" and not np.isfinite(arrays["coeffs"]).all():
            raise UserError(f"encoded file {path}: 'coeffs' holds non-finite values")

    def dequantized(self, meta: dict, arrays: dict) -> np.ndarray:
        """(K, H, W, 3) float32 layers after undoing the quantizer."""
        from viewer.codec.quantize import QUANTIZERS

        return QUANTIZERS[meta["quantizer"]].decode(arrays)

    def decode(self, meta, arrays):
        return LayeredDecoded(self, meta, arrays)


SPARSE_SHARE = 0.25  # weights with at most this share of layers non-zero are applied as a gather


class LayeredDecoded(Decoded):
    """A linear codec's encoding decoded: float32 layers (K, X, 3) over X texels, ``center`` and the
    codec's weights."""

    def __init__(self, codec: LayeredCodec, meta: dict, arrays: dict, layers: np.ndarray | None = None,
                 shape: tuple | None = None):
        self.codec, self.meta, self.arrays = codec, meta, arrays
        if layers is None:
            layers = codec.dequantized(meta, arrays)
            shape = layers.shape[1:3]
            layers = layers.reshape(layers.shape[0], -1, 3)
        self.layers, self.shape = layers, tuple(shape)
        self.center = np.float32(meta["center"])

    def restrict(self, texels):
        return LayeredDecoded(self.codec, self.meta, self.arrays, np.ascontiguousarray(self.layers[:, texels]),
                              (len(texels),))

    def weights(self, phase) -> np.ndarray:
        return self.codec.weights(self.meta, self.arrays, phase)

    def expand(self, phase):
        p = np.asarray(phase, dtype=np.float64)
        k = self.layers.shape[0]
        flat = self.layers.reshape(k, -1)
        w = self.weights(p).astype(np.float32)  # (K,) or (P, K)
        rows = w.reshape(-1, k)
        if np.count_nonzero(rows, axis=1).max(initial=0) <= SPARSE_SHARE * k:  # nearest, lerp: a gather
            out = np.zeros((len(rows), flat.shape[1]), np.float32)
            for r, row in enumerate(rows):
                for i in np.flatnonzero(row):
                    out[r] += row[i] * flat[i]
            out = out.reshape(w.shape[:-1] + (flat.shape[1],))
        else:
            out = w @ flat  # scalar phase: (K,) @ (K, X) as the DCT's reconstruct() does
        out += self.center
        np.clip(out, *VALUE_RANGE, out=out)
        return out.reshape(p.shape + self.shape + (3,))
