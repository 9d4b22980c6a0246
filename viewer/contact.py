"""Contact sheets: a few lightmaps side by side with labels, for people to look at."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viewer.assets import atomic_path
from viewer.sun import hour


def lightmap_contact_sheet(samples: np.ndarray, phases: np.ndarray, count: int = 8, columns: int = 4,
                           tile: int = 256):
    """A PIL image of ``count`` samples evenly spread over the cycle, labelled with phase and hour.

    samples (N, H, W, 3) uint8 (atlas row 0 at the top of each tile).
    """
    from PIL import Image, ImageDraw

    n = len(samples)
    picks = np.unique(np.linspace(0, n - 1, min(count, n)).round().astype(int))
    rows = -(-len(picks) // columns)
    label_h = 18
    sheet = Image.new("RGB", (columns * tile, rows * (tile + label_h)), (24, 24, 24))
    draw = ImageDraw.Draw(sheet)
    for k, i in enumerate(picks):
        image = Image.fromarray(samples[i]).resize((tile, tile), Image.Resampling.BILINEAR)
        x, y = (k % columns) * tile, (k // columns) * (tile + label_h)
        sheet.paste(image, (x, y + label_h))
        h = float(hour(phases[i]))
        draw.text((x + 4, y + 3), f"sample {i}  phase {phases[i]:.3f}  {int(h):02d}:{int(h % 1 * 60):02d}",
                  fill=(230, 230, 230))
    return sheet


def save_png(image, target: Path) -> None:
    """Save a PIL image as PNG, atomically."""
    with atomic_path(Path(target)) as tmp:
        image.save(tmp, format="PNG")


def export_samples(samples: np.ndarray, out_dir: Path, progress: bool = True) -> list[Path]:
    """Write each sample as ``sample_NNN.png`` in ``out_dir``."""
    from PIL import Image

    from viewer.progress import progress_bar

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    with progress_bar(len(samples), "export", progress, unit="image") as bar:
        for i in range(len(samples)):
            target = out_dir / f"sample_{i:03d}.png"
            save_png(Image.fromarray(samples[i]), target)
            paths.append(target)
            bar.update(1)
    return paths
