"""The composites as a BOP-like scene folder, beyond the paper's method: the images and masks, the labels streamed
to disk (one composite in memory at a time, whatever N) and every drawn parameter in ``composites.json``, all
written through :mod:`helpers.core.io`. The real:DR mix of the paper is made when training
(``python -m helpers train --dr-fraction``)."""

from __future__ import annotations

import json
from collections import Counter
from contextlib import ExitStack
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..core import io
from .compositor import Compositor

__all__ = ["write_composite_scene"]

#: The JSON files of a composite scene, each written a composite at a time (an object, one entry a line).
_JSON_FILES = ("scene_kpts", "scene_gt_info", "scene_camera", "composites")


def write_composite_scene(out, comp: Compositor, n: int, overwrite: bool = False) -> Counter:
    """Write composites 0..n-1 of ``comp`` (a Compositor or an EffectsCompositor) as a BOP-like scene in ``out``.

    ``rgb/``, ``mask/``, ``mask_visib/``, ``scene_kpts.json``, ``scene_gt_info.json``, ``scene_camera.json`` with
    the source cam_K and no pose (a composite is no pinhole view), and ``composites.json``: every drawn parameter.
    Refuses to replace a scene unless ``overwrite``, and a cut-out without a camera matrix ``K`` before writing
    anything (ValueError). The JSON files appear only once every composite is written. Returns ``comp.stats``.
    """
    out, n, stats = Path(out), int(n), comp.stats
    if n < 1:
        raise ValueError(f"n must be >= 1; got {n}")
    if (out / "scene_camera.json").exists() and not overwrite:
        raise FileExistsError(f"{out} already holds a scene; pass overwrite=True (--overwrite) to replace it")
    for k, co in enumerate(comp.cutouts):
        if co.K is None:
            raise ValueError(f"cut-out {k} ({co.source or 'no source'}) has no camera matrix K: a composite's "
                             "scene_camera.json gives its source frame's cam_K")
    head = {"seed": comp.seed, "n": n, "config": asdict(comp.config),
            "sources": sorted({c.source.get("scene", "") for c in comp.cutouts})}
    with ExitStack() as stack:  # an error leaves no JSON file half-written
        files = [stack.enter_context(io.atomic_text_stream(out / f"{name}.json", overwrite)) for name in _JSON_FILES]
        for f in files:
            f.write("{")
        rec = files[-1]  # composites.json: the head, then each composite's record in "frames", then the stats
        rec.write("".join(f"\n{json.dumps(k)}: {json.dumps(v)}," for k, v in head.items()) + '\n"frames": {')
        for i in range(n):
            c = comp(i)
            io.write_image(out / "rgb" / f"{i:06d}.png", c.rgb, overwrite=overwrite)
            for sub, m in (("mask", c.mask), ("mask_visib", c.mask_visib)):
                io.write_image(out / sub / f"{i:06d}_000000.png", m.astype(np.uint8) * 255, overwrite)
            kp = [[float(u), float(v), int(vis)] for u, v, vis in c.keypoints]
            K = comp.cutouts[c.record["cutout"]].K
            cam = {"cam_K": K.reshape(-1).tolist(), "depth_scale": 1.0, "composite": True}
            for f, row in zip(files, ([{"obj_id": c.obj_id, "keypoints": kp}], [c.gt_info()], cam, c.record),
                              strict=True):
                f.write(("\n" if i == 0 else ",\n") + json.dumps(str(i)) + ": " + json.dumps(row))
            stats["composites"] += 1
        rec.write('\n},\n"stats": ' + json.dumps(dict(stats)))
        for f in files:
            f.write("\n}\n")
    return stats
