"""The bake cache: the main job bakes the default scene once and reuses the file.

Files live in ``$DYNLIGHT_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/dynlight`` (an absolute
path; a relative one is ignored, as the XDG base directory spec says), else
``~/.cache/dynlight``. A file's name carries a hash of everything that determines its
contents (the scene's identity: a hash of everything loaded from it, every buffer and image
included; the bake settings, file version, lighting constants), so changing any
of them bakes anew. A cached file is read and validated in full (zip CRCs, keys, shapes,
meta) before it is used; a truncated or corrupt one is reported, removed and rebuilt.

Entries are the bakes (``bake-*.npz``) and their encodings (``bake-*-k*.npz``, ``user-*.npz``
for a ``--bake-file``'s). Using an entry touches its modification time (its "last use"); after
each write the least recently used entries are removed until the cache holds at most
``$DYNLIGHT_CACHE_MAX_GB`` (default 4) GB, never the one just written or one this process uses.
Temporary files that a killed write left behind (``.NAME.npz.*.tmp``, unchanged for an hour)
are removed whenever the cache is used.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import stat
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from viewer import constants
from viewer.bake.bakefile import read_bake
from viewer.budget import MemoryBudgetError
from viewer.errors import UserError


CACHE_MAX_ENV = "DYNLIGHT_CACHE_MAX_GB"
CACHE_MAX_GB = 4.0  # default size cap (decimal GB)
STALE_TEMP_S = 3600.0  # a temporary file unchanged this long has lost its writer
_ENTRY = re.compile(r"(bake|user)-[\w-]+\.npz")  # what the cache writes (names are sanitised)
_TEMP = re.compile(r"\.(bake|user)-[\w-]+\.npz\.\w+\.tmp")  # assets.temp_beside's
_in_use: set[Path] = set()  # entries this process has read or written: never evicted by it


def cache_dir() -> Path:
    env = os.environ.get(constants.CACHE_ENV)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "dynlight"


def cache_max_bytes() -> int:
    text = os.environ.get(CACHE_MAX_ENV)
    if not text:
        return int(CACHE_MAX_GB * 1e9)
    try:
        gb = float(text)
    except ValueError:
        gb = math.nan
    if not (math.isfinite(gb) and gb >= 0):
        raise UserError(f"{CACHE_MAX_ENV} must be a number of GB >= 0, got {text!r}")
    return int(gb * 1e9)


@dataclass(frozen=True)
class Entry:
    path: Path
    size: int  # bytes
    last_use: float  # seconds since the epoch (the file's modification time)


def entries(folder: Path | None = None) -> list[Entry]:
    """The cache's entries, least recently used first (regular files named as the cache names them)."""
    folder = cache_dir() if folder is None else folder
    found = []
    with contextlib.suppress(FileNotFoundError, NotADirectoryError):
        for item in os.scandir(folder):
            if _ENTRY.fullmatch(item.name) and item.is_file(follow_symlinks=False):
                with contextlib.suppress(FileNotFoundError):
                    st = item.stat(follow_symlinks=False)
                    found.append(Entry(Path(item.path), st.st_size, st.st_mtime))
    return sorted(found, key=lambda e: (e.last_use, e.path.name))


def touch(path: Path) -> None:
    """Mark ``path`` as used now (its last use) and in use by this process."""
    path = Path(path)
    _in_use.add(path.absolute())
    with contextlib.suppress(FileNotFoundError):
        os.utime(path)


def sweep_stale_temps(folder: Path | None = None, max_age_s: float = STALE_TEMP_S) -> list[Path]:
    """Remove temporary files of the cache's writes unchanged for ``max_age_s`` (a killed writer's)."""
    folder = cache_dir() if folder is None else folder
    removed, now = [], time.time()
    with contextlib.suppress(FileNotFoundError, NotADirectoryError):
        for item in os.scandir(folder):
            if not _TEMP.fullmatch(item.name):
                continue
            with contextlib.suppress(FileNotFoundError):
                st = item.stat(follow_symlinks=False)
                if stat.S_ISREG(st.st_mode) and now - st.st_mtime > max_age_s:
                    os.unlink(item.path)
                    removed.append(Path(item.path))
    return removed


