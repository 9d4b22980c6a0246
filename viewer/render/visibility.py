"""V_sun at the frame's phase, kept up to date texel by texel (mode `sunvis`). GL-free.

The `sunvis` codec stores each texel's sun visibility as ramps (viewer/bake/transitions.py):
V(p) = clip((v0 + sum of delta x share done at p) / M, 0, 1). A ramp never straddles a sample
phase, and few texels have a ramp in any one sample interval (on thesis-room at 1024^2 about
8,000 of 1,048,576), so a frame need not rebuild every texel: between the samples i / N and
(i + 1) / N every ramp that ends by i / N is done and every ramp that starts from (i + 1) / N has
not begun, and only the interval's own ramps move. ``VisibilityTrack`` keeps

* ``done``: per texel, v0 plus the deltas of the ramps that end by the current interval's start
  (points, float64), moved on by the interval's deltas when the sun crosses a sample (and
  recomputed from scratch on a jump);
* ``image``: V at the last phase asked for, (H * W,) uint8 codes round(V x levels), what the mode
  uploads (``levels``: see ``visibility_levels``);

and at each phase rewrites only the texels whose ramps overlap the interval, evaluated exactly as
``transitions.sun_visibility_at`` does (tests/render/test_visibility.py compares them at every texel).
The rows it touched are reported, so an upload can be limited to them.
"""

from __future__ import annotations

import numpy as np

