"""``dynlight bench``: frame times of every mode (full screen, dolly, polygon scaling) and memory."""

from __future__ import annotations

from pathlib import Path

from viewer.cli import options, types
from viewer.errors import UserError

NAME = "bench"
HELP = "frame times of every mode: full screen, dolly, polygon scaling, memory"


def add_arguments(p) -> None:
    options.add_bake_options(p)
    p.add_argument("--coeffs", type=types.positive_int, default=None, help="K (default: 32, or N if fewer samples)")
    options.add_quant_option(p)
    p.add_argument("--json", type=Path, help="write the report as JSON (docs/formats.md)")
    p.add_argument("--csv", type=Path, help="write every measured frame as CSV")
    p.add_argument("--plots", type=Path, help="folder for the PNG plots")
    p.add_argument("--report", type=Path, help="write a markdown report (docs/benchmarks.md)")
    p.add_argument("--size", type=types.size, default="1920x1080", help="WxH (default: 1920x1080)")
    p.add_argument("--seconds", type=types.number, default=4.0,
                   help="seconds per mode in the full-screen run (default: 4)")
    p.add_argument("--quick", action="store_true", help="a tiny run (320x180, few frames, 2 polygon sizes): smoke test")


def run(args) -> int:
    from dataclasses import replace

    from viewer.bench import QUICK, BenchConfig, format_summary, run_bench, save_outputs
    from viewer.cache import cached_bake_path
    from viewer.headless import create_context
    from viewer.pipeline import load_view_data

    for path, what in ((args.json, "--json"), (args.csv, "--csv"), (args.report, "--report")):
        options.check_out(path, what)
    config = QUICK if args.quick else replace(BenchConfig(), size=args.size, seconds=args.seconds)
    if not (0 < config.seconds <= 600):
        raise UserError(f"--seconds must be in (0, 600], got {config.seconds}")
    settings = options.settings(args)
    data = load_view_data(args.scene, settings, keep=args.coeffs, quantizer=args.quant, progress=not args.quiet,
                          up=args.up)
    ctx = create_context()
    report, rows = run_bench(data, config, ctx, bake_path=cached_bake_path(data.scene, settings),
                             progress=not args.quiet)
    print(format_summary(report))
    command = "dynlight bench" + (" --quick" if args.quick else "") + \
              " --json docs/benchmarks.json --csv docs/benchmarks.csv --plots docs --report docs/benchmarks.md"
    save_outputs(report, rows, args.json, args.csv, args.plots, args.report, command=command)
    return 0
