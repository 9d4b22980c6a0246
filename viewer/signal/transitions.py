"""A bake's sun-visibility transitions as stored, and their evaluation at any phase.

The representation the bake's transition search (viewer/bake/transitions.py) writes and the
``sunvis`` codec and mode read: per texel, the count v0 of its M jittered points that see the sun at
p = 0 and a run of ramps (start, end, delta), each a change of delta points spread linearly over
[start, end]. V_sun(p) = (v0 + sum of delta x share done) / M. GL-free, below both the bake and the
codecs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viewer.errors import UserError

KEYS = ("sunvis_v0", "sunvis_offset", "sunvis_count", "sunvis_start", "sunvis_end", "sunvis_delta")


def v0_dtype(points: int):
    return np.dtype(np.uint8) if points <= 255 else np.dtype(np.uint16)


def delta_dtype(points: int):
    return np.dtype(np.int8) if points <= 127 else np.dtype(np.int16)


@dataclass
class SunVis:
    """A bake's sun-visibility transitions (KEYS), with M = ``points`` jittered points per texel."""

    points: int
    v0: np.ndarray  # (H, W) visible points at p = 0
    offset: np.ndarray  # (H, W) int32
    count: np.ndarray  # (H, W) int32
    start: np.ndarray  # (L,) float32
    end: np.ndarray  # (L,) float32
    delta: np.ndarray  # (L,) int8 / int16

    @property
    def shape(self):
        return self.v0.shape


def load(meta: dict, arrays: dict, source: str = "bake file") -> SunVis:
    """The sun-visibility transitions of a bake ((meta, arrays) from read_bake); a one-line
    UserError where the bake lacks them (a bake from elsewhere, or made without the search)."""
    missing = [k for k in KEYS if k not in arrays]
    if missing or not isinstance(meta.get("sunvis"), dict):
        raise UserError(f"{source} has no sun-visibility transitions ({', '.join(missing) or 'meta.sunvis'} "
                        f"missing): bake it again with dynlight bake (the transition search is on by default)")
    return SunVis(points=int(meta["sunvis"]["points"]), v0=arrays["sunvis_v0"], offset=arrays["sunvis_offset"],
                  count=arrays["sunvis_count"], start=arrays["sunvis_start"], end=arrays["sunvis_end"],
                  delta=arrays["sunvis_delta"])


def ramp_values(start: np.ndarray, end: np.ndarray, phase: float) -> np.ndarray:
    """(L,) float64: each ramp's share done at ``phase``: 0 up to start, 1 from end on, linear
    between (start == end: a step at start)."""
    s, e = start.astype(np.float64), end.astype(np.float64)
    p = float(phase)
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = (p - s) / (e - s)
    return np.where(p >= e, 1.0, np.where(p <= s, 0.0, inside))


def sun_visibility_at(sunvis: SunVis, phase: float) -> np.ndarray:
    """V_sun of every atlas texel at ``phase`` in [0, 1] (1: the cycle's end, sunset), (H, W)
    float32: (v0 + sum of the texel's ramps' delta x their share done) / M, clamped to [0, 1].
    Exactly the bake's V_sun (k / M) at each sample phase where the texel faces the sun."""
    p = float(phase)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"phase must be in [0, 1], got {phase}")
    contrib = sunvis.delta.astype(np.float64) * ramp_values(sunvis.start, sunvis.end, p)
    c = np.concatenate([[0.0], np.cumsum(contrib)])
    off = sunvis.offset.astype(np.int64)
    total = c[off + sunvis.count] - c[off]
    # clamped: overlapping ramps of opposite signs (each widened by half a step) can overshoot a
    # little between samples; at the samples V is a whole number of points in [0, M] anyway
    return np.clip((sunvis.v0.astype(np.float64) + total) / sunvis.points, 0.0, 1.0).astype(np.float32)


