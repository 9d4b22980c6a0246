"""``dynlight shot``: one frame, or a strip of frames at several phases, rendered headless (EGL) into a PNG."""

from __future__ import annotations

from pathlib import Path

from viewer.cli import options, types
from viewer.errors import UserError

NAME = "shot"
HELP = "render one frame headless (EGL) into a PNG"


def add_arguments(p) -> None:
    options.add_bake_options(p)
    options.add_view_options(p)
    p.add_argument("--size", type=types.size, default="1280x720", help="WxH pixels (default: 1280x720)")
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--phases", type=types.phases, default=None, metavar="P1,P2,...",
                   help="instead of --phase: a strip of one frame per phase side by side, each labelled with its "
                        f"hour (WxH is the size of one frame; at most {types.MAX_PHASES})")
    p.add_argument("--camera", type=types.camera, default=None,
                   help="orbit camera yaw,pitch,distance[,x,y,z] (degrees, degrees, metres; the orbit's centre in "
                        "metres; default: the scene's own view, or one framed from its bounds)")


def run(args) -> int:
    from viewer import headless
    from viewer.contact import save_png
    from viewer.render.camera import camera_for_scene
    from viewer.render.modes import FrameState
    from viewer.render.renderer import Renderer

    size = args.size
    if args.out.suffix.lower() != ".png":
        raise UserError(f"--out must name a .png file, got {args.out}")
    options.check_out(args.out)
    bake_settings = options.view_settings(args)
    if args.phase is None:
        args.phase = options.DEFAULT_PHASE
    data = options.view_data(args, bake_settings)
    mode = args.mode or options.default_mode(data, "shot")
    camera = camera_for_scene(data.scene)
    if args.camera is not None:
        camera.yaw_deg, camera.pitch_deg, camera.distance = args.camera[:3]
        if len(args.camera) == 6:
            camera.target = tuple(args.camera[3:])
    state = FrameState(phase=args.phase, blur=not args.no_blur, sigmoid=options.sigmoid(args),
                       light_only=args.light_only)
    ctx = headless.create_context()
    renderer = None
    try:
        renderer = Renderer(ctx, data)
        if args.phases:
            save_png(headless.phase_strip(renderer, mode, state, list(args.phases), size, camera), args.out)
            label = renderer.mode(headless.parse_mode(mode)[0]).label(state)
            print(f"shot: wrote {args.out} ({label}, phases {', '.join(f'{p:g}' for p in args.phases)}, "
                  f"{len(args.phases)} x {size[0]}x{size[1]})")
            return 0
        image, times = headless.render_image(renderer, mode, state, size, camera=camera)
        headless.save_image(image, args.out)
        label = renderer.mode(headless.parse_mode(mode)[0]).label(state)
        wall = ", ".join(f"{k} {v:.1f}" for k, v in times.wall_ms.items())
        print(f"shot: wrote {args.out} ({label}, phase {args.phase:g}, {size[0]}x{size[1]}; wall ms: {wall})")
        return 0
    finally:  # whatever happened: the GL objects and the context go back to the driver
        if renderer is not None:
            renderer.release()
        ctx.release()
