"""The command line of the compositing stage, ``python -m helpers composite SCENE... --backgrounds ... --n N --out
DIR``, and the scene it writes, beyond the paper's method: :func:`write_composite_scene`, the composites as a
BOP-like scene folder, the images and masks, the labels streamed to disk (one composite in memory at a time,
whatever N), and every drawn parameter in ``composites.json``. The real:DR mix of the paper is made when training
(``python -m helpers train --dr-fraction``)."""

from __future__ import annotations

import argparse
import json
import os
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..core import io
from .background_sources import background_source
from .compositor import Compositor, DRConfig
from .cutout_selection import cutouts_from_scenes

__all__ = ["write_composite_scene", "main"]


def write_composite_scene(out, comp: Compositor, n: int, overwrite: bool = False) -> Counter:
    """Write composites 0..n-1 of ``comp`` as a BOP-like scene in ``out`` (``rgb/``, ``mask/``, ``mask_visib/``,
    ``scene_kpts.json``, ``scene_gt_info.json``, ``scene_camera.json`` with the source cam_K and no pose: a
    composite is no pinhole view; ``composites.json``: every drawn parameter). Refuses to replace a scene unless
    ``overwrite``. Returns ``comp.stats``.
    """
    out, n, stats = Path(out), int(n), comp.stats
    if n < 1:
        raise ValueError(f"n must be >= 1; got {n}")
    if (out / "scene_camera.json").exists() and not overwrite:
        raise FileExistsError(f"{out} already holds a scene; pass overwrite=True (--overwrite) to replace it")
    out.mkdir(parents=True, exist_ok=True)
    names = ("scene_kpts", "scene_gt_info", "scene_camera", "composites")
    head = {"seed": comp.seed, "n": n, "config": asdict(comp.config),
            "sources": sorted({c.source.get("scene", "") for c in comp.cutouts})}
    files = []  # JSON objects written an entry at a time to hidden files, renamed when complete
    try:
        for name in names:
            files.append(open(out / f".{name}.json.tmp", "w", encoding="utf-8"))
            files[-1].write("{")
        rec = files[-1]  # composites.json: the head, then each composite's record in "frames", then the stats
        rec.write("".join(f"\n{json.dumps(k)}: {json.dumps(v)}," for k, v in head.items()) + '\n"frames": {')
        for i in range(n):
            c = comp(i)
            io.write_image(out / "rgb" / f"{i:06d}.png", c.rgb, overwrite=overwrite)
            for sub, m in (("mask", c.mask), ("mask_visib", c.mask_visib)):
                io.write_image(out / sub / f"{i:06d}_000000.png", m.astype(np.uint8) * 255, overwrite)
            kp = [[float(u), float(v), int(vis)] for u, v, vis in c.keypoints]
            K = comp.cutouts[c.record["cutout"]].K
            cam = {"cam_K": (np.eye(3) if K is None else K).reshape(-1).tolist(), "depth_scale": 1.0, "composite": True}
            for f, row in zip(files, ([{"obj_id": c.obj_id, "keypoints": kp}], [c.gt_info()], cam, c.record)):
                f.write(("\n" if i == 0 else ",\n") + json.dumps(str(i)) + ": " + json.dumps(row))
            stats["composites"] += 1
        rec.write('\n},\n"stats": ' + json.dumps(dict(stats)))
        for f, name in zip(files, names):
            f.write("\n}\n")
            f.close()
            os.replace(f.name, out / f"{name}.json")
    except BaseException:
        for f in files:
            f.close()
            Path(f.name).unlink(missing_ok=True)
        raise
    return stats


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
    p.add_argument("--overwrite", action="store_true")
    a = p.parse_args(argv)
    if a.n < 1:
        raise ValueError(f"--n must be >= 1; got {a.n}")
    stats = Counter()
    vertices = None if a.mesh is None else np.asarray(io.read_mesh(a.mesh).vertices)
    cutouts = cutouts_from_scenes(a.scenes, mask=a.mask, max_cutouts=a.max_cutouts, vertices=vertices, stats=stats)
    size = tuple(int(x) for x in (a.size or cutouts[0].source["frame_size"]))
    cfg = DRConfig(size=size, p_occluder=0.0 if a.no_occluders else DRConfig.p_occluder)
    comp = Compositor(cutouts, background_source(a.backgrounds, size, seed=a.seed, stats=stats), cfg, a.seed, stats)
    write_composite_scene(a.out, comp, a.n, overwrite=a.overwrite)
    print(f"wrote {a.n} composites ({size[0]}x{size[1]}) from {len(cutouts)} cut-outs to {a.out}")
    print("counters: " + ", ".join(f"{k}={v}" for k, v in sorted(stats.items())))
    return 0
