"""The bake in named stages: their order, one progress line that reaches its end, the tracing
processes' task table."""

from __future__ import annotations

import numpy as np
import pytest

from viewer import progress
from viewer.bake import BakeSettings, bake, stages
from viewer.progress import StagedProgress
from viewer.scene import builtin_scene


def test_a_bake_runs_every_stage_in_order_and_its_line_reaches_the_end(monkeypatch, tmp_path):
    opened, lines = [], []
    real_stage, real_init = progress._Stage.__init__, StagedProgress.__init__

    def record_stage(self, job, name, total):
        opened.append(name)
        real_stage(self, job, name, total)

    def record_line(self, *args, **kwargs):
        real_init(self, *args, **kwargs)
        lines.append(self)

    monkeypatch.setattr(progress._Stage, "__init__", record_stage)
    monkeypatch.setattr(StagedProgress, "__init__", record_line)
    out = tmp_path / "b.npz"
    result = bake(builtin_scene("thesis-room"), BakeSettings(resolution=64, samples=8, bounces=1), progress=False,
                  out=out)
    assert tuple(opened) == stages.STAGE_NAMES
    (line,) = lines
    assert line.done == pytest.approx(line.total)  # 100 %, whatever the estimates were
    assert out.exists() and result.meta["N"] == 8


def test_the_line_moves_by_each_stages_share():
    line = StagedProgress({"a": 1.0, "b": 3.0}, enabled=False)
    with line.stage("a", total=10) as s:
        s.update(5)
        assert line.done == pytest.approx(0.5)
        s.update(100)  # never past the stage's own share
        assert line.done == pytest.approx(1.0)
    with line.stage("b"):  # a stage that reports nothing moves the line when it ends
        assert line.done == pytest.approx(1.0)
    assert line.done == pytest.approx(4.0)
    with pytest.raises(KeyError):
        line.stage("c")
    with pytest.raises(ValueError):
        line.revise({"a": 2.0})


def test_a_failed_stage_does_not_claim_its_share():
    line = StagedProgress({"a": 1.0}, enabled=False)
    with pytest.raises(RuntimeError), line.stage("a"):
        raise RuntimeError("boom")
    assert line.done == 0.0


def test_costs_follow_the_settings():
    base = stages.stage_costs(BakeSettings(resolution=256), faces=100)
    assert set(base) == set(stages.STAGE_NAMES)
    assert stages.stage_costs(BakeSettings(resolution=256, bounces=0), faces=100)["bounces"] == 0.0
    assert stages.stage_costs(BakeSettings(resolution=256, sun_transitions=False), faces=100)["transitions"] == 0.0
    assert stages.stage_costs(BakeSettings(resolution=512), faces=100)["sun"] == pytest.approx(4 * base["sun"])


def test_tracing_processes_refuse_an_unknown_task_kind():
    from viewer.bake.parallel import TASKS, TracePool

    assert set(TASKS) == {"sun", "bisect", "segments", "gather", "sky"}
    triangles = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], dtype=np.float32)
    origins = np.zeros((4, 2, 3), dtype=np.float32)
    origins[..., 2] = 1.0
    with TracePool(triangles, origins, workers=1) as pool:
        assert pool.workers == 1
        pool._conns[0].send(("shade", 1, 2))
        with pytest.raises(RuntimeError, match="unknown task kind 'shade'"):
            pool._gather()
