"""Command line: ``dynlight [view]``, ``bake``, ``encode``, ``expand``, ``shot``, ``quality``, ``bench``,
``export-scenes``, ``cache``, ``bench-bake``, ``bench-scene``.

Exit status (docs/formats.md): 0 success, 2 bad input (one line on stderr), 1 other failure.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from viewer import __version__, constants
from viewer.errors import UserError


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad arguments as one line and exit status 2."""

    def error(self, message):
        print(f"dynlight: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _check_out(path: Path | None, what: str = "--out") -> None:
    """Refuse an output path that cannot be written, before any work is done."""
    import os

    if path is None:
        return
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{what} {path} is a directory")
    parent = path.parent if str(path.parent) else Path(".")
    existing = next((p for p in [parent, *parent.parents] if p.exists()), None)
    if existing is None or not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise UserError(f"{what} {path}: cannot write in {parent}")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def _add_scene_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", default="thesis-room",
                   help="built-in scene (thesis-room, five-cubes) or a glTF 2.0 (.gltf, .glb), OBJ or PLY file "
                        "(default: thesis-room)")
    p.add_argument("--up", choices=("auto", "y", "z"), default="auto",
                   help="the file's up axis: auto (glTF: y, as its spec says; OBJ/PLY: z), y or z (default: auto)")


def _add_bake_options(p: argparse.ArgumentParser) -> None:
    _add_scene_options(p)
    p.add_argument("--resolution", type=_positive_int, default=constants.RESOLUTION,
                   help=f"atlas size in texels per side (default: {constants.RESOLUTION})")
    p.add_argument("--samples", type=_positive_int, default=constants.SAMPLES,
                   help=f"sun positions over one cycle (default: {constants.SAMPLES})")
    p.add_argument("--shadow-rays", type=_positive_int, default=constants.SHADOW_RAYS,
                   help=f"jittered shadow rays per texel and sample (default: {constants.SHADOW_RAYS})")
    p.add_argument("--sky-rays", type=_positive_int, default=constants.SKY_RAYS,
                   help=f"sky-visibility rays per texel (default: {constants.SKY_RAYS})")
    p.add_argument("--yaw-deg", type=float, default=constants.SUN_YAW_DEG,
                   help=f"yaw of the sun's arc in degrees (default: {constants.SUN_YAW_DEG:g}; the thesis: 0)")
    p.add_argument("--lightmap-uv", choices=("auto", "file", "generate"), default="auto",
                   help="lightmap UVs: the file's TEXCOORD_1 where valid, else generated (auto); the file's "
                        "(file, an error where missing or invalid); always generated with xatlas (generate) "
                        "(default: auto)")
    p.add_argument("--lightmap-scale", action="append", default=[], metavar="PATTERN=S",
                   help="texel density multiplier S for objects whose node or mesh name matches the glob PATTERN "
                        "(repeatable; later ones win; overrides a node's extras.lightmap_scale)")
    p.add_argument("--bounces", type=_int, default=constants.BOUNCES,
                   help=f"diffuse bounces of the sun's, the sky's and emitted light, 0..{constants.BOUNCES_MAX} "
                        f"(0: direct light only) (default: {constants.BOUNCES})")
    p.add_argument("--sky-strength", type=_float, default=constants.SKY_STRENGTH,
                   help=f"multiplier of the sky term, finite and >= 0 (0: the sun alone) "
                        f"(default: {constants.SKY_STRENGTH:g})")
    p.add_argument("--no-sun-transitions", action="store_true",
                   help="skip the search for the phases where each texel's sun visibility changes (the sunvis "
                        "codec needs it; the samples are the same either way)")
    p.add_argument("--emission-scale", type=_float, default=constants.EMISSION_SCALE,
                   help="multiplier of the scene's emissive materials (emissiveFactor x strength x texture), "
                        f"finite and >= 0 (0: no emission) (default: {constants.EMISSION_SCALE:g})")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _add_view_options(p: argparse.ArgumentParser) -> None:
    from viewer.render.modes import shot_modes

    p.add_argument("--mode", default=None,
                   help=", ".join(shot_modes()) + " (default: sunvis; gpu-idct for a bake without the sun-visibility "
                        "transitions)")
    p.add_argument("--phase", type=float, default=None, help="phase of the sun in [0, 1) (default: 0.3)")
    p.add_argument("--coeffs", type=_positive_int, default=None,
                   help=f"K, DCT coefficients (default: {constants.COEFFS}, or N if fewer samples)")
    p.add_argument("--quant", default=constants.QUANTIZER,
                   help=f"quantizer: thesis, affine8, float16 (default: {constants.QUANTIZER})")
    p.add_argument("--no-blur", action="store_true", help="start with the 5x5 blur off")
    from viewer.codec.sigmoid import CURVES

    curve = p.add_mutually_exclusive_group()
    curve.add_argument("--sigmoid", choices=CURVES + ("off",), default=None,
                       help="the contrast curve of eq. 4.2: monotone (a(t) clamped to [-2, 4], never crushes "
                            "shadows), thesis (the thesis's exact curve) or off (default: monotone)")
    curve.add_argument("--no-sigmoid", action="store_true", help="the same as --sigmoid off")
    p.add_argument("--light-only", action="store_true", help="show the light alone (albedo 1)")
    p.add_argument("--bake-file", type=Path, default=None,
                   help="use this bake file (from `dynlight bake`) instead of the cached bake; --scene must "
                        "name the scene it was baked from")


