"""Command line: ``dynlight [view]``, ``bake``, ``encode``, ``expand``, ``shot``, ``quality``, ``bench``,
``export-scenes``, ``cache``, ``bench-bake``, ``bench-scene``.

One module per command (``COMMAND_MODULES``, in the order of ``--help``), each with ``NAME``,
``HELP``, ``add_arguments(parser)`` and ``run(args) -> exit status``; what several share (the
scene, bake and view options, the one-line-error parser) is in options.py, the argument types
(positive integer, phase, size, mode, camera, ...) in types.py. A new command is one new module
plus its name here.

Exit status (docs/formats.md): 0 success, 2 bad input (one line on stderr), 1 other failure.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from viewer import __version__
from viewer.cli.options import Parser
from viewer.errors import UserError

COMMAND_MODULES = ("view", "shot", "bake", "encode", "expand", "quality", "bench", "export_scenes", "cache",
                   "bench_bake", "bench_scene")  # viewer/cli/<module>.py

_Parser = Parser  # the name other code has used


def _commands() -> dict:
    """{command name: its module}, in the order of COMMAND_MODULES."""
    modules = [importlib.import_module(f"viewer.cli.{m}") for m in COMMAND_MODULES]
    return {m.NAME: m for m in modules}


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="dynlight", description="Lightmaps for a sun that moves along a fixed, looping path.")
    parser.add_argument("--version", action="version", version=f"dynlight {__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=Parser)
    for name, module in _commands().items():
        module.add_arguments(sub.add_parser(name, help=module.HELP))
    return parser


COMMANDS = {name: module.run for name, module in _commands().items()}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help", "--version"):
        argv = ["view", *argv]
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except UserError as exc:
        print(f"dynlight: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dynlight: interrupted; nothing was written", file=sys.stderr)
        return 130
    except OSError as exc:  # a path that could not be read or written
        print(f"dynlight: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
