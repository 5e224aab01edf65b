"""Cut-outs from whole scenes, beyond the paper's cut of one labelled frame: the frames thinned evenly to a cap
(all cut-outs are held in memory), and those that give no usable cut-out skipped and counted."""

from __future__ import annotations

from collections import Counter

import numpy as np

from ..core import io
from ..core.masks import mask_bbox
from .cutouts import CutOut
from .silhouettes import load_silhouette_cutout

__all__ = ["cutouts_from_scenes"]


def cutouts_from_scenes(scenes, mask: str = "hull", max_cutouts: int | None = 400, vertices=None,
                        stats: Counter | None = None) -> list[CutOut]:
    """Cut-outs (:func:`.silhouettes.load_silhouette_cutout`, ``mask`` "hull" or "visib", ``vertices`` (V, 3) m)
    from every labelled frame of ``scenes`` (paths or BopScene), evenly thinned to ``max_cutouts``.

    Skipped and counted in ``stats``: frames without labels (``no_labels``), with a missing, empty or small
    (under 64 px) mask (``missing_mask``, ``empty_mask``, ``small_mask``), and cut-outs touching the frame's
    border (``truncated``: pasted elsewhere, the frame's straight edge would cut the object). Raises ValueError
    when no frame gives a cut-out.
    """
    stats = Counter() if stats is None else stats
    opened = [s if isinstance(s, io.BopScene) else io.BopScene(s) for s in scenes]
    pairs = []
    for sc in opened:
        if sc.kpts is None:
            raise ValueError(f"{sc.root} is not a labelled scene: scene_kpts.json is absent")
        pairs += [(sc, fid) for fid in sc.frame_ids]
    if max_cutouts is not None and len(pairs) > max_cutouts:
        idx = np.unique(np.linspace(0, len(pairs) - 1, int(max_cutouts)).round().astype(int))
        pairs = [pairs[i] for i in idx]
    out = []
    for sc, fid in pairs:
        if not sc.kpts.get(fid):
            stats["no_labels"] += 1
            continue
        try:
            co = load_silhouette_cutout(sc, fid, mask=mask, vertices=vertices)
        except FileNotFoundError:
            stats["missing_mask"] += 1
            continue
        except ValueError as e:
            if "empty" not in str(e):
                raise
            stats["empty_mask"] += 1
            continue
        W, H = co.source["frame_size"]
        x, y, w, h = mask_bbox(co.alpha)
        x, y = x + int(co.origin[0]), y + int(co.origin[1])
        if np.count_nonzero(co.alpha) < 64:
            stats["small_mask"] += 1
        elif x <= 0 or y <= 0 or x + w >= W or y + h >= H:
            stats["truncated"] += 1
        else:
            out.append(co)
    if not out:
        roots = ", ".join(str(s.root) for s in opened)
        raise ValueError(f"no usable cut-out in {roots or 'the given scenes'} (skipped: {dict(stats)})")
    stats["cutouts"] = len(out)
    return out