def _sigmoid(args) -> str:
    """The curve --sigmoid names (--no-sigmoid: off; neither: monotone)."""
    from viewer.codec.sigmoid import DEFAULT_CURVE

    return "off" if args.no_sigmoid else (args.sigmoid or DEFAULT_CURVE)


def _view_data(args):
    from viewer.pipeline import load_view_data

    if args.phase is None:
        args.phase = 0.3
    if not (0.0 <= args.phase < 1.0):
        raise UserError(f"--phase must be in [0, 1), got {args.phase}")
    return load_view_data(args.scene, _settings(args), keep=args.coeffs, quantizer=args.quant,
                          bake_file=args.bake_file, progress=not args.quiet, up=args.up)


def _settings(args):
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


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="dynlight", description="Lightmaps for a sun that moves along a fixed, looping path.")
    parser.add_argument("--version", action="version", version=f"dynlight {__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    p = sub.add_parser("view", help="main job (default): the interactive viewer (bakes and encodes on first use)")
    _add_bake_options(p)
    _add_view_options(p)
    p.add_argument("--window", choices=("glfw", "headless"), default=None,
                   help="glfw (a real window) or headless (EGL, scripted); default: glfw where a display "
                        "exists, else a headless contact sheet and frame-time table")
    p.add_argument("--frames", type=_positive_int, default=None,
                   help="stop after this many frames (--window headless default: 120; without a display: timed "
                        "frames per mode, default 8)")
    p.add_argument("--log-frames", type=Path,
                   help="CSV with one row per frame: frame, mode, phase, ms per pass, sigmoid curve")
    p.add_argument("--size", default=None,
                   help="window size WxH (default: 1280x720; without a display: of the timed frames, default 960x540)")
    p.add_argument("--speed", type=float, default=1.0, help="sun speed, x one cycle per 64 s (default: 1)")
    p.add_argument("--paused", action="store_true", help="start with the sun paused")
    p.add_argument("--no-hud", action="store_true", help="no on-screen HUD")
    p.add_argument("--out", type=Path, default=Path("dynlight-contact-sheet.png"),
                   help="where no display exists: the contact sheet PNG (default: ./dynlight-contact-sheet.png)")

    p = sub.add_parser("shot", help="render one frame headless (EGL) into a PNG")
    _add_bake_options(p)
    _add_view_options(p)
    p.add_argument("--size", default="1280x720", help="WxH pixels (default: 1280x720)")
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--phases", default=None, metavar="P1,P2,...",
                   help="instead of --phase: a strip of one frame per phase side by side, each labelled with its "
                        "hour (WxH is the size of one frame)")
    p.add_argument("--camera", default=None,
                   help="orbit camera yaw,pitch,distance[,x,y,z] (degrees, degrees, metres; the orbit's centre in "
                        "metres; default: the scene's own view, or one framed from its bounds)")

    p = sub.add_parser("bake", help="ray-trace one lightmap per sun sample into a bake file")
    _add_bake_options(p)
    p.add_argument("--out", type=Path, required=True, help="bake file to write (.npz)")
    p.add_argument("--export-dir", type=Path, help="also write every sample as a PNG into this folder")
    p.add_argument("--stats", type=Path, help="write timing and ray counts as JSON")

    p = sub.add_parser("encode", help="encode a bake file along time with a temporal codec (default: the thesis's "
                                      "DCT, K quantized coefficient layers)")
    p.add_argument("bakefile", type=Path)
    p.add_argument("--codec", default=None,
                   help="temporal codec: dct (the thesis's DCT), lerp or nearest (keyframes) (default: dct)")
    p.add_argument("--coeffs", type=_positive_int, default=None,
                   help="layers kept: dct: K, coefficients (default: 32); lerp, nearest: keyframes, a divisor of N "
                        "(default: N)")
    p.add_argument("--quant", default=None,
                   help="quantizer: dct: thesis, affine8, float16 (default: affine8); lerp, nearest: uint8")
    p.add_argument("--prefilter", default=None,
                   help="dct: none or blur5 (the thesis's 5x5 box, moved onto the layers) (default: none)")
    p.add_argument("--out", type=Path, required=True, help="encoded file to write (.npz)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("expand", help="rebuild the lightmap at a phase from an encoded file")
    p.add_argument("codedfile", type=Path)
    p.add_argument("--phase", type=float, required=True, help="phase in [0, 1)")
    p.add_argument("--codec", default=None,
                   help="refuse the file unless this codec made it (default: any codec this dynlight has)")
    p.add_argument("--out", type=Path, required=True,
                   help="OUT.png (rounded to 8 bits) or OUT.npy ((H, W, 3) float32, values 0..255)")

    p = sub.add_parser("quality", help="PSNR/SSIM of every method against an 8x denser ground-truth bake")
    p.add_argument("--json", type=Path, help="write the report as JSON (docs/formats.md)")
    p.add_argument("--report", type=Path, help="write a markdown table")
    p.add_argument("--plot", type=Path, help="write a rate-distortion PNG (PSNR against bytes)")
    _add_scene_options(p)
    p.add_argument("--resolution", type=_positive_int, default=256, help="texels per side (default: 256)")
    p.add_argument("--samples", type=_positive_int, default=constants.SAMPLES,
                   help=f"baked samples the methods use (default: {constants.SAMPLES})")
    p.add_argument("--factor", type=_positive_int, default=8,
                   help="truth phases per sample (default: 8, i.e. 1024 truth phases)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")

    p = sub.add_parser("bench", help="frame times of every mode: full screen, dolly, polygon scaling, memory")
    _add_bake_options(p)
    p.add_argument("--coeffs", type=_positive_int, default=None, help="K (default: 32, or N if fewer samples)")
    p.add_argument("--quant", default=constants.QUANTIZER, help=f"quantizer (default: {constants.QUANTIZER})")
    p.add_argument("--json", type=Path, help="write the report as JSON (docs/formats.md)")
    p.add_argument("--csv", type=Path, help="write every measured frame as CSV")
    p.add_argument("--plots", type=Path, help="folder for the PNG plots")
    p.add_argument("--report", type=Path, help="write a markdown report (docs/benchmarks.md)")
    p.add_argument("--size", default="1920x1080", help="WxH (default: 1920x1080)")
    p.add_argument("--seconds", type=float, default=4.0, help="seconds per mode in the full-screen run (default: 4)")
    p.add_argument("--quick", action="store_true", help="a tiny run (320x180, few frames, 2 polygon sizes): smoke test")

    p = sub.add_parser("export-scenes", help="write the built-in scenes as glTF (.glb) files")
    p.add_argument("--out-dir", type=Path, default=Path("."),
                   help="folder (default: the current directory; the repository's copies are in assets/scenes)")

    p = sub.add_parser("cache", help="list or empty the bake cache ($DYNLIGHT_CACHE_DIR, else ~/.cache/dynlight)")
    p.add_argument("action", choices=("list", "clear"),
                   help="list: every entry with its size and last use; clear: remove them all")

    p = sub.add_parser("bench-bake", help="time a bake: rays/s against Embree's own occlusion throughput")
    _add_bake_options(p)
    p.add_argument("--json", type=Path, help="write the numbers as JSON")

    p = sub.add_parser("bench-scene", help="a level's load time, atlas and lerp frame time next to thesis-room's, "
                                           "and albedo textures drawn per texture vs from an array")
    _add_bake_options(p)
    p.add_argument("--json", type=Path, help="write the numbers as JSON")
    p.add_argument("--size", default="1920x1080", help="WxH of the frames (default: 1920x1080)")
    p.add_argument("--seconds", type=float, default=6.0, help="seconds of lerp frames per scene (default: 6)")
    return parser


def _cmd_bake(args) -> int:
    from viewer.bake import bake, write_bake
    from viewer.contact import export_samples
    from viewer.scene import load_scene

    _check_out(args.out)
    if args.out.suffix != ".npz":
        raise UserError(f"--out must name a .npz file, got {args.out}")
    _check_out(args.stats, "--stats")
    settings = _settings(args)
    scene = load_scene(args.scene, up=args.up)
    start = time.perf_counter()
    result = bake(scene, settings, progress=not args.quiet)
    write_start = time.perf_counter()
    write_bake(args.out, result)
    stats = result.stats.as_dict()
    stats["write_s"] = time.perf_counter() - write_start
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


def _default_mode(data, command: str) -> str:
    """The mode to start in without --mode: sunvis, or gpu-idct (said in one line) for a bake that
    lacks the sun-visibility transitions."""
    from viewer.render.modes import DEFAULT_MODE, default_mode

    mode = default_mode(data.bake.keys())
    if mode != DEFAULT_MODE:
        print(f"{command}: the bake has no sun-visibility transitions (made elsewhere, or with "
              f"--no-sun-transitions): starting in {mode} instead of {DEFAULT_MODE}")
    return mode


def _has_display() -> bool:
    import os

    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _cmd_view(args) -> int:
    from viewer.headless import parse_mode, parse_size

    import math

    mode, impl = parse_mode(args.mode) if args.mode else (None, None)
    size = parse_size(args.size) if args.size else constants.WINDOW_SIZE
    if not (math.isfinite(args.speed) and 0.0 <= args.speed <= max(constants.SPEED_STEPS)):
        raise UserError(f"--speed must be in [0, {max(constants.SPEED_STEPS):g}], got {args.speed}")
    _check_out(args.log_frames, "--log-frames")
    _check_out(args.out)
    window = args.window
    if window == "glfw" and not _has_display():
        raise UserError("no display found (DISPLAY is not set): use --window headless, or run under Xvfb")
    if window is None and not _has_display():
        print("dynlight: no display found; rendering headless instead (contact sheet and frame-time table)")
        return _headless_main_job(args, size if args.size else None)
    window = window or "glfw"
    from viewer.app import ViewOptions, run

    data = _view_data(args)
    mode = mode or _default_mode(data, "view")
    options = ViewOptions(data=data, mode=mode, phase=args.phase, implementation=impl or "fast",
                          blur=not args.no_blur, sigmoid=_sigmoid(args), light_only=args.light_only,
                          paused=args.paused, speed=args.speed,
                          frames=args.frames or (120 if window == "headless" else 0),
                          log_frames=args.log_frames, hud=not args.no_hud)
    window_args = ["--window", window, "--size", f"{size[0]}x{size[1]}"]
    if window == "headless":
        window_args += ["--backend", "egl"]
    run(options, window_args)
    if args.log_frames:
        print(f"view: wrote {args.log_frames}")
    return 0


def _headless_main_job(args, size=None) -> int:
    """The main job where no display exists: a contact sheet (--out) and a frame-time table, with
    every flag of the window applied: --mode (that mode's row alone; default every mode), --phase
    (that column alone; default four phases; the timed frames start there), --frames (timed frames
    per mode), --log-frames (one row per timed frame), --size (of the timed frames), --speed and
    --paused (the sun during them), --no-blur, --sigmoid/--no-sigmoid, --light-only (every frame);
    no HUD is drawn (as with --no-hud)."""
    from viewer.headless import CONTACT_PHASES, contact_sheet, create_context, format_frame_table, frame_table
    from viewer.contact import save_png
    from viewer.render.modes import FrameState
    from viewer.render.renderer import Renderer

    phase_given = args.phase is not None
    data = _view_data(args)
    modes = [args.mode] if args.mode else None
    phases = [args.phase] if phase_given else CONTACT_PHASES
    state = FrameState(phase=args.phase, blur=not args.no_blur, sigmoid=_sigmoid(args), light_only=args.light_only)
    ctx = create_context()
    renderer = Renderer(ctx, data)
    log = None
    try:
        sheet = contact_sheet(renderer, modes=modes, phases=phases, progress=not args.quiet, state=state)
        size = size or (960, 540)
        on_frame = None
        if args.log_frames:
            from viewer.app import FrameLog

            log = FrameLog(args.log_frames)

            def on_frame(label, s, times, wall_ms):
                log.row(on_frame.count, label, s.phase, times, wall_ms, False, s.sigmoid)
                on_frame.count += 1

            on_frame.count = 0
        rows = frame_table(renderer, modes=modes, size=size, frames=args.frames, state=state,
                           speed=0.0 if args.paused else args.speed, on_frame=on_frame)
        save_png(sheet, args.out)
        print(f"view: wrote the contact sheet of {'mode ' + args.mode if args.mode else 'every mode'} to {args.out}")
        print(format_frame_table(rows, ctx.info["GL_RENDERER"], size))
        if log is not None:
            log.close()
            print(f"view: wrote {args.log_frames} ({on_frame.count} frames)")
    except BaseException:
        if log is not None:
            log.abort()
        raise
    finally:
        renderer.release()
    return 0


def _cmd_shot(args) -> int:
    import numpy as np

    from viewer.headless import create_context, parse_mode, parse_size, phase_strip, render_image, save_image
    from viewer.render.camera import camera_for_scene
    from viewer.render.modes import FrameState
    from viewer.render.renderer import Renderer

    mode = args.mode
    if mode is not None:
        parse_mode(mode)
    size = parse_size(args.size)
    if args.out.suffix.lower() != ".png":
        raise UserError(f"--out must name a .png file, got {args.out}")
    _check_out(args.out)
    phases = None
    if args.phases:
        try:
            phases = [float(v) for v in args.phases.split(",")]
        except ValueError:
            raise UserError(f"--phases must be a comma-separated list of phases, got {args.phases!r}") from None
        if not all(np.isfinite(p) and 0.0 <= p < 1.0 for p in phases) or not 1 <= len(phases) <= 16:
            raise UserError(f"--phases must list 1 to 16 phases in [0, 1), got {args.phases}")
    view = None
    if args.camera:
        try:
            values = [float(v) for v in args.camera.split(",")]
            if len(values) not in (3, 6):
                raise ValueError
        except ValueError:
            raise UserError(f"--camera must be yaw,pitch,distance or yaw,pitch,distance,x,y,z, got {args.camera!r}") \
                from None
        yaw, pitch, distance = values[:3]
        if not (np.isfinite(values).all() and distance > 0 and -90 <= pitch <= 90):
            raise UserError(f"--camera needs finite values, a pitch in [-90, 90] and a distance > 0, got {args.camera}")
        view = values
    data = _view_data(args)
    mode = mode or _default_mode(data, "shot")
    camera = camera_for_scene(data.scene)
    if view is not None:
        camera.yaw_deg, camera.pitch_deg, camera.distance = view[:3]
        if len(view) == 6:
            camera.target = tuple(view[3:])
    ctx = create_context()
    renderer = Renderer(ctx, data)
    state = FrameState(phase=args.phase, blur=not args.no_blur, sigmoid=_sigmoid(args),
                       light_only=args.light_only)
    if phases:
        strip = phase_strip(renderer, mode, state, phases, size, camera)
        from viewer.contact import save_png

        save_png(strip, args.out)
        print(f"shot: wrote {args.out} ({renderer.mode(parse_mode(mode)[0]).label(state)}, phases "
              f"{', '.join(f'{p:g}' for p in phases)}, {len(phases)} x {size[0]}x{size[1]})")
        renderer.release()
        return 0
    image, times = render_image(renderer, mode, state, size, camera=camera)
    save_image(image, args.out)
    wall = ", ".join(f"{k} {v:.1f}" for k, v in times.wall_ms.items())
    print(f"shot: wrote {args.out} ({renderer.mode(parse_mode(mode)[0]).label(state)}, phase {args.phase:g}, "
          f"{size[0]}x{size[1]}; wall ms: {wall})")
    renderer.release()
    return 0


_ENCODE_FLAGS = {"K": "--coeffs", "quantizer": "--quant", "prefilter": "--prefilter"}  # codec option: its flag


def _cmd_encode(args) -> int:
    from viewer.assets import npz_headers, write_npz
    from viewer.bake.bakefile import read_bake
    from viewer.budget import check_memory
    from viewer.codec.codecfile import encode
    from viewer.codec.registry import DEFAULT_CODEC, get_codec
    from viewer.progress import progress_bar

    _check_out(args.out)
    if args.out.suffix != ".npz":
        raise UserError(f"--out must name a .npz file, got {args.out}")
    codec = get_codec(args.codec or DEFAULT_CODEC)
    given = {"K": args.coeffs, "quantizer": args.quant, "prefilter": args.prefilter}
    headers = npz_headers(args.bakefile, kind="bake file")
    samples = headers.get("samples")
    if samples is not None and len(samples.shape) == 4:  # refuse what cannot fit before reading the bake
        n, h, w = samples.shape[:3]
        codec.check_needs(headers, f"bake file {args.bakefile}")
        options = codec.options(n, **given)
        flags = " ".join(f"{flag} {options[key]}" for key, flag in _ENCODE_FLAGS.items() if key in options)
        check_memory(codec.memory_bytes(n, h, w, options),
                     f"encoding {args.bakefile} ({n} x {h}x{w}) with --codec {codec.name} {flags}", "lower --coeffs")
    meta, arrays = read_bake(args.bakefile)
    codec.check_needs(arrays, f"bake file {args.bakefile}")
    options = codec.options(arrays["samples"].shape[0], **given)
    h = arrays["samples"].shape[1]
    with progress_bar(h, "encode", not args.quiet, unit="row") as bar:
        cmeta, carrays = encode(codec.name, meta, arrays, options, progress=bar.update)
    write_npz(args.out, carrays, cmeta)
    raw = arrays["samples"].nbytes
    coded = codec.stored_bytes(carrays)
    print(f"encode: wrote {args.out} ({codec.name} v{codec.version}, {codec.describe(options)}, N = {cmeta['N']}; "
          f"{coded / 2**20:.1f} MiB stored vs {raw / 2**20:.1f} MiB of samples)")
    return 0


def _cmd_expand(args) -> int:
    import numpy as np

    from viewer.assets import atomic_path
    from viewer.codec.codecfile import decode, read_encoded

    if not (np.isfinite(args.phase) and 0.0 <= args.phase < 1.0):
        raise UserError(f"--phase must be in [0, 1), got {args.phase}")
    suffix = args.out.suffix.lower()
    if suffix not in (".png", ".npy"):
        raise UserError(f"--out must end in .png or .npy, got {args.out}")
    _check_out(args.out)
    if args.codec is not None:
        from viewer.codec.registry import get_codec

        get_codec(args.codec)
    meta, arrays = read_encoded(args.codedfile, codec=args.codec)
    image = decode(meta, arrays).expand(args.phase)
    if suffix == ".png":
        from viewer.contact import save_png
        from PIL import Image

        save_png(Image.fromarray(np.rint(image).astype(np.uint8)), args.out)
    else:
        with atomic_path(args.out) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, image.astype(np.float32), allow_pickle=False)
    print(f"expand: wrote {args.out} ({meta['codec']} v{meta['codec_version']}, phase {args.phase:g}, "
          f"sample index {args.phase * meta['N']:.3f})")
    return 0


