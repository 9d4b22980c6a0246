"""Reading and writing dynlight's files: npz archives with a JSON ``meta`` entry.

* Writes are atomic: a temporary file in the target's folder, fsync, then ``os.replace``;
  an interrupted write leaves the old file (or none), never a broken one.
* Writes are deterministic: zip entries carry a fixed timestamp, so the same arrays give
  identical bytes.
* Reads never unpickle (``allow_pickle=False``), read every entry in full (so zip CRCs are
  checked) and validate keys, shapes and dtypes; anything wrong raises :class:`UserError`.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from viewer import constants
from viewer.errors import UserError

_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def temp_beside(target: Path) -> Path:
    """A new empty temporary file in ``target``'s folder (made if missing)."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    return Path(tmp)


def commit_temp(tmp: Path, target: Path) -> None:
    """Give ``tmp`` the usual permissions, fsync it and rename it over ``target``."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, target)


@contextlib.contextmanager
def atomic_path(target: Path):
    """Yield a temporary path beside ``target``; on success rename it over ``target``.

    On any exception (KeyboardInterrupt included) the temporary file is removed and the
    target is left untouched.
    """
    tmp = temp_beside(target)
    try:
        yield tmp
        commit_temp(tmp, Path(target))
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(target: Path, blob: bytes) -> None:
    with atomic_path(target) as tmp:
        Path(tmp).write_bytes(blob)


def write_npz(target: Path, arrays: dict[str, np.ndarray], meta: dict,
              compresslevel: int = constants.NPZ_COMPRESSLEVEL) -> None:
    """Write ``arrays`` plus ``meta`` (JSON string) as an npz file, atomically, deterministically."""
    with atomic_path(target) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=compresslevel,
                             allowZip64=True) as zf:
            entries = {"meta": np.asarray(json.dumps(meta, sort_keys=True))}
            entries.update(arrays)
            for key, value in entries.items():
                value = np.asanyarray(value)
                if value.dtype == object:
                    raise ValueError(f"refusing to write object array {key!r}")
                info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_EPOCH)
                info.compress_type = zipfile.ZIP_DEFLATED
                # without this, entries of a hand-made ZipInfo use zlib's default level 6
                for attr in ("compress_level", "_compresslevel"):  # Python >= 3.13, older
                    if attr in type(info).__slots__:
                        setattr(info, attr, compresslevel)
                        break
                info.external_attr = 0o644 << 16
                with zf.open(info, "w", force_zip64=True) as fh:
                    np.lib.format.write_array(fh, np.asarray(value, order="C"), allow_pickle=False)


def read_npz(path: Path, kind: str = "file") -> tuple[dict, dict[str, np.ndarray]]:
    """Read every entry of an npz file into memory. Returns (meta, arrays).

    Raises UserError for a missing, truncated or corrupt file, object arrays, or a missing
    or malformed ``meta``.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{kind} not found: {path}")
    if not zipfile.is_zipfile(path):
        raise UserError(f"{kind} {path} is not an npz archive (truncated or corrupt)")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except ValueError as exc:
        if "allow_pickle" in str(exc) or "Object arrays" in str(exc):
            raise UserError(f"{kind} {path} holds object arrays, which dynlight never loads") from None
        raise UserError(f"{kind} {path} is corrupt: {exc}") from None
    except (OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise UserError(f"{kind} {path} is truncated or corrupt ({type(exc).__name__}: {exc})") from None
    if "meta" not in arrays:
        raise UserError(f"{kind} {path} has no 'meta' entry: not a dynlight file")
    meta_arr = arrays.pop("meta")
    try:
        if meta_arr.shape != () or meta_arr.dtype.kind != "U":
            raise ValueError("meta is not a string")
        meta = json.loads(str(meta_arr[()]))
        if not isinstance(meta, dict):
            raise ValueError("meta is not a JSON object")
    except ValueError as exc:
        raise UserError(f"{kind} {path} has a malformed 'meta' entry: {exc}") from None
    return meta, arrays


# --- bake files (SPEC.md) ---------------------------------------------------------------

BAKE_KEYS = {
    # key: (dtype, shape as a function of (N, H, W)); meanings in SPEC.md and README.md
    "samples": (np.uint8, lambda n, h, w: (n, h, w, 3)),
    "phase": (np.float32, lambda n, h, w: (n,)),
    "toward_sun": (np.float32, lambda n, h, w: (n, 3)),
    "position": (np.float32, lambda n, h, w: (h, w, 3)),
    "normal": (np.float32, lambda n, h, w: (h, w, 3)),
    "mask": (np.bool_, lambda n, h, w: (h, w)),
    # extensions (SPEC.md allows them): sky visibility per texel, lightmap UVs per corner
    "sky_visibility": (np.float32, lambda n, h, w: (h, w)),
}
BAKE_OPTIONAL_KEYS = {
    # written since dynlight 0.2; bakes made elsewhere may lack them
    "albedo": (np.float32, lambda n, h, w: (h, w, 3)),  # linear albedo of each texel (dilated)
    "chart": (np.int32, lambda n, h, w: (h, w)),  # atlas chart of each texel (dilated; -1: none)
}


def read_bake(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """Read and validate a bake file. Returns (meta, arrays); raises UserError if invalid."""
    meta, arrays = read_npz(path, kind="bake file")
    if meta.get("format") != constants.BAKE_FORMAT:
        raise UserError(f"bake file {path} has format {meta.get('format')!r}, expected {constants.BAKE_FORMAT!r}")
    if meta.get("version") != constants.BAKE_VERSION:
        raise UserError(f"bake file {path} has version {meta.get('version')!r}; this dynlight reads "
                        f"version {constants.BAKE_VERSION} (bake it again)")
    if "samples" not in arrays or arrays["samples"].ndim != 4:
        raise UserError(f"bake file {path} lacks a (N, H, W, 3) 'samples' array")
    n, h, w = arrays["samples"].shape[:3]
    for key, (dtype, shape_of) in {**BAKE_KEYS, **BAKE_OPTIONAL_KEYS}.items():
        if key not in arrays:
            if key in BAKE_OPTIONAL_KEYS:
                continue
            raise UserError(f"bake file {path} lacks the {key!r} array")
        arr = arrays[key]
        if arr.dtype != dtype or arr.shape != shape_of(n, h, w):
            raise UserError(f"bake file {path}: {key!r} is {arr.dtype}{list(arr.shape)}, expected "
                            f"{np.dtype(dtype)}{list(shape_of(n, h, w))}")
    uv = arrays.get("uv")
    if uv is None or uv.dtype != np.float32 or uv.ndim != 3 or uv.shape[1:] != (3, 2):
        raise UserError(f"bake file {path} lacks a (F, 3, 2) float32 'uv' array")
    if meta.get("encoding") != constants.SAMPLE_ENCODING:
        raise UserError(f"bake file {path} has unknown sample encoding {meta.get('encoding')!r}")
    return meta, arrays
