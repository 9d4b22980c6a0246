"""``dynlight quality``: PSNR and SSIM of every codec's rows against a denser ground-truth bake."""

from __future__ import annotations

from pathlib import Path

from viewer import constants
from viewer.cli import options, types
from viewer.errors import UserError

NAME = "quality"
HELP = "PSNR/SSIM of every method against an 8x denser ground-truth bake"


def add_arguments(p) -> None:
    p.add_argument("--json", type=Path, help="write the report as JSON (docs/formats.md)")
    p.add_argument("--report", type=Path, help="write a markdown table")
    p.add_argument("--plot", type=Path, help="write a rate-distortion PNG (PSNR against bytes)")
    options.add_scene_options(p)
    p.add_argument("--resolution", type=types.positive_int, default=256, help="texels per side (default: 256)")
    p.add_argument("--samples", type=types.positive_int, default=constants.SAMPLES,
                   help=f"baked samples the methods use (default: {constants.SAMPLES})")
    p.add_argument("--factor", type=types.positive_int, default=8,
                   help="truth phases per sample (default: 8, i.e. 1024 truth phases)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args) -> int:
    from viewer.quality import run_quality

    if args.samples % 16:
        raise UserError(f"--samples must be a multiple of 16 (for lerp-N/16), got {args.samples}")
    if args.samples < 64:
        raise UserError(f"--samples must be at least 64 (dct-64 is one of the methods), got {args.samples}")
    if args.factor < 2:
        raise UserError(f"--factor must be at least 2 (truth phases between samples), got {args.factor}")
    for path, what in ((args.json, "--json"), (args.report, "--report"), (args.plot, "--plot")):
        options.check_out(path, what)
    run_quality(args.scene, args.resolution, args.samples, args.factor, args.json, args.report, args.plot,
                progress=not args.quiet, up=args.up)
    return 0