def enforce_cap(just_written: Path | None = None, log=None) -> list[Entry]:
    """Remove least recently used entries until the cache holds at most the cap; never
    ``just_written`` or an entry this process uses. Returns what was removed."""
    cap = cache_max_bytes()
    keep = set(_in_use)
    if just_written is not None:
        keep.add(Path(just_written).absolute())
    found = entries()
    total = sum(e.size for e in found)
    removed = []
    for e in found:
        if total <= cap:
            break
        if e.path.absolute() in keep:
            continue
        with contextlib.suppress(FileNotFoundError):
            e.path.unlink()
        total -= e.size
        removed.append(e)
    if removed and log is not None:
        from viewer.budget import format_bytes

        log(f"cache: removed {len(removed)} least recently used entries ({format_bytes(sum(e.size for e in removed))}) "
            f"to stay under {format_bytes(cap)} ({CACHE_MAX_ENV})")
    return removed


def clear() -> tuple[int, int]:
    """Remove every entry (and stale temporary file). Returns (entries removed, bytes)."""
    count = size = 0
    for e in entries():
        with contextlib.suppress(FileNotFoundError):
            e.path.unlink()
            count, size = count + 1, size + e.size
    sweep_stale_temps()
    return count, size


def bake_key(scene, settings) -> str:
    """A hash of everything that determines a bake's bytes."""
    identity = {
        "format": constants.BAKE_FORMAT,
        "version": constants.BAKE_VERSION,
        "algorithm": constants.BAKE_ALGORITHM,
        "scene": scene.identity,
        "settings": settings.as_meta(),
        "light": settings.light().identity(),
        "lighting": [constants.RAY_OFFSET_REL, constants.ATLAS_PADDING, constants.JITTER_SEED,
                     constants.SAMPLE_ENCODING],
        "indirect": [constants.BOUNCE_COEFFS, constants.BOUNCE_BLUR, constants.BOUNCE_BLUR_PASSES,
                     constants.BACKFACE_INVALID, constants.EMISSION_LIGHT_SAMPLES, constants.EMISSION_NEAR_TEXELS,
                     constants.SEGMENT_OWN_CHART_PASSES, constants.STRADDLE_WINDOW],
        "sunvis": [constants.SUNVIS_BISECTION_STEPS, constants.SUNVIS_RAMP_TOLERANCE],
    }
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:20]


def cached_bake_path(scene, settings) -> Path:
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in scene.name)[:40]
    return cache_dir() / f"bake-{safe}-{settings.resolution}-{settings.samples}-{bake_key(scene, settings)}.npz"


def load_or_bake(scene, settings, progress: bool = True, log=print):
    """(path, meta, arrays) of the bake of ``scene``: from the cache if a valid file is there."""
    from viewer.bake import bake

    path = cached_bake_path(scene, settings)
    sweep_stale_temps(path.parent)
    if path.exists():
        try:
            meta, arrays = read_bake(path)
            if meta.get("scene_identity") != scene.identity or meta.get("N") != settings.samples \
                    or meta.get("resolution") != settings.resolution:
                raise UserError(f"cached bake {path} does not match its key")
            log(f"bake: using cached {path}")
            touch(path)
            return path, meta, arrays
        except MemoryBudgetError:
            raise  # the file may be fine: keep it
        except UserError as exc:
            print(f"dynlight: warning: {exc}; baking again", file=sys.stderr)
            path.unlink(missing_ok=True)
    log(f"bake: {scene.name} at {settings.resolution}x{settings.resolution}, {settings.samples} samples "
        f"(first use; cached in {path.parent})")
    result = bake(scene, settings, progress=progress, out=path)
    touch(path)
    enforce_cap(just_written=path, log=log)
    return path, result.meta, result.arrays
