"""Reading and writing dynlight's files: npz archives with a JSON ``meta`` entry.

* Writes are atomic: a temporary file in the target's folder, fsync, then ``os.replace``;
  an interrupted write leaves the old file (or none), never a broken one.
* Writes are deterministic: zip entries carry a fixed timestamp, so the same arrays give
  identical bytes.
* Reads never unpickle (``allow_pickle=False``), check every member's header (key, shape,
  dtype, declared size against the zip's and the memory budget) before reading any data, read
  the entries in full (so zip CRCs are checked) and validate their values; anything wrong
  raises :class:`UserError`.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from viewer import constants
from viewer.errors import UserError

_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def _umask_from_proc() -> int | None:
    """The process umask from /proc/self/status (Linux >= 4.7), or None."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return None


def _umask_at_import() -> int:
    mask = _umask_from_proc()
    if mask is None:  # read once, while importing (os.umask can only be read by setting it)
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


_IMPORT_UMASK = _umask_at_import()


def current_umask() -> int:
    """The umask, without changing it (os.umask(0) would race with other threads creating files)."""
    mask = _umask_from_proc()
    return _IMPORT_UMASK if mask is None else mask


def temp_beside(target: Path) -> Path:
    """A new empty temporary file in ``target``'s folder (made if missing)."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    return Path(tmp)


def commit_temp(tmp: Path, target: Path) -> None:
    """Give ``tmp`` the usual permissions, fsync it and rename it over ``target``."""
    os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes 0600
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


MAX_ENTRIES = 64  # members of an npz archive; dynlight's files have about a dozen
META_MAX_BYTES = 16 << 20  # the JSON meta entry (a few kB in practice)
DEFLATE_MAX_RATIO = 1032  # deflate cannot expand more than this (zlib's FAQ); a member declaring
#                           more is not what it claims
_READABLE_KINDS = "biufU"  # bool, integers, floats, and the meta string: never objects or records


@dataclass(frozen=True)
class EntryHeader:
    """What an npz member declares in its .npy header, read without reading its data."""

    key: str
    shape: tuple
    dtype: np.dtype
    nbytes: int
    info: zipfile.ZipInfo


def _entry_header(zf: zipfile.ZipFile, info: zipfile.ZipInfo, path: Path, kind: str) -> EntryHeader:
    name = info.filename
    if not name.endswith(".npy") or "/" in name:
        raise UserError(f"{kind} {path} has an unexpected member {name!r}: not a dynlight file")
    key = name[:-4]
    if info.flag_bits & 0x1:
        raise UserError(f"{kind} {path}: member {name!r} is encrypted")
    if info.compress_type == zipfile.ZIP_STORED:
        if info.file_size != info.compress_size:
            raise UserError(f"{kind} {path}: stored member {name!r} declares {info.file_size} bytes but holds "
                            f"{info.compress_size}: corrupt")
    elif info.compress_type == zipfile.ZIP_DEFLATED:
        if info.file_size > DEFLATE_MAX_RATIO * info.compress_size + 1024:
            raise UserError(f"{kind} {path}: member {name!r} declares {info.file_size} bytes from "
                            f"{info.compress_size} compressed, more than deflate can expand (a zip bomb?)")
    else:
        raise UserError(f"{kind} {path}: member {name!r} uses zip compression method {info.compress_type}; "
                        "dynlight reads stored or deflated members")
    with zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran_order, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, fortran_order, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            raise ValueError(f"unsupported .npy format version {version}")
        header_len = fh.tell()
    if dtype.hasobject:
        raise UserError(f"{kind} {path} holds object arrays, which dynlight never loads ({key!r})")
    if dtype.kind not in _READABLE_KINDS or dtype.fields is not None or dtype.subdtype is not None:
        raise UserError(f"{kind} {path}: {key!r} has dtype {dtype}, which no dynlight file holds")
    nbytes = math.prod(shape) * dtype.itemsize
    if header_len + nbytes != info.file_size:
        raise UserError(f"{kind} {path}: {key!r} declares {dtype}{list(shape)} ({nbytes} bytes) but the member "
                        f"holds {info.file_size - header_len}: corrupt")
    return EntryHeader(key, tuple(shape), dtype, nbytes, info)


def _open_zip(path: Path, kind: str) -> zipfile.ZipFile:
    if not path.is_file():
        raise UserError(f"{kind} not found: {path}")
    if not zipfile.is_zipfile(path):
        raise UserError(f"{kind} {path} is not an npz archive (truncated or corrupt)")
    return zipfile.ZipFile(path)


def _headers(zf: zipfile.ZipFile, path: Path, kind: str) -> dict[str, EntryHeader]:
    infos = zf.infolist()
    if len(infos) > MAX_ENTRIES:
        raise UserError(f"{kind} {path} has {len(infos)} members; dynlight's files have at most {MAX_ENTRIES}")
    headers = {}
    for info in infos:
        header = _entry_header(zf, info, path, kind)
        if header.key in headers:
            raise UserError(f"{kind} {path} has two {header.key!r} members: corrupt")
        headers[header.key] = header
    return headers


@contextlib.contextmanager
def _corrupt_as_user_error(path: Path, kind: str):
    try:
        yield
    except UserError:
        raise
    except ValueError as exc:
        if "allow_pickle" in str(exc) or "Object arrays" in str(exc):
            raise UserError(f"{kind} {path} holds object arrays, which dynlight never loads") from None
        raise UserError(f"{kind} {path} is corrupt: {exc}") from None
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error, KeyError, SyntaxError) as exc:
        raise UserError(f"{kind} {path} is truncated or corrupt ({type(exc).__name__}: {exc})") from None


def npz_headers(path: Path, kind: str = "file") -> dict[str, EntryHeader]:
    """Every member's declared key, shape, dtype and size, without reading any data."""
    path = Path(path)
    with _corrupt_as_user_error(path, kind), _open_zip(path, kind) as zf:
        return _headers(zf, path, kind)


