"""Sun-visibility transitions: each texel's V_sun(p) at any phase, from where it changes.

The bake traces V_sun(texel, p_i), the share of a texel's M jittered points whose shadow ray
toward toward_sun(p_i) is free, at the N sample phases p_i = i / N. Between two samples a
point's shadow ray switches from blocked to free (or back) where it grazes an occluder's edge;
this module finds those phases by ray tests, so that V_sun is known at every phase, not only at
the samples (the `sunvis` codec's bake side):

1. During the sun stage each helper process keeps, next to the fraction, each point's visibility
   bit (``sun_visibility_bits``: one uint8 per texel and sample for M = 8, ceil(M / 8) bytes in
   general; bit k % 8 of byte k // 8 is point k, 1 = sees the sun). The fraction's bytes are
   computed exactly as before. One more sun direction is traced at p = 1, the sunset that ends
   the cycle, so the last interval [(N - 1) / N, 1) is searched like the others: the wrap from
   p -> 1 back to p = 0 is a jump (sunset to sunrise), not a transition.
2. Only phases where the texel faces the sun (N . s(p) > 0, in the bake's own float32 test)
   matter: the direct light is max(N . s, 0) V_sun. At grid phases where the texel faces away, a
   point's bit is taken from the nearest grid phase where it faces (its facing phases are one
   interval of the cycle, which holds p = 0 or p = 1: the facing set of a normal is half of the
   sun's great circle). A point whose bit differs between consecutive facing grid phases is
   bisected there: SUNVIS_BISECTION_STEPS shadow rays at intermediate phases, on the TracePool's
   helpers (task "bisect"), place its switch within 2^-(steps + 1) of a sample interval. The flips
   are found during the sun stage (``FlipFinder``, in the bake's own process while the helpers
   trace the next sample) and bisected after it, in batches: the helpers trace one while this
   process groups the one before into ramps.
3. A texel's switches, sorted by phase, become ramps: consecutive switches of one sign within one
   sample interval are one ramp (start, end, delta in points), V rising or falling linearly from
   start to end: the least-squares line through the middles of the steps of the points'
   staircase (for d evenly spaced switches t_1 .. t_d, g apart, from t_1 - g/2 to t_d + g/2,
   within half a point of the staircase), clipped to the sample interval; a ramp further than
   SUNVIS_RAMP_TOLERANCE points from its staircase is split at its widest gap, until none is. A
   ramp never straddles a sample phase, so at every sample V is exactly the bake's.

Stored (bake file, README "Files"): ``sunvis_v0`` (H, W) the visible points at p = 0,
``sunvis_offset``, ``sunvis_count`` (H, W) int32 each texel's range of ramps (sorted by start) in
the flat arrays ``sunvis_start``, ``sunvis_end`` (L,) float32 (phases in [0, 1]) and
``sunvis_delta`` (L,) int8 (int16 for M > 127) the signed change in points; uncovered texels take
their nearest covered texel's range, as every other per-texel key is dilated.
``sun_visibility_at`` is the reference that rebuilds V_sun (H, W) at any phase.

Not found: a switch pair that a thin occluder makes and undoes between two grid phases (the
point's bit is the same at both ends) -- the bake cannot see it without tracing more phases;
docs/sunvis_stats.py measures how often it happens.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from viewer import constants
from viewer.light import SunLight
from viewer.signal.transitions import delta_dtype, v0_dtype

_RAY_CHUNK = 1 << 20  # rays per Embree call in the search (bounds the gathered origins and directions)


def bit_bytes(points: int) -> int:
    """Bytes of one texel's visibility bits: ceil(points / 8)."""
    return (int(points) + 7) // 8


def grid_phases(samples: int) -> np.ndarray:
    """The phases the search starts from: the N samples i / N and the cycle's end, p = 1. (N + 1,)."""
    return np.append(np.arange(samples, dtype=np.float64) / samples, 1.0)


# --- the helper processes' rays ---------------------------------------------------------------

