"""Background photos streamed from disk, never all in memory (the paper pasted on 2000 COCO images): any folder of
photos, each resized to cover the composite. Sample photos and textures: :mod:`.background_sources`."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

__all__ = ["IMAGE_EXTS", "folder_backgrounds"]

IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")

_MIN_SIDE = 32  # px: smaller files are skipped


def folder_backgrounds(paths, size, seed: int = 0, stats: Counter | None = None) -> Iterator[tuple[str, np.ndarray]]:
    """Stream (name, RGB uint8 image) from a folder (searched recursively) or a list of files, forever.

    Files come in a seeded random order, reshuffled each pass. Each image is resized, aspect kept, to cover
    ``size`` = (W, H) at a random 1-1.5x of the covering scale (the compositor then crops it). Counted in
    ``stats``: ``backgrounds_read``, ``backgrounds_upscaled`` and, each file once, ``backgrounds_unreadable``
    and ``backgrounds_small`` (a side under 32 px), which are skipped. Raises FileNotFoundError for a missing
    folder and ValueError for a folder without images, or when a whole pass finds no readable image.
    """
    stats = Counter() if stats is None else stats
    if isinstance(paths, (str, Path)):
        folder = Path(paths)
        if not folder.is_dir():
            raise FileNotFoundError(f"background folder {folder} does not exist")
        files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_EXTS and p.is_file())
        where = str(folder)
        if not files:
            raise ValueError(f"background folder {folder} holds no images (looked for {', '.join(IMAGE_EXTS)})")
    else:
        files, where = [Path(p) for p in paths], "the background list"
        if not files:
            raise ValueError("the background list is empty")
    W, H = int(size[0]), int(size[1])
    skipped: dict[Path, str] = {}
    n_pass = n_read = 0
    while True:
        good = 0
        for j in np.random.default_rng([int(seed), 101, n_pass]).permutation(len(files)):
            p = files[int(j)]
            if p in skipped:
                continue
            # BGR, swapped to RGB only after resizing: a large photo costs one copy
            img = cv2.imread(str(p), cv2.IMREAD_COLOR) if p.is_file() else None
            why = "unreadable" if img is None else "small" if min(img.shape[:2]) < _MIN_SIDE else None
            if why:
                skipped[p] = why
                stats[f"backgrounds_{why}"] += 1
                continue
            good += 1
            n_read += 1
            stats["backgrounds_read"] += 1
            h, w = img.shape[:2]
            cover = max(W / w, H / h)
            if cover > 1:
                stats["backgrounds_upscaled"] += 1
            s = cover * float(np.random.default_rng([int(seed), 103, n_read]).uniform(1.0, 1.5))
            new = (max(W, int(np.ceil(w * s))), max(H, int(np.ceil(h * s))))
            img = cv2.resize(img, new, interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
            yield p.name, cv2.cvtColor(img, cv2.COLOR_BGR2RGB, dst=img)
        if good == 0:
            n_bad = list(skipped.values()).count("unreadable")
            raise ValueError(f"no readable background image in {where}: {n_bad} unreadable, {len(skipped) - n_bad} "
                             f"smaller than {_MIN_SIDE} px, of {len(files)} files")
        n_pass += 1