def _read_meta(zf, headers, path: Path, kind: str) -> dict:
    header = headers.get("meta")
    if header is None:
        raise UserError(f"{kind} {path} has no 'meta' entry: not a dynlight file")
    if header.shape != () or header.dtype.kind != "U" or header.nbytes > META_MAX_BYTES:
        raise UserError(f"{kind} {path} has a malformed 'meta' entry: not a JSON string of at most "
                        f"{META_MAX_BYTES >> 20} MiB")
    with zf.open(header.info) as fh:
        meta_arr = np.lib.format.read_array(fh, allow_pickle=False)
    try:
        meta = json.loads(str(meta_arr[()]))
        if not isinstance(meta, dict):
            raise ValueError("meta is not a JSON object")
    except ValueError as exc:
        raise UserError(f"{kind} {path} has a malformed 'meta' entry: {exc}") from None
    return meta


def read_npz(path: Path, kind: str = "file", expect=None) -> tuple[dict, dict[str, np.ndarray]]:
    """Read an npz file into memory, checking every member's header before reading any data.

    Returns (meta, arrays). ``expect(meta, headers)`` (optional) checks the declared shapes and
    dtypes against the file's format (raising UserError) and returns the keys to read; without it
    every member is read. The declared sizes must match the zip's, deflate's expansion limit and,
    in total, the memory budget (viewer/budget.py), so a crafted header or a zip bomb is a one-line
    error before anything big is allocated. Raises UserError for a missing, truncated or corrupt
    file, object arrays, or a missing or malformed ``meta``.
    """
    from viewer.budget import check_memory

    path = Path(path)
    with _corrupt_as_user_error(path, kind), _open_zip(path, kind) as zf:
        headers = _headers(zf, path, kind)
        meta = _read_meta(zf, headers, path, kind)
        keys = [k for k in headers if k != "meta"] if expect is None else list(expect(meta, headers))
        total = sum(headers[k].nbytes for k in keys)
        check_memory(total, f"reading {kind} {path}", "its members declare more than fits (a smaller file, "
                     "more memory, or not what it claims)")
        arrays = {}
        for key in keys:
            with zf.open(headers[key].info) as fh:
                arrays[key] = np.lib.format.read_array(fh, allow_pickle=False)
    return meta, arrays


# --- bake files (docs/formats.md) -------------------------------------------------------

BAKE_KEYS = {
    # key: (dtype, shape as a function of (N, H, W)); meanings in docs/formats.md
    "samples": (np.uint8, lambda n, h, w: (n, h, w, 3)),
    "phase": (np.float32, lambda n, h, w: (n,)),
    "toward_sun": (np.float32, lambda n, h, w: (n, 3)),
    "position": (np.float32, lambda n, h, w: (h, w, 3)),
    "normal": (np.float32, lambda n, h, w: (h, w, 3)),
    "mask": (np.bool_, lambda n, h, w: (h, w)),
    # extensions (docs/formats.md allows them): sky visibility per texel, lightmap UVs per corner
    "sky_visibility": (np.float32, lambda n, h, w: (h, w)),
}
BAKE_OPTIONAL_KEYS = {
    # written since dynlight 0.2; bakes made elsewhere may lack them
    "albedo": (np.float32, lambda n, h, w: (h, w, 3)),  # linear albedo of each texel (dilated)
    "chart": (np.int32, lambda n, h, w: (h, w)),  # atlas chart of each texel (dilated; -1: none)
}


BAKE_MAX_SAMPLES = 4096  # the bake's limits (BakeSettings.validate), and so the format's
BAKE_MAX_SIDE = 8192
UNIT_TOLERANCE = 1e-3  # |length - 1| of a stored unit vector (float32 normals are within ~1e-7)
PHASE_TOLERANCE = 1e-6  # |phase[i] - i / N| (float32 rounding is below 2^-24)