def distribution(counts: np.ndarray) -> dict:
    """Median, 99th percentile, 99.9th, max and mean of per-texel transition counts, and the share of
    texels with more than k for k = 2, 4, 6, 8, 12, 16."""
    counts = np.asarray(counts)
    if counts.size == 0:
        return {"texels": 0}
    return {"texels": int(counts.size), "mean": float(counts.mean()), "median": float(np.median(counts)),
            "p99": float(np.percentile(counts, 99)), "p999": float(np.percentile(counts, 99.9)),
            "max": int(counts.max()),
            "share_above": {str(k): float((counts > k).mean()) for k in (2, 4, 6, 8, 12, 16)}}


# --- reading and checking the keys (viewer/bake/bakefile.py) ------------------------------------

def expect(path, meta: dict, headers: dict, h: int, w: int) -> list[str]:
    """The sunvis keys to read from a bake file, checked by their headers; [] where it has none."""
    present = [k for k in KEYS if k in headers]
    if not present:
        return []
    if len(present) != len(KEYS):
        raise UserError(f"bake file {path} has {', '.join(present)} but lacks "
                        f"{', '.join(k for k in KEYS if k not in headers)}: corrupt")
    sv = meta.get("sunvis")
    points = sv.get("points") if isinstance(sv, dict) else None
    if not isinstance(points, int) or isinstance(points, bool) or not 1 <= points <= 256:
        raise UserError(f"bake file {path} has sun-visibility transitions but no valid meta.sunvis.points")
    lengths = {headers[k].shape for k in ("sunvis_start", "sunvis_end", "sunvis_delta")}
    want = {"sunvis_v0": (v0_dtype(points), (h, w)), "sunvis_offset": (np.dtype(np.int32), (h, w)),
            "sunvis_count": (np.dtype(np.int32), (h, w)), "sunvis_start": (np.dtype(np.float32), None),
            "sunvis_end": (np.dtype(np.float32), None), "sunvis_delta": (delta_dtype(points), None)}
    for key, (dtype, shape) in want.items():
        header = headers[key]
        bad_shape = header.shape != shape if shape is not None else len(header.shape) != 1
        if header.dtype != dtype or bad_shape:
            raise UserError(f"bake file {path}: {key!r} is {header.dtype}{list(header.shape)}, expected "
                            f"{dtype}{list(shape) if shape else '[L]'}")
    if len(lengths) != 1:
        raise UserError(f"bake file {path}: sunvis_start, sunvis_end and sunvis_delta differ in length")
    return list(KEYS)


def check_values(path, meta: dict, arrays: dict) -> None:
    """Values the headers cannot show: ranges inside the flat arrays, phases ordered in [0, 1],
    V within [0, M] at the start and the end of every texel's ramps."""
    if "sunvis_v0" not in arrays:
        return
    sv = load(meta, arrays, f"bake file {path}")
    length = len(sv.start)
    off, cnt = sv.offset.astype(np.int64), sv.count.astype(np.int64)
    if (off < 0).any() or (cnt < 0).any() or (off + cnt > length).any():
        raise UserError(f"bake file {path}: sunvis_offset/sunvis_count name ranges outside the {length} transitions")
    s, e = sv.start, sv.end
    if not (np.all(s >= 0) and np.all(e <= 1) and np.all(s <= e)):
        raise UserError(f"bake file {path}: sunvis_start/sunvis_end must be phases with 0 <= start <= end <= 1")
    if (sv.v0 > sv.points).any():
        raise UserError(f"bake file {path}: sunvis_v0 exceeds the {sv.points} points of a texel")
    c = np.concatenate([[0], np.cumsum(sv.delta.astype(np.int64))])
    final = sv.v0.astype(np.int64) + c[off + cnt] - c[off]
    if (final < 0).any() or (final > sv.points).any():
        raise UserError(f"bake file {path}: a texel's sun-visibility transitions leave [0, {sv.points}] points")
