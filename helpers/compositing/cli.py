"""The command line of the compositing stage: ``python -m helpers composite SCENE... --backgrounds ... --n N
--out DIR``."""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np

from ..core import io
from .backgrounds import BackgroundPool, background_source
from .compositor import DRConfig, write_composite_scene
from .cutouts import cutouts_from_scenes
from .dataset import parse_ratio, write_dataset_index

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Cut-outs from the labelled ``scenes``, ``--n`` composites written to ``--out`` and its ``dataset.json``."""
    p = argparse.ArgumentParser(
        prog="python -m helpers composite",
        description="Paste the object cut out of labelled scenes on backgrounds (Section III-C); writes a BOP-like "
        "scene of composites and a dataset index mixing real and composite frames.",
    )
    p.add_argument("scenes", nargs="+", help="labelled BOP scene folders (rgb/, scene_kpts.json, masks)")
    p.add_argument("--backgrounds", required=True,
                   help="a folder of photos (searched recursively), or 'skimage' or 'procedural'")
    p.add_argument("--n", type=int, required=True, help="number of composites")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output scene folder")
    p.add_argument("--ratio", default=None,
                   help="real fraction of OUT/dataset.json (e.g. 0.3 or 1:2 real:DR); default: all frames")
    p.add_argument("--size", type=int, nargs=2, metavar=("W", "H"), default=None,
                   help="output size (default: the first source frame's size)")
    p.add_argument("--mask", choices=("hull", "visib"), default="hull",
                   help="cut-out region: the paper's convex hull (default) or the exact visible silhouette")
    p.add_argument("--mesh", default=None,
                   help="object mesh (PLY/OBJ, mm): where mask_hull/ is absent, the hull of its projected vertices "
                   "(needs scene_gt.json) instead of the hull of mask/")
    p.add_argument("--max-cutouts", type=int, default=400)
    p.add_argument("--no-occluders", action="store_true")
    p.add_argument("--overwrite", action="store_true")
    a = p.parse_args(argv)
    if a.n < 1:
        raise ValueError(f"--n must be >= 1; got {a.n}")
    parse_ratio(a.ratio)
    stats = Counter()
    vertices = None if a.mesh is None else np.asarray(io.read_mesh(a.mesh).vertices)
    cutouts = cutouts_from_scenes(a.scenes, mask=a.mask, max_cutouts=a.max_cutouts, vertices=vertices, stats=stats)
    if a.size is None:
        size = tuple(int(x) for x in cutouts[0].source["frame_size"])
    else:
        size = (int(a.size[0]), int(a.size[1]))
    cfg = DRConfig(size=size, p_occluder=0.0 if a.no_occluders else DRConfig.p_occluder)
    bg = BackgroundPool(background_source(a.backgrounds, size, seed=a.seed, stats=stats))
    write_composite_scene(a.out, cutouts, bg, a.n, seed=a.seed, config=cfg, overwrite=a.overwrite, stats=stats)
    idx = write_dataset_index(Path(a.out) / "dataset.json", a.scenes, [a.out], ratio=a.ratio, seed=a.seed,
                              overwrite=a.overwrite)
    print(f"wrote {a.n} composites ({size[0]}x{size[1]}) from {len(cutouts)} cut-outs to {a.out}")
    print(f"dataset index: {idx}")
    print("counters: " + ", ".join(f"{k}={v}" for k, v in sorted(stats.items())))
    return 0
