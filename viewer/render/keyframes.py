"""Amortized lightmap rebuilds: keyframes of the rebuilt light, a few rows per frame.

The sun moves slowly (one sample interval per 500 ms by default), so a rebuilt lightmap can
serve many frames. The light is rebuilt exactly at keyframe phases j * spacing
(``spacing = 1 / (N * KEYFRAMES_PER_SAMPLE)``); every frame shows the linear mix of the two
keyframes around its phase, and spends a row budget on the next keyframes, so that each is
complete before the sun reaches it. The budget follows the sun's measured speed, and rises when
the next keyframe would otherwise miss its deadline (after a start or a speed-up). A keyframe
that is needed but not ready (first frame, a jump, a scrub backwards, a toggle) is rebuilt at
once, in full.

The mix differs from an exact rebuild at the frame's phase by the interpolation error of the
band-limited DCT signal over one spacing, plus the keyframes' 8-bit rounding; tests check it
stays inside the codec's own error (tests/render/test_keyframes.py, and on screen tests/render/test_modes.py).

Keyframe indices run 0 .. M with M = 1 / spacing: index M is phase 1.0, evaluated at sample
index N (the DCT's mirrored continuation past the last sample), so frames in the last interval
match an exact rebuild there too; after the wrap the cycle needs keyframes 0 and 1 again.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass, field

KEYFRAMES_PER_SAMPLE = 1  # keyframes per sample interval (every 500 ms at the default speed): the mix
#                          alone is then within 2.5 codes of an exact rebuild (mean 0.05), the codec itself
#                          errs by 0.95 codes on average (p99 9.8); 2 per sample cut that by 4 and double the work
SLOTS = 4  # keyframe textures: the two on screen and two being prepared
MIN_ROWS_PER_FRAME = 8  # rows rebuilt per frame even when the sun is paused
SAFETY = 1.1  # rebuild this much faster than the sun strictly needs (two keyframes ahead give slack)
STEP_HISTORY = 9  # frames whose phase steps estimate the sun's speed (their median)
MAX_STEP_KEYFRAMES = 8  # a step longer than this many keyframe spacings is a jump, not motion
# Keyframes are RGBA8 textures holding the rebuilt light clipped to the samples' range, as a baked
# lightmap would (light value / 255); the sigmoid runs per fragment after the bilinear filter and
# the mix, in the order of the per-fragment IDCT. 8 bits per texel add 0.2-0.35 codes of mean error
# (max 4, near noon, where the curve's slope 2.2 amplifies a code step) against an exact rebuild,
# a third of the codec's own mean error; llvmpipe filters RGBA8 in fixed point, about 3 ms a fetch
# cheaper at 1920x1080 than RGB10_A2 or half floats (measured when the format was chosen).
KEYFRAME_FORMAT = "RGBA8"
KEYFRAME_LEVELS = 255  # stored texel = round(clip(value / 255, 0, 1) * 255)


@dataclass
class Slot:
    index: int = -1  # keyframe index held (-1: none)
    rows_done: int = 0  # rows rebuilt so far, from row 0 up


@dataclass
class KeyframePlan:
    """What a mode must do this frame: rebuild rows, then draw mixing two slots."""

    work: list = field(default_factory=list)  # (slot, keyframe phase, row0, row1), in order
    slot0: int = 0
    slot1: int = 0
    mix: float = 0.0
    synchronous_rows: int = 0  # rows rebuilt because a needed keyframe was not ready


class KeyframeSchedule:
    """Decides, frame by frame, which rows of which keyframes to rebuild. GL-free."""

    def __init__(self, samples: int, rows: int, per_sample: int = KEYFRAMES_PER_SAMPLE, slots: int = SLOTS):
        self.count = samples * per_sample  # M
        self.spacing = 1.0 / self.count
        self.rows = rows
        self.slots = [Slot() for _ in range(slots)]
        self.last_phase = None
        self.steps: deque = deque(maxlen=STEP_HISTORY)  # recent forward steps, phase per frame
        self.last_step = 0.0

    def invalidate(self) -> None:
        """Forget every keyframe (the coefficients or the blur changed)."""
        for s in self.slots:
            s.index, s.rows_done = -1, 0

    @property
    def speed(self) -> float:
        """Phase per frame: the median of the recent steps (one slow frame, say the first one
        with its compiles and full rebuilds, does not inflate it)."""
        return statistics.median(self.steps) if self.steps else 0.0

    def forget_motion(self) -> None:
        """The next phase is not one frame after the last (the mode was not drawn meanwhile)."""
        self.last_phase = None

    def _due_in(self, index: int, phase: float) -> float:
        """Phase until keyframe ``index`` (ahead of ``phase``) is one of the two on screen.

        Keyframe x >= 1 joins at phase (x - 1) * spacing; keyframe 0 joins with keyframe 1, at the
        wrap (phase 1.0 = 0.0)."""
        joins = (max(index, 1) - 1) * self.spacing
        return (joins - phase) % 1.0

    def phase_of(self, index: int) -> float:
        return index * self.spacing

    def _successors(self, index: int):
        while True:
            index = index + 1 if index < self.count else 0
            yield index

    def _slot_for(self, index: int, keep: set) -> int:
        for i, s in enumerate(self.slots):
            if s.index == index:
                return i
        for i, s in enumerate(self.slots):
            if s.index not in keep:
                s.index, s.rows_done = index, 0
                return i
        raise RuntimeError("no free keyframe slot")

    def plan(self, phase: float) -> KeyframePlan:
        """The plan of a frame at ``phase`` in [0, 1) (Renderer.frame wraps it: a phase of 1.0
        here would be keyframe M, the end of the signal, not the cycle's start)."""
        if not 0.0 <= phase < 1.0:
            raise ValueError(f"phase {phase!r} is outside [0, 1): wrap it first (viewer.render.renderer.wrap_phase)")
        if self.last_phase is not None:
            step = (phase - self.last_phase) % 1.0
            # forward motion (a wrap counts too); scrubs back, jumps and pauses do not
            if 0.0 < step <= MAX_STEP_KEYFRAMES * self.spacing:
                self.steps.append(step)
                self.last_step = step
        self.last_phase = phase
        j0 = min(int(math.floor(phase / self.spacing)), self.count - 1)
        j1 = j0 + 1
        succ = self._successors(j1)
        ahead = [next(succ) for _ in range(len(self.slots) - 2)]
        keep = {j0, j1, *ahead}
        out = KeyframePlan()
        for j in (j0, j1):
            i = self._slot_for(j, keep)
            s = self.slots[i]
            if s.rows_done < self.rows:
                out.work.append((i, self.phase_of(j), s.rows_done, self.rows))
                out.synchronous_rows += self.rows - s.rows_done
                s.rows_done = self.rows
        speed = self.speed
        frames_per_keyframe = self.spacing / speed if speed > 0 else float("inf")
        budget = max(MIN_ROWS_PER_FRAME, math.ceil(self.rows * SAFETY / max(frames_per_keyframe, 1.0)))
        # and enough to finish every keyframe ahead before the sun reaches it, earliest first
        # (after a start, a jump or a speed-up the steady rate alone would fall behind and stall)
        rate = max(speed, self.last_step)
        if rate > 0:
            needed = 0
            for j in ahead:
                needed += self.rows - self.slots[self._slot_for(j, keep)].rows_done
                frames_left = max(self._due_in(j, phase) / rate, 1.0)
                budget = max(budget, math.ceil(needed * SAFETY / frames_left))
        for j in ahead:
            if budget <= 0:
                break
            i = self._slot_for(j, keep)
            s = self.slots[i]
            if s.rows_done < self.rows:
                rows = min(budget, self.rows - s.rows_done)
                out.work.append((i, self.phase_of(j), s.rows_done, s.rows_done + rows))
                s.rows_done += rows
                budget -= rows
        out.slot0 = self._slot_for(j0, keep)
        out.slot1 = self._slot_for(j1, keep)
        out.mix = (phase - self.phase_of(j0)) / self.spacing
        return out
