"""``dynlight bake``: ray-trace one lightmap per sun sample into a bake file."""

from __future__ import annotations

import json
import time
from pathlib import Path

from viewer.cli import options
from viewer.errors import UserError

NAME = "bake"
HELP = "ray-trace one lightmap per sun sample into a bake file"


def add_arguments(p) -> None:
    options.add_bake_options(p)
    p.add_argument("--out", type=Path, required=True, help="bake file to write (.npz)")
    p.add_argument("--export-dir", type=Path, help="also write every sample as a PNG into this folder")
    p.add_argument("--stats", type=Path, help="write timing and ray counts as JSON")


def run(args) -> int:
    from viewer.bake import bake
    from viewer.contact import export_samples
    from viewer.scene import load_scene

    options.check_out(args.out)
    if args.out.suffix != ".npz":
        raise UserError(f"--out must name a .npz file, got {args.out}")
    options.check_out(args.stats, "--stats")
    settings = options.settings(args)
    scene = load_scene(args.scene, up=args.up)
    start = time.perf_counter()
    result = bake(scene, settings, progress=not args.quiet, out=args.out)
    stats = result.stats.as_dict()
    stats["total_s"] = time.perf_counter() - start
    print(f"bake: wrote {args.out} ({settings.samples} x {settings.resolution}x{settings.resolution}, "
          f"{stats['total_s']:.1f} s, {stats['sun_rays_per_s'] / 1e6:.1f} M sun rays/s)")
    if args.export_dir:
        export_samples(result.arrays["samples"], args.export_dir, progress=not args.quiet)
        print(f"bake: wrote {settings.samples} PNGs into {args.export_dir}")
    if args.stats:
        from viewer.assets import atomic_write_bytes

        atomic_write_bytes(args.stats, json.dumps(stats, indent=2).encode())
    return 0
