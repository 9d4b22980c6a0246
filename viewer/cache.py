"""The bake cache: the main job bakes the default scene once and reuses the file.

Files live in ``$DYNLIGHT_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/dynlight``, else
``~/.cache/dynlight``. A file's name carries a hash of everything that determines its
contents (the scene's identity: a hash of everything loaded from it, every buffer and image
included; the bake settings, file version, lighting constants), so changing any
of them bakes anew. A cached file is read and validated in full (zip CRCs, keys, shapes,
meta) before it is used; a truncated or corrupt one is reported, removed and rebuilt.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

from viewer import constants
from viewer.assets import read_bake
from viewer.errors import UserError


def cache_dir() -> Path:
    env = os.environ.get(constants.CACHE_ENV)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "dynlight"


def bake_key(scene, settings) -> str:
    """A hash of everything that determines a bake's bytes."""
    identity = {
        "format": constants.BAKE_FORMAT,
        "version": constants.BAKE_VERSION,
        "algorithm": constants.BAKE_ALGORITHM,
        "scene": scene.identity,
        "settings": settings.as_meta(),
        "lighting": [constants.SUN_RGB, constants.SKY_RGB, constants.SKY_NIGHT_FRACTION,
                     constants.RAY_OFFSET_REL, constants.ATLAS_PADDING, constants.JITTER_SEED,
                     constants.SAMPLE_ENCODING],
    }
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:20]


def cached_bake_path(scene, settings) -> Path:
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in scene.name)[:40]
    return cache_dir() / f"bake-{safe}-{settings.resolution}-{settings.samples}-{bake_key(scene, settings)}.npz"


def load_or_bake(scene, settings, progress: bool = True, log=print):
    """(path, meta, arrays) of the bake of ``scene``: from the cache if a valid file is there."""
    from viewer.bake import bake, write_bake

    path = cached_bake_path(scene, settings)
    if path.exists():
        try:
            meta, arrays = read_bake(path)
            if meta.get("scene_identity") != scene.identity or meta.get("N") != settings.samples \
                    or meta.get("resolution") != settings.resolution:
                raise UserError(f"cached bake {path} does not match its key")
            log(f"bake: using cached {path}")
            return path, meta, arrays
        except UserError as exc:
            print(f"dynlight: warning: {exc}; baking again", file=sys.stderr)
            path.unlink(missing_ok=True)
    log(f"bake: {scene.name} at {settings.resolution}x{settings.resolution}, {settings.samples} samples "
        f"(first use; cached in {path.parent})")
    result = bake(scene, settings, progress=progress)
    write_bake(path, result)
    return path, result.meta, result.arrays
