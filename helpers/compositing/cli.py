"""The command line of the compositing stage, ``python -m helpers composite SCENE... --backgrounds ... --n N --out
DIR``: cut-outs of the labelled scenes (:mod:`.cutout_selection`), pasted with the effects (:mod:`.effects`) on a
background source (:mod:`.background_sources`), written as a scene (:mod:`.scene_writer`)."""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from ..core import io
from .background_sources import background_source
from .cutout_selection import cutouts_from_scenes
from .effects import EffectsCompositor, EffectsConfig
from .lookalikes import LookalikeCompositor, LookalikeConfig
from .scene_writer import write_composite_scene

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Cut-outs from the labelled ``scenes``, ``--n`` composites written to ``--out``."""
    p = argparse.ArgumentParser(prog="python -m helpers composite", description="Paste the object cut out of "
                                "labelled scenes on backgrounds (Section III-C); writes a BOP-like scene of "
                                "composites.")
    p.add_argument("scenes", nargs="+", help="labelled BOP scene folders (rgb/, scene_kpts.json, masks)")
    p.add_argument("--backgrounds", required=True,
                   help="a folder of photos (searched recursively), or 'skimage' or 'procedural'")
    p.add_argument("--n", type=int, required=True, help="number of composites")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output scene folder")
    p.add_argument("--size", type=int, nargs=2, metavar=("W", "H"), default=None,
                   help="output size (default: the first source frame's size)")
    p.add_argument("--mask", choices=("hull", "visib"), default="hull",
                   help="cut-out region: the paper's convex hull (default) or the exact visible silhouette")
    p.add_argument("--mesh", default=None,
                   help="object mesh (PLY/OBJ, mm): where mask_hull/ is absent, the hull of its projected vertices "
                   "(needs scene_gt.json) instead of the hull of mask/")
    p.add_argument("--max-cutouts", type=int, default=400)
    p.add_argument("--no-occluders", action="store_true")
    p.add_argument("--lookalikes", action="store_true",
                   help="also draw unlabelled pieces of the object's own pixels on the backgrounds (shuffled tiles, "
                   "stretched patches), so a detector must learn its shape, not its colours")
    p.add_argument("--overwrite", action="store_true")
    a = p.parse_args(argv)
    if a.n < 1:
        raise ValueError(f"--n must be >= 1; got {a.n}")
    stats = Counter()
    vertices = None if a.mesh is None else np.asarray(io.read_mesh(a.mesh).vertices)
    cutouts = cutouts_from_scenes(a.scenes, mask=a.mask, max_cutouts=a.max_cutouts, vertices=vertices, stats=stats)
    size = tuple(int(x) for x in (a.size or cutouts[0].source["frame_size"]))
    config, compositor = (LookalikeConfig, LookalikeCompositor) if a.lookalikes else (EffectsConfig, EffectsCompositor)
    cfg = config(size=size, p_occluder=0.0 if a.no_occluders else EffectsConfig.p_occluder)
    comp = compositor(cutouts, background_source(a.backgrounds, size, seed=a.seed, stats=stats), cfg, a.seed,
                             stats)
    write_composite_scene(a.out, comp, a.n, overwrite=a.overwrite)
    print(f"wrote {a.n} composites ({size[0]}x{size[1]}) from {len(cutouts)} cut-outs to {a.out}")
    print("counters: " + ", ".join(f"{k}={v}" for k, v in sorted(stats.items())))
    return 0
