"""What several commands share: the parser class, the scene, bake and view options, and the
helpers that turn them into settings and data.

The help of ``--scene``, ``--up``, ``--mode`` and ``--quant`` is written from the registries
(viewer/scene's formats and built-in scenes, the render modes, the codecs' quantizers), so that a
new entry shows without editing this file.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

from viewer import constants
from viewer.cli import types
from viewer.errors import UserError

# A value that starts with '-' but is no option: a negative number or a list of numbers
# (--camera -120,40,12). argparse alone takes such a token for an unknown option unless it is a
# plain negative number, and then says "expected one argument".
_NEGATIVE_VALUE = re.compile(r"-\.?\d")


class Parser(argparse.ArgumentParser):
    """argparse that reports bad arguments as one line and exit status 2, and that takes a
    negative value after an option and a space (``--camera -120,40,12``) as that option's value."""

    def error(self, message):
        print(f"dynlight: error: {message}", file=sys.stderr)
        raise SystemExit(2)

    def parse_known_args(self, args=None, namespace=None):
        args = list(sys.argv[1:] if args is None else args)
        return super().parse_known_args(self._join_negative_values(args), namespace)

    def _join_negative_values(self, args: list[str]) -> list[str]:
        """``[--opt, -1,2]`` -> ``[--opt=-1,2]`` for the options of this parser that take one value."""
        takes_one = {s for a in self._actions if a.option_strings and a.nargs is None for s in a.option_strings}
        every = [s for a in self._actions for s in a.option_strings]

        def one_value(arg: str) -> bool:  # the option itself, or an abbreviation argparse resolves to it alone
            if arg in every:
                return arg in takes_one
            matches = [s for s in every if s.startswith(arg)] if self.allow_abbrev and arg.startswith("--") else []
            return len(matches) == 1 and matches[0] in takes_one

        out, i = [], 0
        while i < len(args):
            arg = args[i]
            if arg == "--":
                out.extend(args[i:])
                break
            if i + 1 < len(args) and _NEGATIVE_VALUE.match(args[i + 1]) and one_value(arg):
                out.append(f"{arg}={args[i + 1]}")
                i += 2
                continue
            out.append(arg)
            i += 1
        return out


# --- options a --bake-file overrides ----------------------------------------------------------------
# Their actions note on the namespace that they were given, so that a command reading a bake file
# can name the ones it ignores (their values alone cannot tell: a default may have been typed).

GIVEN = "bake_options_given"  # namespace attribute: the bake options on the command line, by flag


def _note(namespace, action) -> None:
    flag = action.option_strings[0]
    given = getattr(namespace, GIVEN, ())
    if flag not in given:
        setattr(namespace, GIVEN, (*given, flag))


class _Store(argparse._StoreAction):
    def __call__(self, parser, namespace, values, option_string=None):
        super().__call__(parser, namespace, values, option_string)
        _note(namespace, self)


class _StoreTrue(argparse._StoreTrueAction):
    def __call__(self, parser, namespace, values, option_string=None):
        super().__call__(parser, namespace, values, option_string)
        _note(namespace, self)


class _Append(argparse._AppendAction):
    def __call__(self, parser, namespace, values, option_string=None):
        super().__call__(parser, namespace, values, option_string)
        _note(namespace, self)


def given_bake_options(args) -> tuple[str, ...]:
    """The bake options (add_bake_options, beyond --scene, --up and --quiet) on the command line."""
    return getattr(args, GIVEN, ())


# --- the options ------------------------------------------------------------------------------------

def add_scene_options(p: argparse.ArgumentParser) -> None:
    from viewer.scene import DEFAULT_SCENE, UP_CHOICES, describe_scenes, describe_up

    p.add_argument("--scene", default=DEFAULT_SCENE, help=f"{describe_scenes()} (default: {DEFAULT_SCENE})")
    p.add_argument("--up", choices=UP_CHOICES, default="auto",
                   help=f"the file's up axis: {describe_up()} (default: auto)")


