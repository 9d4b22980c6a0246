"""``dynlight [view]``: the main job, the interactive viewer (bakes and encodes on first use); where
no display exists, a headless contact sheet and frame-time table instead."""

from __future__ import annotations

import math
import os
from pathlib import Path

from viewer import constants
from viewer.cli import options, types
from viewer.errors import UserError

NAME = "view"
HELP = "main job (default): the interactive viewer (bakes and encodes on first use)"


def add_arguments(p) -> None:
    options.add_bake_options(p)
    options.add_view_options(p)
    p.add_argument("--window", choices=("glfw", "headless"), default=None,
                   help="glfw (a real window) or headless (EGL, scripted); default: glfw where a display "
                        "exists, else a headless contact sheet and frame-time table")
    p.add_argument("--frames", type=types.positive_int, default=None,
                   help="stop after this many frames (--window headless default: 120; without a display: timed "
                        "frames per mode, default 8)")
    p.add_argument("--log-frames", type=Path,
                   help="CSV with one row per frame: frame, mode, phase, ms per pass, sigmoid curve")
    p.add_argument("--size", type=types.size, default=None,
                   help="window size WxH (default: 1280x720; without a display: of the timed frames, default 960x540)")
    p.add_argument("--speed", type=types.number, default=1.0, help="sun speed, x one cycle per 64 s (default: 1)")
    p.add_argument("--paused", action="store_true", help="start with the sun paused")
    p.add_argument("--no-hud", action="store_true", help="no on-screen HUD")
    p.add_argument("--out", type=Path, default=Path("dynlight-contact-sheet.png"),
                   help="where no display exists: the contact sheet PNG (default: ./dynlight-contact-sheet.png)")


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def run(args) -> int:
    from viewer.headless import parse_mode

    # every argument is checked before anything is printed, loaded or baked
    mode, impl = parse_mode(args.mode) if args.mode else (None, None)
    if not (math.isfinite(args.speed) and 0.0 <= args.speed <= max(constants.SPEED_STEPS)):
        raise UserError(f"--speed must be in [0, {max(constants.SPEED_STEPS):g}], got {args.speed}")
    options.check_out(args.log_frames, "--log-frames")
    options.check_out(args.out)
    window = args.window
    if window == "glfw" and not has_display():
        raise UserError("no display found (DISPLAY is not set): use --window headless, or run under Xvfb")
    bake_settings = options.view_settings(args)
    if window is None and not has_display():
        print("dynlight: no display found; rendering headless instead (contact sheet and frame-time table)")
        return headless_main_job(args, bake_settings, args.size)
    window = window or "glfw"
    size = args.size or constants.WINDOW_SIZE
    from viewer.app import ViewOptions, run as run_window

    if args.phase is None:
        args.phase = options.DEFAULT_PHASE
    data = options.view_data(args, bake_settings)
    mode = mode or options.default_mode(data, "view")
    view = ViewOptions(data=data, mode=mode, phase=args.phase, implementation=impl or "fast",
                       blur=not args.no_blur, sigmoid=options.sigmoid(args), light_only=args.light_only,
                       paused=args.paused, speed=args.speed,
                       frames=args.frames or (120 if window == "headless" else 0),
                       log_frames=args.log_frames, hud=not args.no_hud)
    window_args = ["--window", window, "--size", f"{size[0]}x{size[1]}"]
    if window == "headless":
        window_args += ["--backend", "egl"]
    run_window(view, window_args)
    if args.log_frames:
        print(f"view: wrote {args.log_frames}")
    return 0


def headless_main_job(args, bake_settings, size=None) -> int:
    """The main job where no display exists: a contact sheet (--out) and a frame-time table, with
    every flag of the window applied: --mode (that mode's row alone; default every mode), --phase
    (that column alone; default four phases; the timed frames start there), --frames (timed frames
    per mode), --log-frames (one row per timed frame), --size (of the timed frames), --speed and
    --paused (the sun during them), --no-blur, --sigmoid/--no-sigmoid, --light-only (every frame);
    no HUD is drawn (as with --no-hud). Needs no window system (glfw is not imported)."""
    from viewer.contact import save_png
    from viewer.framelog import FrameLog
    from viewer.headless import CONTACT_PHASES, contact_sheet, create_context, format_frame_table, frame_table
    from viewer.render.modes import FrameState
    from viewer.render.renderer import Renderer

    phase_given = args.phase is not None
    if args.phase is None:
        args.phase = options.DEFAULT_PHASE
    data = options.view_data(args, bake_settings)
    modes = [args.mode] if args.mode else None
    phases = [args.phase] if phase_given else CONTACT_PHASES
    state = FrameState(phase=args.phase, blur=not args.no_blur, sigmoid=options.sigmoid(args),
                       light_only=args.light_only)
    ctx = create_context()
    renderer = Renderer(ctx, data)
    log = None
    try:
        sheet = contact_sheet(renderer, modes=modes, phases=phases, progress=not args.quiet, state=state)
        size = size or (960, 540)
        on_frame = None
        if args.log_frames:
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
