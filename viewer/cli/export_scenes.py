"""``dynlight export-scenes``: the built-in scenes written as glTF binaries."""

from __future__ import annotations

from pathlib import Path

from viewer.errors import UserError

NAME = "export-scenes"
HELP = "write the built-in scenes as glTF (.glb) files"


def add_arguments(p) -> None:
    p.add_argument("--out-dir", type=Path, default=Path("."),
                   help="folder (default: the current directory; the repository's copies are in assets/scenes)")


def run(args) -> int:
    from viewer.scene import export_builtin_scenes

    if args.out_dir.exists() and not args.out_dir.is_dir():
        raise UserError(f"--out-dir {args.out_dir} is not a directory")
    for path in export_builtin_scenes(args.out_dir):
        print(f"export-scenes: wrote {path}")
    return 0
