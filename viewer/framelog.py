"""The frame log: a CSV with one row per frame (``--log-frames``), written by the window's loop
(viewer/app.py) and by the headless main job alike; no window system needed."""

from __future__ import annotations

import csv
import os
from pathlib import Path

from viewer.assets import commit_temp, temp_beside
from viewer.render.gl import PASS_NAMES


class FrameLog:
    """CSV, one row per frame; written to a temporary file and renamed into place at close.

    Columns: frame, mode, phase, then per pass (PASS_NAMES) its GPU and its wall-clock time in ms
    ("" where the pass did not run or was not timed), their sums, whether the wall clock timed
    each pass on that frame (0/1), and the sigmoid curve."""

    COLUMNS = (["frame", "mode", "phase"] + [f"gpu_{p}_ms" for p in PASS_NAMES]
               + [f"wall_{p}_ms" for p in PASS_NAMES] + ["gpu_ms", "wall_ms", "pass_wall", "sigmoid"])

    def __init__(self, path: Path):
        self.path = Path(path)
        self.tmp = temp_beside(self.path)
        self.fh = open(self.tmp, "w", newline="")
        self.writer = csv.writer(self.fh)
        self.writer.writerow(self.COLUMNS)

    def row(self, frame, mode, phase, times, wall_ms, pass_wall: bool, sigmoid: str):
        gpu = [times.gpu_ms.get(p, "") for p in PASS_NAMES]
        wall = [times.wall_ms.get(p, "") for p in PASS_NAMES]
        fmt = lambda v: f"{v:.3f}" if isinstance(v, float) else v  # noqa: E731
        self.writer.writerow([frame, mode, f"{phase:.6f}", *map(fmt, gpu), *map(fmt, wall),
                              f"{sum(times.gpu_ms.values()):.3f}", f"{wall_ms:.3f}", int(pass_wall), sigmoid])

    def close(self):
        """Commit the log (fsync, usual permissions, rename into place)."""
        if self.fh.closed:
            return
        self.fh.close()
        commit_temp(self.tmp, self.path)

    def abort(self):
        """Drop the log of a run that failed or was interrupted: nothing under the target name."""
        if not self.fh.closed:
            self.fh.close()
        if os.path.exists(self.tmp):
            os.unlink(self.tmp)
