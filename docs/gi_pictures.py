"""Side-by-side pictures of bounce light for the README (issue 11): without | with bounces.

    python docs/gi_pictures.py [--out-dir docs] [--resolution 512] [--samples 32] [--bounces 3]

Writes ``gi-thesis-room.png`` (rows: phases 0.3 and 0.75; columns: --bounces 0 | --bounces B),
``gi-cornell-box.png`` (the Cornell box looked at through its open side, rows: phases 0.1 and
0.25) and ``gi-cornell-light.png`` (the box lit by its own ceiling light too, --bounces B, rows:
phases 0.25 and 0.6; columns: --emission-scale 1, the file's values | --emission-scale 0.2). With the default yaw (30 degrees) the sun enters the box's open side (-y after the +Y-up
file is turned z-up) only in the morning, p in (0, 0.5): about a third of the floor is sunlit for
p = 0.05..0.3, the red wall 8..27 %, the green wall never (tests/pathtrace.py, sun_visible); after
noon the sun is behind the back wall. The box's ceiling light has emissive 1 x strength 100: in
display units that floods the box (irradiance ~1.4 on the floor, white everywhere), so for
``gi-cornell-box.png`` ``--cornell-emission off`` (the default here) bakes a copy of the file with
the emission zeroed, so that the sun and its bounces show; ``gi-cornell-light.png`` shows the light
at the file's strength and at a fifth of it. ``--only NAME`` makes one of the three. Each frame is
one ``dynlight shot --mode lerp`` (the cache holds the bakes).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

CORNELL = Path(__file__).resolve().parent.parent / "assets" / "levels" / "cornell-box" / "CornellBox.glb"


def shot(scene, bounces, phase, size, out, args, camera=None, emission_scale=1.0):
    cmd = [sys.executable, "-m", "viewer", "shot", "--scene", str(scene), "--resolution", str(args.resolution),
           "--samples", str(args.samples), "--bounces", str(bounces), "--mode", "lerp", "--phase", str(phase),
           "--size", size, "--emission-scale", str(emission_scale), "--quiet", "--out", str(out)]
    if camera:
        cmd.append(f"--camera={camera}")
    subprocess.run(cmd, check=True)


def grid(frames, out):
    from PIL import Image

    ims = [[Image.open(f) for f in row] for row in frames]
    w, h = ims[0][0].size
    sheet = Image.new("RGB", (w * len(ims[0]), h * len(ims)))
    for r, row in enumerate(ims):
        for c, im in enumerate(row):
            sheet.paste(im, (c * w, r * h))
    sheet.save(out)


def no_emission_copy(src: Path, dst: Path) -> Path:
    import pygltflib

    g = pygltflib.GLTF2().load(str(src))
    for m in g.materials:
        m.emissiveFactor = [0.0, 0.0, 0.0]
        if m.extensions:
            m.extensions.pop("KHR_materials_emissive_strength", None)
    g.extensionsUsed = [e for e in (g.extensionsUsed or []) if e != "KHR_materials_emissive_strength"]
    g.save(str(dst))
    return dst


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out-dir", default="docs")
    p.add_argument("--resolution", type=int, default=512)
    p.add_argument("--samples", type=int, default=32)
    p.add_argument("--bounces", type=int, default=3)
    p.add_argument("--cornell-emission", choices=("off", "on"), default="off")
    p.add_argument("--only", choices=("thesis-room", "cornell-box", "cornell-light"), default=None)
    args = p.parse_args()
    wanted = [args.only] if args.only else ["thesis-room", "cornell-box", "cornell-light"]
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if "thesis-room" in wanted:
            frames = [[tmp / f"tr-{b}-{ph}.png" for b in (0, args.bounces)] for ph in (0.3, 0.75)]
            for row, ph in zip(frames, (0.3, 0.75)):
                for f, b in zip(row, (0, args.bounces)):
                    shot("thesis-room", b, ph, "640x400", f, args)
            grid(frames, out / "gi-thesis-room.png")
        if "cornell-box" in wanted:
            cornell = CORNELL if args.cornell_emission == "on" else no_emission_copy(CORNELL, tmp / "CornellBox.glb")
            frames = [[tmp / f"cb-{b}-{ph}.png" for b in (0, args.bounces)] for ph in (0.1, 0.25)]
            for row, ph in zip(frames, (0.1, 0.25)):
                for f, b in zip(row, (0, args.bounces)):
                    shot(cornell, b, ph, "480x400", f, args, camera="-90,10,16")
            grid(frames, out / "gi-cornell-box.png")
        if "cornell-light" in wanted:
            frames = [[tmp / f"cl-{s}-{ph}.png" for s in (1.0, 0.2)] for ph in (0.25, 0.6)]
            for row, ph in zip(frames, (0.25, 0.6)):
                for f, s in zip(row, (1.0, 0.2)):
                    shot(CORNELL, args.bounces, ph, "480x400", f, args, camera="-90,10,16", emission_scale=s)
            grid(frames, out / "gi-cornell-light.png")
    print("wrote " + ", ".join(str(out / f"gi-{name}.png") for name in wanted))


if __name__ == "__main__":
    main()
