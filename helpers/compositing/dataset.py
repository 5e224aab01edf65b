"""The real:DR mix (Section III-C): the paper trains on real frames and domain-randomized ones "in different
proportions". ``dataset.json`` lists (scene, frame, kind) items with a chosen real fraction; the training stage
reads it and opens each scene with ``helpers.core.io.BopScene``, the same way for both kinds.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..core import io

__all__ = ["parse_ratio", "mix_dataset", "write_dataset_index", "read_dataset_index"]


def parse_ratio(ratio) -> float | None:
    """The real fraction of a mix from ``0.25``, ``"0.25"`` or ``"1:3"`` (real:DR); None stays None."""
    if ratio is None:
        return None
    if isinstance(ratio, str) and ":" in ratio:
        a, b = (float(x) for x in ratio.split(":", 1))
        if a < 0 or b < 0 or a + b == 0:
            raise ValueError(f"ratio {ratio!r} must be real:DR with non-negative parts, not both 0")
        return a / (a + b)
    f = float(ratio)
    if not 0 <= f <= 1:
        raise ValueError(f"ratio must be the real fraction in [0, 1] or 'real:DR'; got {ratio!r}")
    return f


def _labelled_frames(scene) -> list[int]:
    p = Path(scene) / "scene_kpts.json"
    return sorted(io.read_scene_kpts(p))


def mix_dataset(real_scenes: Sequence, dr_scenes: Sequence, ratio=None, n_total: int | None = None, seed: int = 0):
    """Pick (scene, frame, kind) items mixing real and DR frames with real fraction ``ratio``.

    ``ratio`` None takes every labelled frame of both. Otherwise the largest dataset with that fraction the
    available frames allow (or ``n_total`` items; ValueError if there are not enough), sampled without
    replacement and shuffled with ``seed``. Returns a list of dicts {"scene": str, "frame": int, "kind"}.
    """
    f = parse_ratio(ratio)
    real = [(str(s), fid, "real") for s in real_scenes for fid in _labelled_frames(s)]
    dr = [(str(s), fid, "dr") for s in dr_scenes for fid in _labelled_frames(s)]
    rng = np.random.default_rng([int(seed), 113])
    if f is None:
        items = real + dr
    else:
        R, D = len(real), len(dr)
        cap = min(R / f if f > 0 else np.inf, D / (1 - f) if f < 1 else np.inf)
        total = int(np.floor(cap + 1e-9)) if n_total is None else int(n_total)
        n_real = int(round(f * total))
        n_dr = total - n_real
        if n_real > R or n_dr > D:
            raise ValueError(f"ratio {ratio!r} with {total} items needs {n_real} real and {n_dr} DR frames; "
                             f"there are {R} real and {D} DR")
        items = [real[j] for j in np.sort(rng.choice(R, n_real, replace=False))]
        items += [dr[j] for j in np.sort(rng.choice(D, n_dr, replace=False))]
    order = rng.permutation(len(items))
    return [{"scene": items[j][0], "frame": int(items[j][1]), "kind": items[j][2]} for j in order]


def write_dataset_index(path, real_scenes, dr_scenes, ratio=None, n_total=None, seed: int = 0,
                        overwrite: bool = False) -> Path:
    """Write ``dataset.json``: the mixed list of (scene, frame) with scene paths relative to the file."""
    path = Path(path)
    items = mix_dataset(real_scenes, dr_scenes, ratio, n_total, seed)
    base = path.parent.resolve()
    for it in items:
        it["scene"] = os.path.relpath(Path(it["scene"]).resolve(), base)
    n_real = sum(it["kind"] == "real" for it in items)
    data = {"ratio_real": parse_ratio(ratio), "n_real": n_real, "n_dr": len(items) - n_real, "seed": int(seed),
            "items": items}
    return io.write_json(path, data, overwrite=overwrite, indent=None)


def read_dataset_index(path) -> list[tuple[Path, int, str]]:
    """Read ``dataset.json``: a list of (scene folder, frame id, "real" | "dr"), scene paths resolved."""
    path = Path(path)
    data = io.read_json(path)
    if not isinstance(data, dict) or "items" not in data:
        raise ValueError(f"{path}: not a dataset index (no 'items')")
    out = []
    for j, it in enumerate(data["items"]):
        try:
            out.append(((path.parent / it["scene"]).resolve(), int(it["frame"]), str(it["kind"])))
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: item {j} must have scene, frame and kind") from e
    return out