def visibility_levels(points: int) -> int:
    """The 8-bit code of V = 1 for M = ``points`` jittered points: the largest multiple of M up to
    255, so that every k / M the bake stores at the samples is a whole code (M = 8: 248, V = k / 8
    is code 31 k), and V between samples is kept to 1 / levels; 255 for M > 255."""
    m = int(points)
    return 255 if m > 255 else (255 // m) * m


CHUNK_PAIRS = 1 << 20  # (texel, ramp) pairs sorted into intervals at a time: bounds the build's scratch


class VisibilityTrack:
    def __init__(self, sunvis, samples: int):
        self.sv, self.n = sunvis, int(samples)
        self.levels = visibility_levels(sunvis.points)
        h, w = sunvis.v0.shape
        self.shape = (h, w)
        n = self.n
        count = sunvis.count.reshape(-1)
        offset = sunvis.offset.reshape(-1).astype(np.int64)
        # every (texel, ramp) pair the texels list (dilated texels list their source's ramps again)
        # (kept in the bake's own float32 and int8 and in int32 indices: 13 bytes a pair, plus 4 for
        # the interval a ramp is done by and 4 in each list below; widened where they are used)
        self.texel = np.repeat(np.arange(h * w, dtype=np.int32), count)
        pairs = len(self.texel)
        if pairs >= 2 ** 31:
            raise ValueError(f"{pairs} (texel, ramp) pairs: more than int32 indices hold")
        first = offset - np.concatenate([[0], np.cumsum(count, dtype=np.int64)[:-1]])
        ramp = np.repeat(first.astype(np.int32 if len(sunvis.start) < 2 ** 31 else np.int64), count)
        ramp += np.arange(pairs, dtype=ramp.dtype)
        self.start = np.asarray(sunvis.start)[ramp]
        self.end = np.asarray(sunvis.end)[ramp]
        self.delta = np.asarray(sunvis.delta)[ramp]
        del ramp, first
        # sample phases as the comparisons see them: interval i is grid[i] <= p < grid[i + 1]
        self.grid = np.arange(n + 1, dtype=np.float64) / n
        # the first interval by whose start a ramp is done (end <= grid[i]), 0 .. N
        self.done_from = np.empty(pairs, np.int32)
        active = [[] for _ in range(n)]  # per interval, its moving pairs (in pair order), chunk by chunk
        finished = [[] for _ in range(n + 1)]  # per done_from value, its pairs (in pair order)
        for s in range(0, pairs, CHUNK_PAIRS):  # in chunks: the float64 and int64 scratch of a chunk only
            e = min(pairs, s + CHUNK_PAIRS)
            start, end = self.start[s:e].astype(np.float64), self.end[s:e].astype(np.float64)
            done = np.searchsorted(self.grid, end, side="left").astype(np.int32)
            self.done_from[s:e] = done
            # the intervals each ramp moves in: those it overlaps (start < grid[i + 1], end > grid[i]);
            # one for the bake's ramps (a ramp never straddles a sample), none for a step on a sample
            lo = np.clip(np.searchsorted(self.grid, start, side="right") - 1, 0, n - 1)
            hi = np.clip(done - 1, 0, n - 1)
            span = np.maximum(hi - lo + 1, 0)
            pair = np.repeat(np.arange(e - s), span)
            interval = np.repeat(lo, span) + (np.arange(len(pair)) - np.repeat(np.cumsum(span) - span, span))
            keep = (start[pair] < self.grid[interval + 1]) & (end[pair] > self.grid[interval])
            pair, interval = pair[keep], interval[keep]
            _append_groups(active, (pair + s).astype(np.int32), interval, n)
            _append_groups(finished, np.arange(s, e, dtype=np.int32), done, n + 1)
        self.active = [_joined(parts) for parts in active]
        self.active_texels = [np.unique(self.texel[a]) for a in self.active]
        self.finished = [_joined(parts) for parts in finished]  # by done_from
        self.v0 = sunvis.v0.reshape(-1).astype(np.float64)
        self.points = float(sunvis.points)
        self.interval = None
        self.done = None
        self.image = np.zeros(h * w, np.uint8)

    def _done_at(self, i: int) -> np.ndarray:
        """v0 + the deltas of the ramps done by i / N, per texel (points)."""
        mask = self.done_from <= i
        return self.v0 + np.bincount(self.texel[mask], weights=self.delta[mask].astype(np.float64),
                                     minlength=self.v0.size)

    def _quantize(self, points: np.ndarray) -> np.ndarray:
        v = np.clip(points / self.points, 0.0, 1.0).astype(np.float32)  # as sun_visibility_at rounds
        return np.rint(v.astype(np.float64) * self.levels).astype(np.uint8)

    def at(self, phase: float):
        """Bring ``image`` to ``phase`` in [0, 1]; returns (row0, row1), the rows that may have
        changed (row0 == row1 when none did)."""
        p = float(phase)
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"phase must be in [0, 1], got {phase}")
        n, (h, w) = self.n, self.shape
        i = min(int(np.searchsorted(self.grid, p, side="right")) - 1, n - 1)
        changed = []
        if self.interval is not None and i == self.interval + 1:  # the sun crossed a sample
            old = self.interval
            idx = self.finished[i]
            np.add.at(self.done, self.texel[idx], self.delta[idx].astype(np.float64))
            touched = np.unique(np.concatenate([self.active_texels[old], self.texel[idx]]))
            self.image[touched] = self._quantize(self.done[touched])
            changed.append(touched)
            self.interval = i
        elif self.interval != i:  # a start, a jump, a step back or the wrap: every texel
            self.done = self._done_at(i)
            self.image[:] = self._quantize(self.done)
            self.interval = i
            changed.append(None)
        ramps, texels = self.active[i], self.active_texels[i]
        if texels.size:
            s, e = self.start[ramps].astype(np.float64), self.end[ramps].astype(np.float64)
            with np.errstate(divide="ignore", invalid="ignore"):
                share = np.where(p >= e, 1.0, np.where(p <= s, 0.0, (p - s) / (e - s)))
            local = np.searchsorted(texels, self.texel[ramps])
            moving = np.bincount(local, weights=self.delta[ramps].astype(np.float64) * share, minlength=texels.size)
            self.image[texels] = self._quantize(self.done[texels] + moving)
            changed.append(texels)
        if any(c is None for c in changed):
            return 0, h
        rows = [c // w for c in changed if c.size]
        if not rows:
            return 0, 0
        return int(min(r.min() for r in rows)), int(max(r.max() for r in rows)) + 1

    def values(self) -> np.ndarray:
        """(H, W) float32 V of ``image``."""
        return (self.image.astype(np.float32) / np.float32(self.levels)).reshape(self.shape)


def _append_groups(groups: list, values: np.ndarray, keys: np.ndarray, count: int) -> None:
    """Append to groups[k] the ``values`` whose ``keys`` are k (0 <= k < count), in their order."""
    order = np.argsort(keys, kind="stable")
    bounds = np.searchsorted(keys[order], np.arange(count + 1))
    for k in np.flatnonzero(np.diff(bounds)):
        groups[k].append(values[order[bounds[k]:bounds[k + 1]]])


def _joined(parts: list) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0, np.int32)
