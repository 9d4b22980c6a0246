"""``dynlight bench-scene``: a level's load time, atlas and frame time next to thesis-room's."""

from __future__ import annotations

from pathlib import Path

from viewer.cli import options, types
from viewer.errors import UserError

NAME = "bench-scene"
HELP = ("a level's load time, atlas and lerp frame time next to thesis-room's, and albedo textures drawn per "
        "texture vs from an array")


def add_arguments(p) -> None:
    options.add_bake_options(p)
    p.add_argument("--json", type=Path, help="write the numbers as JSON")
    p.add_argument("--size", type=types.size, default="1920x1080", help="WxH of the frames (default: 1920x1080)")
    p.add_argument("--seconds", type=types.number, default=6.0, help="seconds of lerp frames per scene (default: 6)")


def run(args) -> int:
    from viewer.bench.scene import run_scene_benchmark

    settings = options.settings(args)
    options.check_out(args.json, "--json")
    if not (0 < args.seconds <= 600):
        raise UserError(f"--seconds must be in (0, 600], got {args.seconds}")
    run_scene_benchmark(args.scene, args.up, settings, args.json, size=args.size, seconds=args.seconds,
                        progress=not args.quiet)
    return 0