def _cmd_quality(args) -> int:
    from viewer.quality import run_quality

    if args.samples % 16:
        raise UserError(f"--samples must be a multiple of 16 (for lerp-N/16), got {args.samples}")
    if args.samples < 64:
        raise UserError(f"--samples must be at least 64 (dct-64 is one of the methods), got {args.samples}")
    if args.factor < 2:
        raise UserError(f"--factor must be at least 2 (truth phases between samples), got {args.factor}")
    for path, what in ((args.json, "--json"), (args.report, "--report"), (args.plot, "--plot")):
        _check_out(path, what)
    run_quality(args.scene, args.resolution, args.samples, args.factor, args.json, args.report, args.plot,
                progress=not args.quiet, up=args.up)
    return 0


def _cmd_bench(args) -> int:
    from dataclasses import replace

    from viewer.bench import QUICK, BenchConfig, format_summary, run_bench, save_outputs
    from viewer.cache import cached_bake_path
    from viewer.headless import create_context, parse_size
    from viewer.pipeline import load_view_data

    for path, what in ((args.json, "--json"), (args.csv, "--csv"), (args.report, "--report")):
        _check_out(path, what)
    config = QUICK if args.quick else replace(BenchConfig(), size=parse_size(args.size), seconds=args.seconds)
    if not (0 < config.seconds <= 600):
        raise UserError(f"--seconds must be in (0, 600], got {config.seconds}")
    settings = _settings(args)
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