def add_bake_options(p: argparse.ArgumentParser) -> None:
    add_scene_options(p)
    p.add_argument("--resolution", action=_Store, type=types.positive_int, default=constants.RESOLUTION,
                   help=f"atlas size in texels per side (default: {constants.RESOLUTION})")
    p.add_argument("--samples", action=_Store, type=types.positive_int, default=constants.SAMPLES,
                   help=f"sun positions over one cycle (default: {constants.SAMPLES})")
    p.add_argument("--shadow-rays", action=_Store, type=types.positive_int, default=constants.SHADOW_RAYS,
                   help=f"jittered shadow rays per texel and sample (default: {constants.SHADOW_RAYS})")
    p.add_argument("--sky-rays", action=_Store, type=types.positive_int, default=constants.SKY_RAYS,
                   help=f"sky-visibility rays per texel (default: {constants.SKY_RAYS})")
    p.add_argument("--yaw-deg", action=_Store, type=types.number, default=constants.SUN_YAW_DEG,
                   help=f"yaw of the sun's arc in degrees (default: {constants.SUN_YAW_DEG:g}; the thesis: 0)")
    p.add_argument("--lightmap-uv", action=_Store, choices=("auto", "file", "generate"), default="auto",
                   help="lightmap UVs: the file's TEXCOORD_1 where valid, else generated (auto); the file's "
                        "(file, an error where missing or invalid); always generated with xatlas (generate) "
                        "(default: auto)")
    p.add_argument("--lightmap-scale", action=_Append, default=[], metavar="PATTERN=S",
                   help="texel density multiplier S for objects whose node or mesh name matches the glob PATTERN "
                        "(repeatable; later ones win; overrides a node's extras.lightmap_scale)")
    p.add_argument("--bounces", action=_Store, type=types.integer, default=constants.BOUNCES,
                   help=f"diffuse bounces of the sun's, the sky's and emitted light, 0..{constants.BOUNCES_MAX} "
                        f"(0: direct light only) (default: {constants.BOUNCES})")
    p.add_argument("--sky-strength", action=_Store, type=types.number, default=constants.SKY_STRENGTH,
                   help=f"multiplier of the sky term, finite and >= 0 (0: the sun alone) "
                        f"(default: {constants.SKY_STRENGTH:g})")
    p.add_argument("--no-sun-transitions", action=_StoreTrue,
                   help="skip the search for the phases where each texel's sun visibility changes (the sunvis "
                        "codec needs it; the samples are the same either way)")
    p.add_argument("--emission-scale", action=_Store, type=types.number, default=constants.EMISSION_SCALE,
                   help="multiplier of the scene's emissive materials (emissiveFactor x strength x texture), "
                        f"finite and >= 0 (0: no emission) (default: {constants.EMISSION_SCALE:g})")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def add_view_options(p: argparse.ArgumentParser) -> None:
    from viewer.codec.sigmoid import CURVES
    from viewer.render.modes import shot_modes

    p.add_argument("--mode", type=types.mode, default=None,
                   help=", ".join(shot_modes()) + " (default: sunvis; gpu-idct for a bake without the sun-visibility "
                        "transitions)")
    p.add_argument("--phase", type=types.phase, default=None, help="phase of the sun in [0, 1) (default: 0.3)")
    p.add_argument("--coeffs", type=types.positive_int, default=None,
                   help=f"K, DCT coefficients (default: {constants.COEFFS}, or N if fewer samples)")
    add_quant_option(p)
    p.add_argument("--no-blur", action="store_true", help="start with the 5x5 blur off")
    curve = p.add_mutually_exclusive_group()
    curve.add_argument("--sigmoid", choices=CURVES + ("off",), default=None,
                       help="the contrast curve of eq. 4.2: monotone (a(t) clamped to [-2, 4], never crushes "
                            "shadows), thesis (the thesis's exact curve) or off (default: monotone)")
    curve.add_argument("--no-sigmoid", action="store_true", help="the same as --sigmoid off")
    p.add_argument("--light-only", action="store_true", help="show the light alone (albedo 1)")
    p.add_argument("--bake-file", type=Path, default=None,
                   help="use this bake file (from `dynlight bake`) instead of the cached bake; --scene (and --up) "
                        "must name the scene it was baked from; the other bake options (--resolution ... "
                        "--emission-scale) choose a bake dynlight makes and are ignored with it, with a warning")