def sun_visibility_bits(tracer, origins: np.ndarray, direction: np.ndarray, bits: np.ndarray) -> np.ndarray:
    """raytrace.sun_visibility (the same fraction, to the bit) that also writes each point's
    visibility into ``bits`` (T, ceil(M / 8)) uint8: bit k % 8 of byte k // 8 is point k, 1 = free."""
    from viewer.bake.raytrace import _count_per_row, constant_directions

    m = origins.shape[1]
    o = origins.reshape(-1, 3)
    blocked = tracer.occluded(o, constant_directions(direction, len(o))).reshape(-1, m)
    bits[...] = np.packbits(~blocked, axis=1, bitorder="little")
    return 1.0 - _count_per_row(blocked).astype(np.float32) * np.float32(1.0 / m)


def visible_at(tracer, origins_flat: np.ndarray, point: np.ndarray, phase: np.ndarray, yaw_deg: float,
               out: np.ndarray) -> None:
    """out[k] = whether jittered point ``point[k]`` (a row of origins_flat (T*M, 3)) sees
    SunLight(yaw_deg).direction(phase[k]) (float32, SunLight.directions_f32)."""
    sun = SunLight(yaw_deg=yaw_deg)
    for a in range(0, len(point), _RAY_CHUNK):
        b = min(a + _RAY_CHUNK, len(point))
        d = sun.directions_f32(phase[a:b])
        o = np.ascontiguousarray(origins_flat[point[a:b]])
        out[a:b] = ~tracer.occluded(o, d)


# --- the search ---------------------------------------------------------------------------------

@dataclass
class SearchInfo:
    """What the search did: for the bake's meta and stats."""

    flips: int = 0  # point switches found between consecutive facing grid phases
    rays: int = 0  # shadow rays traced for them (the p = 1 direction included)
    seconds: float = 0.0
    end_seconds: float = 0.0  # of seconds: tracing p = 1
    find_seconds: float = 0.0  # finding the flips in the bits (during the sun stage)
    bisect_seconds: float = 0.0  # waiting for the bisection rounds
    ramp_seconds: float = 0.0  # the rest: grouping the switches into ramps, laying out the keys
    ramps: int = 0  # stored transitions (L)
    split_ramps: int = 0  # ramps made by the tolerance splits

    def meta(self, samples: int, points: int) -> dict:
        steps = constants.SUNVIS_BISECTION_STEPS
        return {"points": int(points), "grid": "the samples i / N and p = 1 (sunset, the end of the cycle)",
                "bisection_steps": steps, "precision_samples": 2.0 ** -(steps + 1),
                "ramp_tolerance_points": constants.SUNVIS_RAMP_TOLERANCE,
                "ramp": "V = clamp((v0 + sum delta * clamp((p - start) / (end - start), 0, 1)) / points, 0, 1); "
                        "start == end: a step at start",
                "facing": "only phases with N.s > 0 are searched; elsewhere V holds its nearest facing value",
                "flips": int(self.flips), "rays": int(self.rays), "transitions": int(self.ramps),
                "split_ramps": int(self.split_ramps)}


def _popcount_rows(bits: np.ndarray) -> np.ndarray:
    """(..., B) uint8 -> (...,) int32 set bits."""
    return np.bitwise_count(bits).sum(axis=-1, dtype=np.int32)


_FLIP_KEYS = (("row", np.int64), ("point", np.int64), ("lo", np.int32), ("hi", np.int32), ("before", np.bool_))


