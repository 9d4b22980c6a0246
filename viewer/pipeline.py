"""The pipeline step before viewing: the scene, its bake and its encoded coefficient layers.

On first use the bake and the encodings come from the cache (viewer/cache.py): baked and
encoded once, validated in full on every later load.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from viewer import constants
from viewer.errors import UserError


class Arrays(Mapping):
    """The arrays of one validated file, any of which can be dropped from memory once a GL
    texture holds it (``drop``) and is read again from the file if it is needed afterwards
    (another renderer, a mode that needs it on the CPU). Arrays without a file are never dropped."""

    def __init__(self, arrays: dict, reload=None):
        self._arrays = dict(arrays)
        self._reload = reload  # () -> the file's arrays, validated; None: nothing to read again from
        self._dropped: dict[str, tuple] = {}  # name -> (shape, dtype) of an array not in memory

    def __getitem__(self, key):
        if key in self._arrays:
            return self._arrays[key]
        if key not in self._dropped:
            raise KeyError(key)
        # one read of the file brings back every dropped array (dict(arrays) reads them all in a
        # row); whoever needs less drops the rest again
        fresh = self._reload()
        for name, (shape, dtype) in self._dropped.items():
            if name not in fresh or (fresh[name].shape, fresh[name].dtype) != (shape, dtype):
                raise UserError(f"the file of {name!r} changed since dynlight read it: restart")
            self._arrays[name] = fresh[name]
        self._dropped.clear()
        return self._arrays[key]

    def __iter__(self):
        yield from self._arrays
        yield from self._dropped

    def __len__(self) -> int:
        return len(self._arrays) + len(self._dropped)

    def resident(self, key) -> bool:
        """Whether ``key`` is in memory now (not dropped)."""
        return key in self._arrays

    def shape(self, key) -> tuple:
        """The shape of ``key`` without reading it again."""
        return self._dropped[key][0] if key in self._dropped else self._arrays[key].shape

    def drop(self, key) -> bool:
        """Free the in-memory copy of ``key`` if it can be read again; returns whether it did."""
        if self._reload is None or key not in self._arrays:
            return False
        array = self._arrays.pop(key)
        self._dropped[key] = (array.shape, array.dtype)
        return True

    def replaced(self, **arrays) -> "Arrays":
        """A copy with some arrays replaced (say the UVs of a subdivided mesh), reading nothing."""
        out = Arrays(self._arrays, self._reload)
        out._dropped = dict(self._dropped)
        for key, value in arrays.items():
            out._dropped.pop(key, None)
            out._arrays[key] = value
        return out


VIEW_KEYS = {"samples", "uv", "sky_visibility", "mask", "phase", "toward_sun"}  # what the viewer reads of a bake


def _shape(arrays, key) -> tuple:
    return arrays.shape(key) if isinstance(arrays, Arrays) else arrays[key].shape


def _drop(arrays, key) -> bool:
    return arrays.drop(key) if isinstance(arrays, Arrays) else False


def _rereader(path: Path, read, meta: dict):
    """A function reading ``path`` again with ``read`` (which validates it), checking it is the
    file that was read before."""
    def reload() -> dict:
        again, arrays = read(path)
        if again != meta:
            raise UserError(f"{path} changed since dynlight read it: restart")
        return arrays
    return reload


@dataclass
class ViewData:
    """What the viewer shows: the scene, its bake and its encodings (prefilters none and blur5).

    ``bake`` and each ``coeffs[prefilter]`` map names to arrays; loaded from files (load_view_data)
    they are Arrays, whose big entries (the samples, the coefficient layers) the renderer drops
    once a texture holds them (``drop_samples``, ``drop_layers``), so memory holds what the modes
    still need: the samples are dropped as soon as the encodings exist, read again if lerp or
    nearest is used."""

    scene: object
    bake_meta: dict
    bake: Mapping  # arrays of the bake file
    coeff_meta: dict  # meta of the plain (no prefilter) encoding
    coeffs: dict  # prefilter name -> stored arrays of that encoding
    _decoded: dict = field(default_factory=dict)
    encoding_key: Path | None = None  # the bake's path for the cache's encodings (None: encode in memory)
    _encodings: dict = field(default_factory=dict)
    log: object = print

    @property
    def samples(self) -> int:
        return int(_shape(self.bake, "samples")[0])

    @property
    def keep(self) -> int:
        return int(self.coeff_meta["K"])

    @property
    def quantizer(self) -> str:
        return self.coeff_meta["quantizer"]

    @property
    def lightmap_size(self) -> tuple[int, int]:
        h, w = _shape(self.bake, "samples")[1:3]
        return w, h

    def drop_samples(self) -> bool:
        """Free the CPU copy of the samples if they can be read again (encoded, or a texture holds
        them), and the bake's arrays no mode reads (positions, normals, ...); returns whether the
        samples went."""
        for key in set(self.bake) - VIEW_KEYS:
            _drop(self.bake, key)
        return _drop(self.bake, "samples")

    def drop_layers(self, prefilter: str) -> bool:
        """Free the CPU copy of an encoding's layers if they can be read again."""
        return _drop(self.coeffs[prefilter], "coeffs")

    def with_mesh(self, scene, uv) -> "ViewData":
        """The same data for another mesh of the scene (subdivided) with its UVs; reads nothing."""
        bake = self.bake.replaced(uv=uv) if isinstance(self.bake, Arrays) else dict(self.bake, uv=uv)
        return replace(self, scene=scene, bake=bake)

    def encoding(self, codec_name: str, options: dict | None = None, progress: bool = True):
        """(meta, arrays) of the bake encoded by another codec than the DCT (the modes of other codecs
        ask for theirs on first use): from the cache beside the bake, else encoded (and cached)."""
        from viewer.codec.codecfile import encode, read_encoded
        from viewer.codec.registry import get_codec

        key = (codec_name, tuple(sorted((options or {}).items())))
        if key not in self._encodings:
            codec = get_codec(codec_name)
            codec.check_needs(self.bake.keys(), "the bake")
            if self.encoding_key is None:
                meta, arrays = encode(codec_name, self.bake_meta, self.bake, options or {})
                self._encodings[key] = (meta, arrays)
            else:
                path, meta, arrays = cached_encoding(self.encoding_key, self.bake_meta, self.bake, codec_name,
                                                     dict(options or {}), progress=progress, log=self.log)
                self._encodings[key] = (meta, Arrays(arrays, _rereader(path, lambda p: read_encoded(p, codec=codec_name),
                                                                       meta)))
        return self._encodings[key]

    def decoded(self, prefilter: str) -> np.ndarray:
        """(K, H*W*3) float32 dequantized coefficients (CPU reconstruction), cached."""
        from viewer.codec.codecfile import decoded_coeffs

        if prefilter not in self._decoded:
            c = decoded_coeffs(self.coeff_meta, self.coeffs[prefilter])
            self._decoded[prefilter] = np.ascontiguousarray(c.reshape(c.shape[0], -1))
        return self._decoded[prefilter]


