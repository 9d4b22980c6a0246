"""``dynlight expand``: the lightmap at a phase, rebuilt from an encoded file."""

from __future__ import annotations

from pathlib import Path

from viewer.cli import options, types
from viewer.errors import UserError

NAME = "expand"
HELP = "rebuild the lightmap at a phase from an encoded file"


def add_arguments(p) -> None:
    p.add_argument("codedfile", type=Path)
    p.add_argument("--phase", type=types.phase, required=True, help="phase in [0, 1)")
    from viewer.codec.registry import CODECS

    p.add_argument("--codec", default=None,
                   help=f"refuse the file unless this codec made it: {', '.join(CODECS)} (default: any of them)")
    p.add_argument("--out", type=Path, required=True,
                   help="OUT.png (rounded to 8 bits) or OUT.npy ((H, W, 3) float32, values 0..255)")


def run(args) -> int:
    import numpy as np

    from viewer.assets import atomic_path
    from viewer.codec.codecfile import decode, read_encoded

    suffix = args.out.suffix.lower()
    if suffix not in (".png", ".npy"):
        raise UserError(f"--out must end in .png or .npy, got {args.out}")
    options.check_out(args.out)
    if args.codec is not None:
        from viewer.codec.registry import get_codec

        get_codec(args.codec)
    meta, arrays = read_encoded(args.codedfile, codec=args.codec)
    image = decode(meta, arrays).expand(args.phase)
    if suffix == ".png":
        from PIL import Image

        from viewer.contact import save_png

        save_png(Image.fromarray(np.rint(image).astype(np.uint8)), args.out)
    else:
        with atomic_path(args.out) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, image.astype(np.float32), allow_pickle=False)
    print(f"expand: wrote {args.out} ({meta['codec']} v{meta['codec_version']}, phase {args.phase:g}, "
          f"sample index {args.phase * meta['N']:.3f})")
    return 0
