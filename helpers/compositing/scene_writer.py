"""Composites written as a BOP-like scene folder, beyond the paper's method: the images and masks, the labels
streamed to disk (one composite in memory at a time, whatever N), and every drawn parameter in ``composites.json``.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..core import io
from .compositor import Compositor

__all__ = ["write_composite_scene"]


class _JsonStream:
    """A JSON object ``{"0": ..., "1": ...}`` written one entry at a time to a hidden file, renamed on close;
    with ``head``, those entries come first and the streamed ones go in ``"frames"``."""

    def __init__(self, path: Path, head: dict | None = None):
        self.path, self.tmp = path, path.with_name(f".{path.name}.tmp")
        self.f = open(self.tmp, "w", encoding="utf-8")
        self.f.write("{")
        self.sep, self.nested = "\n", head is not None
        for k, v in (head or {}).items():
            self.add(k, v)
        if self.nested:
            self.f.write(self.sep + '"frames": {')
            self.sep = "\n"

    def add(self, key, value) -> None:
        self.f.write(self.sep + json.dumps(str(key)) + ": " + json.dumps(value))
        self.sep = ",\n"

    def close(self, tail: dict | None = None) -> None:
        if self.nested:
            self.f.write("\n}")
            self.sep = ",\n"
        for k, v in (tail or {}).items():
            self.add(k, v)
        self.f.write("\n}\n")
        self.f.close()
        os.replace(self.tmp, self.path)


def write_composite_scene(out, comp: Compositor, n: int, overwrite: bool = False) -> Counter:
    """Write composites 0..n-1 of ``comp`` as a BOP-like scene in ``out`` (``rgb/``, ``mask/``, ``mask_visib/``,
    ``scene_kpts.json``, ``scene_gt_info.json``, ``scene_camera.json`` with the source cam_K and no pose: a
    composite is no pinhole view; ``composites.json``: every drawn parameter). One composite in memory at a time,
    labels streamed. Refuses to replace a scene unless ``overwrite``. Returns ``comp.stats``.
    """
    out, n, stats = Path(out), int(n), comp.stats
    if n < 1:
        raise ValueError(f"n must be >= 1; got {n}")
    if (out / "scene_camera.json").exists() and not overwrite:
        raise FileExistsError(f"{out} already holds a scene; pass overwrite=True (--overwrite) to replace it")
    out.mkdir(parents=True, exist_ok=True)
    head = {"seed": comp.seed, "n": n, "config": asdict(comp.config),
            "sources": sorted({c.source.get("scene", "") for c in comp.cutouts})}
    streams = {}
    try:
        for key, name in (("kpts", "scene_kpts"), ("info", "scene_gt_info"), ("cam", "scene_camera")):
            streams[key] = _JsonStream(out / f"{name}.json")
        streams["rec"] = _JsonStream(out / "composites.json", head=head)
        for i in range(n):
            c = comp(i)
            io.write_image(out / "rgb" / f"{i:06d}.png", c.rgb, overwrite=overwrite)
            for sub, m in (("mask", c.mask), ("mask_visib", c.mask_visib)):
                io.write_image(out / sub / f"{i:06d}_000000.png", m.astype(np.uint8) * 255, overwrite)
            kp = [[float(u), float(v), int(vis)] for u, v, vis in c.keypoints]
            streams["kpts"].add(i, [{"obj_id": c.obj_id, "keypoints": kp}])
            streams["info"].add(i, [c.gt_info()])
            K = comp.cutouts[c.record["cutout"]].K
            streams["cam"].add(i, {"cam_K": (np.eye(3) if K is None else K).reshape(-1).tolist(), "depth_scale": 1.0,
                                   "composite": True})
            streams["rec"].add(i, c.record)
            stats["composites"] += 1
        streams.pop("rec").close(tail={"stats": dict(stats)})
        for s in streams.values():
            s.close()
    except BaseException:
        for s in streams.values():
            s.f.close()
            Path(s.tmp).unlink(missing_ok=True)
        raise
    return stats