class FlipFinder:
    """The point switches between consecutive facing grid phases, found one grid phase at a time
    (during the bake's sun stage, while the helpers trace the next sample).

    For each texel it keeps the bits of the last grid phase where it faced the sun; a point whose
    bit differs at the next facing grid phase j switched somewhere in (grid[lo], grid[j]), lo that
    last phase (usually j - 1; further back where the texel faced away in between). ``v0``: the
    visible points at p = 0, taken from the first facing grid phase (0 for a texel that never faces).
    """

    def __init__(self, texels: int, points: int):
        self.points = int(points)
        self.last = np.zeros((texels, bit_bytes(points)), dtype=np.uint8)  # bits where it last faced
        self.last_index = np.full(texels, -1, dtype=np.int32)  # set when a texel stops facing
        self.facing = np.zeros(texels, dtype=np.bool_)  # at the previous grid phase
        self.seen = np.zeros(texels, dtype=np.bool_)  # faced at some grid phase so far
        self.v0 = np.zeros(texels, dtype=np.int32)
        self.parts: list[dict] = []  # one per grid phase with flips, in grid order
        self.count = 0
        self.seconds = 0.0  # spent in add

    def add(self, j: int, bits: np.ndarray, facing: np.ndarray) -> None:
        """Grid phase j: bits (T, B) uint8 every texel's visibility bits (read only where facing),
        facing (T,) bool N . s > 0. Whole-array work is one XOR and one scan (~2 ms per million
        texels); the rest touches only the texels whose bits or facing changed."""
        t0 = time.perf_counter()
        if not np.array_equal(self.facing, facing):  # only near a texel's facing boundaries
            stopped = np.flatnonzero(self.facing & ~facing)
            self.last_index[stopped] = j - 1
            first = np.flatnonzero(facing & ~self.seen)
            if len(first):  # the first facing grid phase: V at p = 0 (a texel facing away at p = 0
                #             holds this value back to p = 0)
                self.v0[first] = _popcount_rows(bits[first])
                self.last[first] = bits[first]
                self.seen[first] = True
        diff = bits ^ self.last
        diff *= facing[:, None]  # a switch only between two facing grid phases (first ones: 0 now)
        flat = diff.reshape(-1)
        pad = (-len(flat)) % 8
        words = (np.concatenate([flat, np.zeros(pad, np.uint8)]) if pad else flat).view(np.uint64)
        hot = np.flatnonzero(words)  # scanning 8 bytes at a time
        if len(hot):
            sub = words[hot].view(np.uint8).reshape(-1, 8)
            w, within = np.nonzero(sub)
            idx = hot[w] * 8 + within
            r, byte = np.divmod(idx, self.last.shape[1])
            onehot = np.unpackbits(sub[w, within][:, None], axis=1, bitorder="little")
            k, bit = np.nonzero(onehot)
            r, byte = r[k], byte[k]
            before = (self.last[r, byte] >> bit.astype(np.uint8)) & 1
            lo = np.where(self.facing[r], np.int32(j - 1), self.last_index[r]).astype(np.int32)
            self.parts.append({"row": r.astype(np.int64), "point": byte.astype(np.int64) * 8 + bit,
                               "lo": lo, "hi": np.full(len(r), j, dtype=np.int32),
                               "before": before.astype(np.bool_)})
            self.count += len(r)
            rows = np.unique(r)
            self.last[rows] = bits[rows]
        self.facing, facing = facing.copy(), None
        self.seconds += time.perf_counter() - t0

    def batches(self, count: int):
        """The flips in about ``count`` batches of whole grid phases (so a texel's switches of one
        interval are never split between batches), each a dict of (K,) arrays; consumed."""
        target = max(1, -(-self.count // max(1, count)))
        group, size = [], 0
        while self.parts:
            part = self.parts.pop(0)
            group.append(part)
            size += len(part["row"])
            if size >= target or not self.parts:
                yield {key: np.concatenate([p[key] for p in group]) for key, _ in _FLIP_KEYS}
                group, size = [], 0


def bisect(visible_at_fn, point: np.ndarray, before: np.ndarray, lo: np.ndarray, hi: np.ndarray,
           steps: np.ndarray | int) -> np.ndarray:
    """The switch phase of each flip: ``steps`` halvings of (lo, hi), keeping the half where the
    bit changes, then the middle of what is left. visible_at_fn(point, phase) -> bool (K,).
    ``steps`` per flip (array) or for all."""
    lo, hi = lo.astype(np.float64).copy(), hi.astype(np.float64).copy()
    steps = np.broadcast_to(np.asarray(steps, dtype=np.int64), lo.shape)
    for r in range(int(steps.max(initial=0))):
        active = np.flatnonzero(steps > r)
        if len(active) == len(lo):
            active = slice(None)
        mid = 0.5 * (lo[active] + hi[active])
        same = visible_at_fn(point[active], mid) == before[active]
        lo[active] = np.where(same, mid, lo[active])
        hi[active] = np.where(same, hi[active], mid)
    return 0.5 * (lo + hi)


def bisect_switches(tracer, origins_flat, point, before, lo, hi, steps, yaw_deg: float) -> np.ndarray:
    """bisect with shadow rays of ``tracer`` from the points origins_flat[point] (a helper process's task)."""
    def visible(p, phase):
        out = np.empty(len(p), dtype=np.bool_)
        visible_at(tracer, origins_flat, p, phase, yaw_deg, out)
        return out

    return bisect(visible, point, before, lo, hi, steps)


def _float32_inside(lo: np.ndarray, hi: np.ndarray, s: np.ndarray, e: np.ndarray):
    """start, end as float32 within [lo, hi] (float64 grid phases): the nearest float32 that does
    not leave the interval, so that a sample phase never falls inside a ramp after rounding."""
    s32, e32 = s.astype(np.float32), e.astype(np.float32)
    up = s32.astype(np.float64) < lo
    s32[up] = np.nextafter(s32[up], np.float32(np.inf))
    down = e32.astype(np.float64) > hi
    e32[down] = np.nextafter(e32[down], np.float32(-np.inf))
    return s32, np.maximum(e32, s32)


def _fit(sw: np.ndarray, starts: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Each run's ramp (start, end): the least-squares line through the middles of its staircase's
    steps, the points (t_k, k - 1/2) for switches t_1 <= .. <= t_d (for evenly spaced switches, g
    apart, the ramp from t_1 - g/2 to t_d + g/2), clipped to its interval [lo, hi]; a single switch
    (or d coincident ones) is a step, start == end."""
    run = np.repeat(np.arange(len(starts)), d)
    rank = np.arange(len(sw)) - starts[run] + 1
    mean_t = np.add.reduceat(sw, starts) / d
    dt = sw - mean_t[run]  # centred: no cancellation for phases near 1
    var = np.add.reduceat(dt * dt, starts) / d
    cov = np.add.reduceat((rank - 0.5) * dt, starts) / d
    ok = (d > 1) & (var > 0) & (cov > 0)
    half = np.where(ok, 0.5 * d * var / np.where(ok, cov, 1.0), 0.0)  # (d / 2) / slope
    t1 = sw[starts]
    s = np.where(ok, np.maximum(mean_t - half, lo), t1)
    e = np.where(ok, np.minimum(mean_t + half, hi), t1)
    return s, e


def make_ramps(key: np.ndarray, switch: np.ndarray, sign: np.ndarray, cell: np.ndarray, cell_lo: np.ndarray,
               cell_hi: np.ndarray, tolerance: float, grouped: bool = False):
    """Group point switches into ramps.

    key (F,) int64 the texel of each switch, switch (F,) float64 its phase, sign (F,) +1 (the point
    starts to see the sun) or -1, cell (F,) the grid interval it lies in, (cell_lo, cell_hi) that
    interval's phases. ``grouped``: the switches of each (key, cell) are already contiguous (the
    search's batches), so only each group is sorted by phase. Returns (key, start, end (float32),
    delta (int64), splits) per ramp, by key (and by first switch within a texel's interval)."""
    f = len(key)
    if f == 0:
        z = np.zeros(0)
        return z.astype(np.int64), z.astype(np.float32), z.astype(np.float32), z.astype(np.int64), 0
    if grouped:  # one float key per switch: its group's index + its place in its interval (< 1)
        new = np.ones(f, dtype=np.bool_)
        new[1:] = (key[1:] != key[:-1]) | (cell[1:] != cell[:-1])
        place = (switch - cell_lo) / (cell_hi - cell_lo)
        order = np.argsort((np.cumsum(new) - 1) + np.clip(place, 0.0, 1.0 - 2 ** -40), kind="stable")
    else:
        order = np.lexsort((switch, cell, key))
    key, switch, sign, cell, cell_lo, cell_hi = (x[order] for x in (key, switch, sign, cell, cell_lo, cell_hi))
    brk = np.ones(f, dtype=np.bool_)
    brk[1:] = (key[1:] != key[:-1]) | (sign[1:] != sign[:-1]) | (cell[1:] != cell[:-1])
    gap = np.empty(f)
    gap[0] = -1.0
    gap[1:] = switch[1:] - switch[:-1]
    initial = int(brk.sum())
    # every run's ramp; then, for the runs whose ramp may be too far from their staircase, the
    # error, a split at the widest gap of each bad one and the fit of its parts, until none is
    # (runs are independent, so working on the subset is exact). One switch is exact (a step);
    # two are within 1/2 point of their line through the middles of their steps unless it is
    # clipped to the interval.
    s_at, e_at = np.zeros(f), np.zeros(f)  # each run's ramp, at its first switch
    starts = np.flatnonzero(brk)
    d = np.diff(np.append(starts, f))
    lo, hi = cell_lo[starts], cell_hi[starts]
    s_at[starts], e_at[starts] = _fit(switch, starts, d, lo, hi)
    clipped = (s_at[starts] <= lo) | (e_at[starts] >= hi)
    check = (d >= 3) | ((d == 2) & (clipped | (tolerance < 0.5)))
    sub = np.flatnonzero(np.repeat(check, d))
    while len(sub):
        sb, sw = brk[sub], switch[sub]
        starts = np.flatnonzero(sb)
        d = np.diff(np.append(starts, len(sub)))
        run = np.cumsum(sb) - 1
        s, e = s_at[sub[starts]], e_at[sub[starts]]
        span = e - s
        rank = np.arange(len(sub)) - starts[run] + 1  # 1-based rank of each switch in its ramp
        with np.errstate(divide="ignore", invalid="ignore"):
            r = d[run] * np.clip((sw - s[run]) / span[run], 0.0, 1.0)
        err = np.where(span[run] > 0, np.maximum(np.abs(r - (rank - 1)), np.abs(r - rank)), 0.0)
        bad = np.maximum.reduceat(err, starts) > tolerance
        if not bad.any():
            break
        inner = np.where(sb, -1.0, gap[sub])  # gaps inside ramps
        widest = np.maximum.reduceat(inner, starts)
        cand = np.flatnonzero(bad[run] & ~sb & (inner == widest[run]))
        _, first = np.unique(run[cand], return_index=True)  # one split per bad ramp: its widest gap
        brk[sub[cand[first]]] = True
        sub = sub[bad[run]]
        sb = brk[sub]
        starts = np.flatnonzero(sb)
        d = np.diff(np.append(starts, len(sub)))
        g0 = sub[starts]
        s_at[g0], e_at[g0] = _fit(switch[sub], starts, d, cell_lo[g0], cell_hi[g0])
    starts = np.flatnonzero(brk)
    delta = np.add.reduceat(sign.astype(np.int64), starts)
    start32, end32 = _float32_inside(cell_lo[starts], cell_hi[starts], s_at[starts], e_at[starts])
    return key[starts], start32, end32, delta, int(len(starts) - initial)


_BATCHES = 8  # bisection batches: the helpers trace one while this process groups the one before


def search(tracer, finder: FlipFinder, normal_sorted: np.ndarray, group_starts: np.ndarray, suns: np.ndarray,
           texel_index: np.ndarray, nearest: np.ndarray, resolution: int, yaw_deg: float) -> tuple[dict, SearchInfo]:
    """The transition search of a bake, after its sun stage (inside the TracePool context).

    tracer: the bake's TracePool (made with sun_bits); finder: the FlipFinder that saw every
    sample's bits (bake._trace); normal_sorted (T, 3) float32 and group_starts, the bake's texel
    rows (normal groups); suns (N, 3) float64 the bake's sun directions; texel_index (T,) the atlas
    texel (flat) of each row; nearest (H*W,) each atlas texel's nearest covered texel. Returns the
    bake keys (KEYS) and a SearchInfo."""
    t0 = time.perf_counter()
    info = SearchInfo()
    rays0 = tracer.rays
    n = len(suns)
    t, m = tracer.origins.shape[:2]
    grid = grid_phases(n)
    end_sun = SunLight(yaw_deg=yaw_deg).direction(1.0).astype(np.float32)
    ends = np.append(group_starts[1:], t)
    # the cycle's end, p = 1, traced like a sample: the last interval is searched like the others
    ndotl = normal_sorted @ end_sun
    group_facing = np.maximum.reduceat(ndotl, group_starts) > 0.0
    tracer.submit_sun(zip(group_starts[group_facing], ends[group_facing]), end_sun, 0)
    tracer.collect(0)
    finder.add(n, tracer.sun_bits[0], ndotl > 0.0)
    t1 = time.perf_counter()
    info.end_seconds = t1 - t0
    info.flips = finder.count
    texel_index = np.asarray(texel_index, dtype=np.int64)
    ramps = []
    pending = []

    def submit(batch):
        point = batch["row"] * m + batch["point"]
        # a flip across several grid intervals (a texel that faced away in between) gets the steps
        # that give it the same precision
        steps = constants.SUNVIS_BISECTION_STEPS + np.ceil(np.log2(batch["hi"] - batch["lo"])).astype(np.int64)
        tracer.submit_bisect(point, batch["before"], grid[batch["lo"]], grid[batch["hi"]], steps, yaw_deg)
        pending.append(batch)

    def finish():
        b0 = time.perf_counter()
        switch = tracer.collect_bisect()
        info.bisect_seconds += time.perf_counter() - b0
        batch = pending.pop(0)
        sign = np.where(batch["before"], -1, 1).astype(np.int8)
        out = make_ramps(texel_index[batch["row"]], switch, sign, batch["lo"], grid[batch["lo"]],
                         grid[batch["hi"]], constants.SUNVIS_RAMP_TOLERANCE, grouped=True)
        info.split_ramps += out[4]
        ramps.append(out[:4])

    for batch in finder.batches(_BATCHES):
        submit(batch)  # traced by the helpers while this process groups the batch before
        if len(pending) > 1:
            finish()
    while pending:
        finish()
    if ramps:
        rkey, start, end, delta = (np.concatenate(x) for x in zip(*ramps))
    else:
        rkey, start, end, delta = np.zeros(0, np.int64), np.zeros(0, np.float32), np.zeros(0, np.float32), \
            np.zeros(0, np.int64)
    del ramps
    o = np.lexsort((start, rkey))
    rkey, start, end, delta = rkey[o], start[o], end[o], delta[o]
    info.ramps = len(rkey)
    if np.abs(delta).max(initial=0) > m:
        raise AssertionError("a ramp changes more points than a texel has")
    hw = resolution * resolution
    count = np.bincount(rkey, minlength=hw).astype(np.int64)
    offset = np.cumsum(count) - count
    v0_image = np.zeros(hw, dtype=np.int64)
    v0_image[texel_index] = finder.v0
    arrays = {
        "sunvis_v0": v0_image[nearest].reshape(resolution, resolution).astype(v0_dtype(m)),
        "sunvis_offset": offset[nearest].reshape(resolution, resolution).astype(np.int32),
        "sunvis_count": count[nearest].reshape(resolution, resolution).astype(np.int32),
        "sunvis_start": start,
        "sunvis_end": end,
        "sunvis_delta": delta.astype(delta_dtype(m)),
    }
    info.rays = tracer.rays - rays0
    info.seconds = time.perf_counter() - t0
    info.ramp_seconds = info.seconds - info.end_seconds - info.bisect_seconds
    info.find_seconds = finder.seconds
    return arrays, info
