"""``dynlight bench-bake``: a bake's ray throughput against Embree's own."""

from __future__ import annotations

from pathlib import Path

from viewer.cli import options

NAME = "bench-bake"
HELP = "time a bake: rays/s against Embree's own occlusion throughput"


def add_arguments(p) -> None:
    options.add_bake_options(p)
    p.add_argument("--json", type=Path, help="write the numbers as JSON")


def run(args) -> int:
    from viewer.bench.bake import run_bake_benchmark

    settings = options.settings(args)
    options.check_out(args.json, "--json")
    run_bake_benchmark(args.scene, settings, args.json, progress=not args.quiet, up=args.up)
    return 0
