"""`dynlight bench` and its siblings.

* runner.py: the measurements (frame timing, the cpu-idct rebuild, cameras, the geometry reference);
* modes.py: the mode sets (what runs, what the targets compare);
* targets.py: the speed targets as one table, evaluated on a run's numbers;
* memory.py: GPU bytes per mode, resident memory after each mode's first use, bytes on disk;
* report.py: the printed summary, the CSV, the plots and the markdown report;
* bake.py (`dynlight bench-bake`) and scene.py (`dynlight bench-scene`).
"""

from viewer.bench.report import format_markdown, format_summary, save_outputs, write_csv, write_plots
from viewer.bench.modes import BENCH_MODES, DYNAMIC_MODES, GEOMETRY, SLOW_MODES
from viewer.bench.runner import (QUICK, BenchConfig, GeometryReference, Runner, full_screen_camera, run_bench, summarize)

__all__ = ["BENCH_MODES", "DYNAMIC_MODES", "GEOMETRY", "QUICK", "SLOW_MODES", "BenchConfig", "GeometryReference",
           "Runner", "format_markdown", "format_summary", "full_screen_camera", "run_bench", "save_outputs",
           "summarize", "write_csv", "write_plots"]