def _cmd_export_scenes(args) -> int:
    from viewer.scene import export_builtin_scenes

    if args.out_dir.exists() and not args.out_dir.is_dir():
        raise UserError(f"--out-dir {args.out_dir} is not a directory")
    for path in export_builtin_scenes(args.out_dir):
        print(f"export-scenes: wrote {path}")
    return 0


def _cmd_cache(args) -> int:
    from viewer import cache
    from viewer.budget import format_bytes

    folder = cache.cache_dir()
    cap = cache.cache_max_bytes()
    if args.action == "clear":
        count, size = cache.clear()
        print(f"cache: removed {count} {'entry' if count == 1 else 'entries'} ({format_bytes(size)}) from {folder}")
        return 0
    cache.sweep_stale_temps(folder)
    found = cache.entries(folder)
    for e in reversed(found):  # most recently used first
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(e.last_use))
        print(f"{when}  {format_bytes(e.size):>9}  {e.path.name}")
    total = sum(e.size for e in found)
    print(f"cache: {len(found)} {'entry' if len(found) == 1 else 'entries'}, {format_bytes(total)} of the "
          f"{format_bytes(cap)} cap ({cache.CACHE_MAX_ENV}) in {folder}")
    return 0


def _cmd_bench_bake(args) -> int:
    from viewer.bench.bake import run_bake_benchmark

    settings = _settings(args)
    _check_out(args.json, "--json")
    run_bake_benchmark(args.scene, settings, args.json, progress=not args.quiet, up=args.up)
    return 0


def _cmd_bench_scene(args) -> int:
    from viewer.bench.scene import run_scene_benchmark
    from viewer.headless import parse_size

    settings = _settings(args)
    _check_out(args.json, "--json")
    if not (0 < args.seconds <= 600):
        raise UserError(f"--seconds must be in (0, 600], got {args.seconds}")
    run_scene_benchmark(args.scene, args.up, settings, args.json, size=parse_size(args.size), seconds=args.seconds,
                        progress=not args.quiet)
    return 0


COMMANDS = {
    "view": _cmd_view,
    "shot": _cmd_shot,
    "bake": _cmd_bake,
    "encode": _cmd_encode,
    "expand": _cmd_expand,
    "quality": _cmd_quality,
    "bench": _cmd_bench,
    "export-scenes": _cmd_export_scenes,
    "cache": _cmd_cache,
    "bench-bake": _cmd_bench_bake,
    "bench-scene": _cmd_bench_scene,
}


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