def add_quant_option(p: argparse.ArgumentParser) -> None:
    """--quant of the commands that show the DCT modes (view, shot, bench)."""
    choices = types.view_quantizers()
    p.add_argument("--quant", type=types.view_quantizer, default=constants.QUANTIZER,
                   help=f"quantizer of the DCT layers: {', '.join(choices)} (default: {constants.QUANTIZER})")


# --- from options to work ---------------------------------------------------------------------------

def check_out(path: Path | None, what: str = "--out") -> None:
    """Refuse an output path that cannot be written, before any work is done."""
    if path is None:
        return
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{what} {path} is a directory")
    parent = path.parent if str(path.parent) else Path(".")
    existing = next((p for p in [parent, *parent.parents] if p.exists()), None)
    if existing is None or not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise UserError(f"{what} {path}: cannot write in {parent}")


def settings(args):
    """The BakeSettings of the bake options, checked (values, then memory) before the scene loads."""
    from viewer.bake import BakeSettings
    from viewer.bake.atlas import parse_lightmap_scale

    s = BakeSettings(resolution=args.resolution, samples=args.samples, shadow_rays=args.shadow_rays,
                     sky_rays=args.sky_rays, yaw_deg=args.yaw_deg, lightmap_uv=args.lightmap_uv,
                     lightmap_scale=tuple(parse_lightmap_scale(t) for t in args.lightmap_scale),
                     bounces=args.bounces, sky_strength=args.sky_strength,
                     sun_transitions=not args.no_sun_transitions, emission_scale=args.emission_scale)
    s.validate()
    s.check_memory()  # before the scene loads: a bake (or its file) that cannot fit is refused up front
    return s


def view_settings(args):
    """The bake settings of a command that views (view, shot): checked as ``settings`` does, or,
    with --bake-file, None (the file's bake applies) after one line naming the bake options given
    with it, which it ignores. Call it before the command prints or loads anything."""
    if args.bake_file is None:
        from viewer.codec.registry import get_codec

        s = settings(args)
        # the viewer's DCT layers of that bake (its --coeffs, --quant), refused now rather than after the bake
        get_codec("dct").options(s.samples, K=min(constants.COEFFS, s.samples) if args.coeffs is None else args.coeffs,
                                 quantizer=args.quant, prefilter="blur5")
        return s
    if not Path(args.bake_file).exists():
        raise UserError(f"bake file not found: {args.bake_file}")
    ignored = given_bake_options(args)
    if ignored:
        print(f"dynlight: warning: {', '.join(ignored)} ignored: --bake-file {args.bake_file} gives the bake "
              "(the bake options choose a bake dynlight makes)", file=sys.stderr)
    return None


def sigmoid(args) -> str:
    """The curve --sigmoid names (--no-sigmoid: off; neither: monotone)."""
    from viewer.codec.sigmoid import DEFAULT_CURVE

    return "off" if args.no_sigmoid else (args.sigmoid or DEFAULT_CURVE)


DEFAULT_PHASE = 0.3  # where view and shot start without --phase


def view_data(args, bake_settings):
    """The ViewData of a view or shot command (``bake_settings`` from ``view_settings``)."""
    from viewer.pipeline import load_view_data

    return load_view_data(args.scene, bake_settings, keep=args.coeffs, quantizer=args.quant,
                          bake_file=args.bake_file, progress=not args.quiet, up=args.up)


def default_mode(data, command: str) -> str:
    """The mode to start in without --mode: sunvis, or gpu-idct (said in one line) for a bake that
    lacks the sun-visibility transitions."""
    from viewer.render.modes import DEFAULT_MODE, default_mode as registry_default

    mode = registry_default(data.bake.keys())
    if mode != DEFAULT_MODE:
        print(f"{command}: the bake has no sun-visibility transitions (made elsewhere, or with "
              f"--no-sun-transitions): starting in {mode} instead of {DEFAULT_MODE}")
    return mode
