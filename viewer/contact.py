"""Writing images for people to look at: PNGs (atomically) and one PNG per baked sample."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viewer.assets import atomic_path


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