def encoding_path(bake_path: Path, codec, options: dict) -> Path:
    """Where the cache keeps the encoding of the bake at ``bake_path`` by ``codec`` (a TemporalCodec)
    with ``options`` (complete, as codec.options gives them): beside the bake, named after the
    bake, the codec, its version and the options, e.g. ``bake-...-dct-v1-k32-affine8-none.npz``."""
    return bake_path.with_name(f"{bake_path.stem}-{codec.name}-v{codec.version}-{codec.cache_tag(options)}.npz")


def cached_encoding(bake_path: Path, bake_meta, bake_arrays, codec_name: str, options: dict, progress=True,
                    log=print):
    """(path, meta, arrays) of the encoding of a bake by ``codec_name`` with ``options`` (missing ones
    default): from the cache where a valid entry of this codec, version and options is there, else
    encoded and cached. An entry of another codec version, or one that does not read back, is
    encoded again (never served)."""
    from viewer import cache
    from viewer.assets import write_npz
    from viewer.budget import MemoryBudgetError
    from viewer.codec.codecfile import encode, read_encoded
    from viewer.codec.registry import get_codec
    from viewer.progress import progress_bar

    codec = get_codec(codec_name)
    # the sample count from the shape alone: reading "samples" would bring the whole bake file back
    # into memory (every dropped array of it: about 440 MB on thesis-room at 1024^2) to serve a cached file
    options = codec.options(_shape(bake_arrays, "samples")[0], **options)
    path = encoding_path(bake_path, codec, options)
    if path.exists():
        try:
            meta, arrays = read_encoded(path, codec=codec.name)  # checks the codec's version too
            if all(meta.get(key) == value for key, value in options.items()):
                cache.touch(path)
                return path, meta, arrays
            print(f"dynlight: warning: cached {path} has other options than its name says; encoding again",
                  file=sys.stderr)
        except MemoryBudgetError:
            raise
        except UserError as exc:
            print(f"dynlight: warning: {exc}; encoding again", file=sys.stderr)
    log(f"encode: {codec.describe(options)} ({codec.name} v{codec.version}; first use; cached)")
    h = bake_arrays["samples"].shape[1]
    with progress_bar(h, "encode", progress, unit="row") as bar:
        meta, arrays = encode(codec.name, bake_meta, bake_arrays, options, progress=bar.update)
    write_npz(path, arrays, meta)
    cache.touch(path)
    cache.enforce_cap(just_written=path, log=log)
    return path, meta, arrays


