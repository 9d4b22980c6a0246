"""The bake file's format (docs/formats.md, "Bake files"): its entries, their checks, reading and
writing. The container itself (an npz archive with a JSON meta entry, atomic and deterministic
writes, reads that never unpickle) is viewer/assets.py; the codecs' files are viewer/codec/codecfile.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viewer import constants
from viewer.assets import read_npz, write_npz
from viewer.errors import UserError
from viewer.signal import transitions  # optional entries: the sun-visibility transitions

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
    meta, arrays = read_npz(path, kind="bake file", expect=lambda m, h: _bake_expect(path, m, h))
    _check_bake_values(path, arrays)
    transitions.check_values(path, meta, arrays)
    return meta, arrays


def write_bake(path: Path, result) -> None:
    """Write a bake file from a viewer.bake.BakeResult, atomically."""
    write_npz(Path(path), result.arrays, result.meta)
