"""The pipeline step before viewing: the scene, its bake and its encoded coefficient layers.

On first use the bake and the encodings come from the cache (viewer/cache.py): baked and
encoded once, validated in full on every later load.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from viewer import constants
from viewer.errors import UserError


@dataclass
class ViewData:
    scene: object
    bake_meta: dict
    bake: dict  # arrays of the bake file
    coeff_meta: dict  # meta of the plain (no prefilter) encoding
    coeffs: dict  # prefilter name -> stored arrays of that encoding
    _decoded: dict = field(default_factory=dict)

    @property
    def samples(self) -> int:
        return int(self.bake["samples"].shape[0])

    @property
    def keep(self) -> int:
        return int(self.coeff_meta["K"])

    @property
    def quantizer(self) -> str:
        return self.coeff_meta["quantizer"]

    @property
    def lightmap_size(self) -> tuple[int, int]:
        h, w = self.bake["samples"].shape[1:3]
        return w, h

    def decoded(self, prefilter: str) -> np.ndarray:
        """(K, H*W*3) float32 dequantized coefficients (CPU reconstruction), cached."""
        from viewer.codec.codecfile import decoded_coeffs

        if prefilter not in self._decoded:
            c = decoded_coeffs(self.coeff_meta, self.coeffs[prefilter])
            self._decoded[prefilter] = np.ascontiguousarray(c.reshape(c.shape[0], -1))
        return self._decoded[prefilter]


def _cached_encoding(bake_path: Path, bake_meta, bake_arrays, keep, quantizer, prefilter, progress, log):
    from viewer import cache
    from viewer.assets import write_npz
    from viewer.budget import MemoryBudgetError
    from viewer.codec.codecfile import encode_bake, read_coeffs
    from viewer.progress import progress_bar

    path = bake_path.with_name(f"{bake_path.stem}-k{keep}-{quantizer}-{prefilter}.npz")
    if path.exists():
        try:
            meta, arrays = read_coeffs(path)
            if meta["K"] == keep and meta["quantizer"] == quantizer and meta["prefilter"] == prefilter:
                cache.touch(path)
                return meta, arrays
        except MemoryBudgetError:
            raise
        except UserError as exc:
            print(f"dynlight: warning: {exc}; encoding again", file=sys.stderr)
    log(f"encode: K = {keep}, {quantizer}, prefilter {prefilter} (first use; cached)")
    h = bake_arrays["samples"].shape[1]
    with progress_bar(h, "encode", progress, unit="row") as bar:
        meta, arrays = encode_bake(bake_meta, bake_arrays, keep, quantizer, prefilter, progress=bar.update)
    write_npz(path, arrays, meta)
    cache.touch(path)
    cache.enforce_cap(just_written=path, log=log)
    return meta, arrays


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
    from viewer.codec.codecfile import check_encode_options, encode_memory_bytes
    from viewer.scene import load_scene

    if bake_file is None:  # refuse what cannot be encoded or fit before the scene loads and bakes
        settings = settings or BakeSettings()
        n, res = settings.samples, settings.resolution
        check_encode_options(n, min(constants.COEFFS, n) if keep is None else keep, quantizer, "none")
        check_memory(encode_memory_bytes(n, res, res, min(constants.COEFFS, n) if keep is None else keep, "blur5"),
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
    coeffs = {}
    meta = None
    for prefilter in ("none", "blur5"):
        m, arrays = _cached_encoding(path if bake_file is None else _user_bake_key_path(path), bake_meta, bake,
                                     keep, quantizer, prefilter, progress, log)
        coeffs[prefilter] = arrays
        meta = meta or m
    return ViewData(scene=scene, bake_meta=bake_meta, bake=bake, coeff_meta=meta, coeffs=coeffs)


def _user_bake_key_path(bake_file: Path) -> Path:
    """Where the encodings of a user's bake file are cached: named after the file's contents."""
    import hashlib

    from viewer.cache import cache_dir

    digest = hashlib.sha256()
    with open(bake_file, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return cache_dir() / f"user-{digest.hexdigest()[:20]}.npz"
