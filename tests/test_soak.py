"""Soak: the interactive app headless for 10,000 frames, every mode and toggle, across the wrap.

Marked ``soak``: left out of the default run (a few minutes), run by ``.ci/run`` with ``-m soak``.
The key presses go through the window's key handler as a user's would. The schedule repeats every
PERIOD frames and leaves the app's state where it found it, so the first and the last period
after warm-up draw the same modes with the same toggles: their frame times are comparable.
"""

from __future__ import annotations

import csv
from dataclasses import replace

import pytest
from moderngl_window import create_window_config_instance
from moderngl_window.context.glfw.keys import Keys

from viewer.app import DynlightApp, ViewOptions
from viewer.render.modes import compare_candidates
from viewer.budget import process_resident_bytes as resident_bytes

pytestmark = pytest.mark.soak

FRAMES = 10_000
PERIOD = 1_000  # frames; the schedule repeats
SEGMENT = 25  # frames between key presses
WARM_UP = PERIOD  # the first period compiles programs and uploads every mode's resources
CYCLE_S = 2.0  # seconds per sun cycle: at 1x one wrap per 120 frames, many wraps at 16x

# One period: (keys pressed at the start of a segment). Every toggle is pressed a multiple of
# its cycle length and the speed keys return to 1x, so each period ends in the state it began.
_MODES = [Keys.NUMBER_1 + i for i in range(9)]
# the C key cycles the right-hand mode over the compare candidates other than the left one (lerp)
_C_CYCLE = len(compare_candidates()) - 1
SCHEDULE = [
    [_MODES[0]], [_MODES[1]], [_MODES[2]], [_MODES[3]], [_MODES[4]], [_MODES[5]], [_MODES[6]], [_MODES[7]],
    [_MODES[8]],
    [_MODES[3], Keys.I],  # gpu-idct/thesis
    [Keys.B], [Keys.I],  # gpu-idct/fast without blur
    [Keys.G, _MODES[2]], [Keys.G], [Keys.G],  # every sigmoid choice (the G key cycles them)
    [Keys.L, _MODES[1]], [Keys.L, Keys.B, _MODES[5]], [Keys.C],
    [Keys.MINUS, Keys.MINUS, _MODES[3]],  # 0.25x
    [Keys.EQUAL] * 6,  # 16x
    [Keys.MINUS] * 2, [Keys.MINUS] * 2,  # 4x, 1x
    [Keys.C] * (_C_CYCLE - 1), [_MODES[6]], [_MODES[4]], [_MODES[0]],
]
assert len(SCHEDULE) * SEGMENT <= PERIOD


def test_soak(view_data, tmp_path):
    log = tmp_path / "frames.csv"
    DynlightApp.options = ViewOptions(data=view_data, mode="nearest", phase=0.9, log_frames=log,
                                      screenshot_dir=tmp_path, cycle_s=CYCLE_S)
    app = create_window_config_instance(DynlightApp, args=["--window", "headless", "--backend", "egl",
                                                           "--size", "96x64"])
    start_state = None
    errors, phases, rss = [], [], {}
    try:
        for frame in range(FRAMES):
            in_period = frame % PERIOD
            if in_period == 0:
                state = (app.mode_name, app.speed, replace(app.state, phase=0.0))
                assert start_state is None or state == start_state, "the schedule must return to its start"
                start_state = state
            if in_period % SEGMENT == 0 and in_period // SEGMENT < len(SCHEDULE):
                for key in SCHEDULE[in_period // SEGMENT]:
                    app.wnd.key_event_func(key, Keys.ACTION_PRESS, app.wnd.modifiers)
                    app.wnd.key_event_func(key, Keys.ACTION_RELEASE, app.wnd.modifiers)
            app.wnd.use()
            app.wnd.render(frame / 60.0, 1 / 60.0)
            error = app.ctx.error
            if error != "GL_NO_ERROR":
                errors.append((frame, app.label(), error))
            phases.append(app.state.phase)
            if frame % PERIOD == 0 or frame == FRAMES - 1:
                rss[frame] = resident_bytes()
        app.on_close()
    finally:
        app.wnd.destroy()

    assert errors == [], f"GL errors: {errors[:5]}"
    wraps = sum(1 for a, b in zip(phases, phases[1:]) if b < a - 0.5)
    assert wraps >= 50, f"only {wraps} wraps of the cycle"
    growth = rss[FRAMES - 1] / rss[WARM_UP] - 1.0
    assert growth < 0.05, f"resident memory grew {growth:.1%} after warm-up"

    rows = list(csv.DictReader(open(log)))
    assert [int(r["frame"]) for r in rows] == list(range(FRAMES)), "frame-log rows lost or out of order"
    assert {r["mode"] for r in rows} >= {"nearest", "lerp", "cpu-idct", "gpu-idct/fast", "gpu-idct/thesis",
                                         "shadowmap"}

    def segment_ms(first: int) -> list[float]:
        """Each segment's fastest frame over one period: the frame's own cost, as free as can be of what
        other processes on a shared machine take (the minimum, as timeit takes it)."""
        out = []
        for seg in range(PERIOD // SEGMENT):
            walls = [float(r["wall_ms"]) for r in rows[first + seg * SEGMENT: first + (seg + 1) * SEGMENT]
                     if r["pass_wall"] == "0"]
            out.append(min(walls))
        return out

    early_segments, late_segments = segment_ms(WARM_UP), segment_ms(FRAMES - PERIOD)
    early, late = sum(early_segments), sum(late_segments)
    print(f"soak: {FRAMES} frames, {wraps} wraps, resident memory {rss[WARM_UP] / 2**20:.0f} -> "
          f"{rss[FRAMES - 1] / 2**20:.0f} MiB ({growth:+.2%}), period wall time {early:.0f} -> {late:.0f} ms "
          f"({late / early:.3f}x); resident MiB by period: {[round(v / 2**20) for v in rss.values()]}")
    worst = sorted(zip(late_segments, early_segments, (rows[WARM_UP + i * SEGMENT + 1]["mode"]
                                                        for i in range(len(early_segments)))),
                   key=lambda t: t[0] / t[1])[-3:]
    assert late <= 1.2 * early, (f"frame time of the last {PERIOD} frames {late:.0f} ms vs {early:.0f} ms; "
                                 "slowest segments (late, early, mode): "
                                 + ", ".join(f"{a:.1f} {b:.1f} {m}" for a, b, m in worst))