def _cached_encoding(bake_path: Path, bake_meta, bake_arrays, keep, quantizer, prefilter, progress, log):
    """The viewer's DCT encodings (cached_encoding with the dct codec)."""
    return cached_encoding(bake_path, bake_meta, bake_arrays, "dct",
                           {"K": keep, "quantizer": quantizer, "prefilter": prefilter}, progress, log)


def check_bake_matches(bake_meta: dict, scene, bake_file) -> None:
    """A one-line error unless ``bake_meta`` was baked from exactly this scene (its identity)."""
    identity = bake_meta.get("scene_identity")
    if identity is None:
        raise UserError(f"bake file {bake_file} records no scene identity (made by an older dynlight): bake it again")
    if identity != scene.identity:
        raise UserError(f"bake file {bake_file} was baked from {bake_meta.get('scene')!r} with other geometry, UVs, "
                        f"materials or loader options than --scene {scene.name!r} gives (scene identity "
                        f"{identity[:12]} vs {scene.identity[:12]}): pass the --scene (and --up) it was baked from, "
                        "or bake it again")


def load_view_data(scene_spec: str = "thesis-room", settings=None, keep: int | None = None,
                   quantizer: str = constants.QUANTIZER, bake_file: Path | None = None,
                   progress: bool = True, log=print, up: str = "auto") -> ViewData:
    """Scene + bake (cached, or ``bake_file``) + plain and blur5-prefiltered encodings (cached).

    ``keep`` (K) defaults to min(COEFFS, N).
    """
    from viewer.assets import read_bake
    from viewer.bake import BakeSettings
    from viewer.cache import load_or_bake
    from viewer.budget import check_memory
    from viewer.codec.codecfile import check_encode_options, read_coeffs
    from viewer.codec.registry import get_codec
    from viewer.scene import load_scene

    if bake_file is None:  # refuse what cannot be encoded or fit before the scene loads and bakes
        settings = settings or BakeSettings()
        n, res = settings.samples, settings.resolution
        dct = get_codec("dct")
        options = dct.options(n, K=min(constants.COEFFS, n) if keep is None else keep, quantizer=quantizer,
                              prefilter="blur5")
        check_memory(dct.memory_bytes(n, res, res, options),
                     f"encoding a bake at --resolution {res} --samples {n}", "lower --resolution, --samples or --coeffs")
    scene = load_scene(scene_spec, up=up)
    if bake_file is not None:
        bake_meta, bake = read_bake(bake_file)
        check_bake_matches(bake_meta, scene, bake_file)
        path = Path(bake_file)
    else:
        path, bake_meta, bake = load_or_bake(scene, settings or BakeSettings(), progress=progress, log=log)
    if keep is None:
        keep = min(constants.COEFFS, bake["samples"].shape[0])
    check_encode_options(bake["samples"].shape[0], keep, quantizer, "none")
    get_codec("dct").check_needs(bake.keys(), f"bake file {path}")
    coeffs = {}
    meta = None
    for prefilter in ("none", "blur5"):
        enc_path, m, arrays = _cached_encoding(path if bake_file is None else _user_bake_key_path(path), bake_meta,
                                               bake, keep, quantizer, prefilter, progress, log)
        coeffs[prefilter] = Arrays(arrays, _rereader(enc_path, read_coeffs, m))
        meta = meta or m
    data = ViewData(scene=scene, bake_meta=bake_meta, bake=Arrays(bake, _rereader(path, read_bake, bake_meta)),
                    coeff_meta=meta, coeffs=coeffs,
                    encoding_key=path if bake_file is None else _user_bake_key_path(path), log=log)
    data.drop_samples()  # encoded: only lerp and nearest need them now (read again if they are used)
    return data


def _user_bake_key_path(bake_file: Path) -> Path:
    """Where the encodings of a user's bake file are cached: named after the file's contents."""
    import hashlib

    from viewer.cache import cache_dir

    digest = hashlib.sha256()
    with open(bake_file, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return cache_dir() / f"user-{digest.hexdigest()[:20]}.npz"
