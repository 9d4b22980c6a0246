"""PassTimer: GPU timer queries on every pass, the wall clock only when asked, results read late."""

from __future__ import annotations

from viewer.headless import Offscreen
from viewer.render.gl import PassTimer


def _clear(ctx, target):
    target.fbo.use()
    target.fbo.clear(0.1, 0.2, 0.3, 1.0)


def test_a_pass_timed_twice_in_a_frame_gets_two_queries_and_both_count(ctx):
    timer, target = PassTimer(ctx), Offscreen(ctx, (64, 32))
    timer.begin_frame()
    with timer.measure("scene"):
        _clear(ctx, target)
    first = timer._queries["scene"][0]
    with timer.measure("scene"):
        _clear(ctx, target)
    assert len(timer._queries["scene"]) == 2 and timer._queries["scene"][1] is not first
    times = timer.times
    assert len(times._pending) == 2  # nothing read yet: reading would wait for the GPU
    ctx.finish()
    gpu = times.gpu_ms
    assert set(gpu) == {"scene"} and gpu["scene"] >= 0 and not times._pending
    assert times.gpu_ms == gpu  # read once, not summed again
    assert times.wall_ms["scene"] > 0
    # the next frame reuses the pool from the start
    timer.begin_frame()
    with timer.measure("scene"):
        _clear(ctx, target)
    assert len(timer._queries["scene"]) == 2 and timer.times._pending[0][1] is first
    target.release()


def test_without_wall_passes_only_the_queries_run(ctx):
    timer, target = PassTimer(ctx), Offscreen(ctx, (64, 32))
    timer.wall_passes = False
    timer.begin_frame()
    with timer.measure("expand"):
        _clear(ctx, target)
    with timer.measure("scene"):
        _clear(ctx, target)
    ctx.finish()
    assert timer.times.wall_ms == {}
    assert set(timer.times.gpu_ms) == {"expand", "scene"}
    target.release()