def _bake_expect(path: Path, meta: dict, headers: dict) -> list[str]:
    """Check a bake file's meta and declared shapes and dtypes (before reading); the keys to read."""
    if meta.get("format") != constants.BAKE_FORMAT:
        raise UserError(f"bake file {path} has format {meta.get('format')!r}, expected {constants.BAKE_FORMAT!r}")
    if meta.get("version") != constants.BAKE_VERSION:
        raise UserError(f"bake file {path} has version {meta.get('version')!r}; this dynlight reads "
                        f"version {constants.BAKE_VERSION} (bake it again)")
    if meta.get("encoding") != constants.SAMPLE_ENCODING:
        raise UserError(f"bake file {path} has unknown sample encoding {meta.get('encoding')!r}")
    samples = headers.get("samples")
    if samples is None or len(samples.shape) != 4:
        raise UserError(f"bake file {path} lacks a (N, H, W, 3) 'samples' array")
    n, h, w = samples.shape[:3]
    if not (1 <= n <= BAKE_MAX_SAMPLES and 1 <= h <= BAKE_MAX_SIDE and 1 <= w <= BAKE_MAX_SIDE):
        raise UserError(f"bake file {path}: 'samples' is {list(samples.shape)}; the format allows N <= "
                        f"{BAKE_MAX_SAMPLES} samples of at most {BAKE_MAX_SIDE}x{BAKE_MAX_SIDE} texels")
    keys = []
    for key, (dtype, shape_of) in {**BAKE_KEYS, **BAKE_OPTIONAL_KEYS}.items():
        header = headers.get(key)
        if header is None:
            if key in BAKE_OPTIONAL_KEYS:
                continue
            raise UserError(f"bake file {path} lacks the {key!r} array")
        if header.dtype != dtype or header.shape != shape_of(n, h, w):
            raise UserError(f"bake file {path}: {key!r} is {header.dtype}{list(header.shape)}, expected "
                            f"{np.dtype(dtype)}{list(shape_of(n, h, w))}")
        keys.append(key)
    uv = headers.get("uv")
    if uv is None or uv.dtype != np.float32 or len(uv.shape) != 3 or uv.shape[1:] != (3, 2):
        raise UserError(f"bake file {path} lacks a (F, 3, 2) float32 'uv' array")
    from viewer.bake import transitions  # optional: the sun-visibility transitions

    return keys + ["uv"] + transitions.expect(path, meta, headers, h, w)


def _check_unit(path: Path, key: str, vectors: np.ndarray, where=None) -> None:
    """Unit length (within UNIT_TOLERANCE) at ``where`` (all if None); elsewhere unit or zero."""
    length = np.sqrt(np.einsum("...i,...i->...", vectors, vectors, dtype=np.float32))
    unit = np.abs(length - 1.0) <= UNIT_TOLERANCE
    ok = unit if where is None else np.where(where, unit, unit | (length == 0.0))
    if not ok.all():
        bad = np.argwhere(~ok)[0]
        raise UserError(f"bake file {path}: {key!r} must hold unit vectors"
                        f"{'' if where is None else ' on covered texels'}; {key}{list(map(int, bad))} has length "
                        f"{float(length[tuple(bad)]):.6g}")


def _check_bake_values(path: Path, arrays: dict) -> None:
    """Values a bake's shapes cannot show: finite, unit where unit, phase[i] == i / N (docs/formats.md)."""
    for key, arr in arrays.items():
        if arr.dtype.kind == "f" and not np.isfinite(arr).all():
            bad = np.argwhere(~np.isfinite(arr))[0]
            raise UserError(f"bake file {path}: {key!r} holds non-finite values (at {list(map(int, bad))})")
    n = arrays["samples"].shape[0]
    phase = arrays["phase"].astype(np.float64)
    wrong = np.abs(phase - np.arange(n) / n) > PHASE_TOLERANCE
    if wrong.any():
        i = int(np.argmax(wrong))
        raise UserError(f"bake file {path}: sample i of N must be at phase i / N (docs/formats.md); phase[{i}] is "
                        f"{phase[i]:.9g}, not {i}/{n}")
    _check_unit(path, "toward_sun", arrays["toward_sun"])
    _check_unit(path, "normal", arrays["normal"], where=arrays["mask"])


def read_bake(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """Read and validate a bake file. Returns (meta, arrays); raises UserError if invalid.

    The meta and every member's declared shape and dtype are checked before any data is read;
    then the values: finite floats, unit normals (on covered texels; zero elsewhere is allowed)
    and sun directions, phase[i] == i / N.
    """
    path = Path(path)
    from viewer.bake import transitions

    meta, arrays = read_npz(path, kind="bake file", expect=lambda m, h: _bake_expect(path, m, h))
    _check_bake_values(path, arrays)
    transitions.check_values(path, meta, arrays)
    return meta, arrays
