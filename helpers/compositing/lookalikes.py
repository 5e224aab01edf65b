"""Beyond the paper: distractors in the object's own colours (look-alikes), so that a detector learns the object's
shape rather than its palette.

A detector trained on composites of one object over photos learns the cheapest cue that tells the two apart, and
that is often the object's colours: it then fires on anything in them (a yellow and black poster, a table in the
object's palette). :class:`LookalikeCompositor` is the :class:`.effects.EffectsCompositor` that first draws, on
each composite's background, a few unlabelled pieces made of the object's own pixels:

* "jigsaw" (:func:`jigsaw`): a cut-out of the object cut into a grid of square tiles, shuffled, each turned by a
  multiple of 90 deg: the object's colours and local texture without its outline;
* "palette" (:func:`palette_patch`): a random polygon filled with a stretched window of the object's pixels.

Each piece gets the object's own colour jitter, so colour alone never tells them from the object. They are drawn
from a stream of their own, so the object's paste, effects and labels are exactly those of the effects compositor
for the same seed and index; the object is pasted over them.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ..core.masks import mask_bbox
from .compositor import apply_color, color_matrix, paste_affine
from .cutouts import CutOut
from .effects import EffectsCompositor, EffectsConfig

__all__ = ["LookalikeConfig", "LookalikeCompositor", "jigsaw", "palette_patch", "paste_piece", "draw_lookalikes"]

#: the look-alikes' own random stream: np.random.default_rng([seed, i, LOOKALIKE_STREAM]) for composite i
LOOKALIKE_STREAM = 0x100C


@dataclass(frozen=True)
class LookalikeConfig(EffectsConfig):
    """The effects' :class:`.effects.EffectsConfig` plus the look-alikes (probabilities in [0, 1]).

    ``p_lookalike``: how often a composite has any; then 1 to ``max_lookalikes`` of them. ``lookalike_size``: the
    longer side of each as a fraction of an object paste's (drawn as the object's size is). ``p_jigsaw``: how often
    one is a jigsaw (else a palette patch); ``jigsaw_tiles``: the range of its tiles per side.
    """

    p_lookalike: float = 0.7
    max_lookalikes: int = 3
    lookalike_size: tuple[float, float] = (0.5, 1.2)
    p_jigsaw: float = 0.5
    jigsaw_tiles: tuple[int, int] = (3, 5)

    def __post_init__(self):
        super().__post_init__()
        for name in ("p_lookalike", "p_jigsaw"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1]; got {getattr(self, name)}")
        if int(self.max_lookalikes) < 1:
            raise ValueError(f"max_lookalikes must be >= 1; got {self.max_lookalikes}")
        lo, hi = self.lookalike_size
        if not 0 < lo <= hi:
            raise ValueError(f"lookalike_size must be 0 < lo <= hi; got {self.lookalike_size}")
        lo, hi = self.jigsaw_tiles
        if not 2 <= int(lo) <= int(hi):
            raise ValueError(f"jigsaw_tiles must be 2 <= lo <= hi; got {self.jigsaw_tiles}")


def _object_box(cutout: CutOut) -> tuple[np.ndarray, np.ndarray]:
    """The cut-out's rgb (h, w, 3) and alpha (h, w) inside the box of its alpha."""
    x, y, w, h = mask_bbox(cutout.alpha)
    return cutout.rgb[y:y + h, x:x + w], cutout.alpha[y:y + h, x:x + w]


def jigsaw(rgb: np.ndarray, alpha: np.ndarray, tiles: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The object's box, rgb (h, w, 3) uint8 and alpha (h, w) uint8, cut into ``tiles`` x ``tiles`` square tiles
    (the box resized to a square of ``tiles`` x its tile side first), shuffled, each turned by 0, 90, 180 or 270
    deg. Returns (rgb, alpha) of the square (S, S), S = tiles x tile side: the same pixels in another shape."""
    side = max(4, int(round(max(rgb.shape[:2]) / tiles)))
    S = side * tiles
    rgba = cv2.resize(np.dstack([rgb, alpha]), (S, S), interpolation=cv2.INTER_LINEAR)
    pieces = [rgba[r * side:(r + 1) * side, c * side:(c + 1) * side] for r in range(tiles) for c in range(tiles)]
    order, turns = rng.permutation(len(pieces)), rng.integers(0, 4, len(pieces))
    out = np.empty_like(rgba)
    for slot, (j, turn) in enumerate(zip(order, turns)):
        r, c = divmod(slot, tiles)
        out[r * side:(r + 1) * side, c * side:(c + 1) * side] = np.rot90(pieces[j], int(turn))
    return np.ascontiguousarray(out[..., :3]), np.ascontiguousarray(out[..., 3])


def palette_patch(rgb: np.ndarray, alpha: np.ndarray, size: int, rng: np.random.Generator
                  ) -> tuple[np.ndarray, np.ndarray]:
    """A random polygon, ``size`` px across, filled with a window of the object's pixels stretched to it: rgb
    (size, size, 3) uint8 and alpha (size, size) uint8 (the polygon where the window shows the object)."""
    h, w = alpha.shape
    ww, wh = max(2, int(w * rng.uniform(0.3, 0.7))), max(2, int(h * rng.uniform(0.3, 0.7)))
    x0, y0 = int(rng.uniform(0, w - ww + 1)), int(rng.uniform(0, h - wh + 1))
    window = np.dstack([rgb, alpha])[y0:y0 + wh, x0:x0 + ww]
    patch = cv2.resize(window, (size, size), interpolation=cv2.INTER_LINEAR)
    n = 3 + int(rng.uniform(0, 6))
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    rad = (size / 2) * rng.uniform(0.5, 1.0, n)
    pts = np.round(np.c_[size / 2 + rad * np.cos(ang), size / 2 + rad * np.sin(ang)]).astype(np.int32)
    polygon = np.zeros((size, size), np.uint8)
    cv2.fillPoly(polygon, [pts], 255)
    return np.ascontiguousarray(patch[..., :3]), np.where(patch[..., 3] > 127, polygon, 0).astype(np.uint8)


def paste_piece(canvas: np.ndarray, rgb: np.ndarray, alpha: np.ndarray, longer_side: float, angle_deg: float,
                center) -> None:
    """Paste a piece, rgb (h, w, 3) uint8 through alpha (h, w) uint8 0/255, on ``canvas`` (H, W, 3) uint8 in place:
    scaled so that its longer side is ``longer_side`` px, turned by ``angle_deg``, its centre at ``center`` (u, v)."""
    h, w = alpha.shape
    A = paste_affine(angle_deg, longer_side / max(h, w), ((w - 1) / 2, (h - 1) / 2), center)
    H, W = canvas.shape[:2]
    warped = cv2.warpAffine(np.dstack([rgb, alpha]), A, (W, H), flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
    cv2.copyTo(np.ascontiguousarray(warped[..., :3]), (warped[..., 3] > 127).astype(np.uint8), canvas)


def draw_lookalikes(comp, canvas: np.ndarray, rng: np.random.Generator) -> list[dict]:
    """Draw the look-alikes of a :class:`LookalikeCompositor` ``comp`` on ``canvas`` (H, W, 3) uint8 in place; a
    record per piece."""
    cfg = comp.config
    if rng.random() >= cfg.p_lookalike:
        return []
    H, W = canvas.shape[:2]
    records = []
    for _ in range(1 + int(rng.uniform(0, cfg.max_lookalikes))):
        k = int(rng.uniform(0, len(comp.cutouts)))
        rgb, alpha = _object_box(comp.cutouts[k])
        if cfg.scale_mode == "canvas":
            object_side = rng.uniform(*cfg.size_range) * min(W, H)
        else:
            object_side = rng.uniform(*cfg.scale_range) * comp.cutouts[k].size
        side = object_side * rng.uniform(*cfg.lookalike_size)
        if rng.random() < cfg.p_jigsaw:
            tiles = int(rng.integers(cfg.jigsaw_tiles[0], cfg.jigsaw_tiles[1] + 1))
            rgb, alpha = jigsaw(rgb, alpha, tiles, rng)
            rec = {"kind": "jigsaw", "tiles": tiles}
        else:
            rgb, alpha = palette_patch(rgb, alpha, max(8, int(round(side))), rng)
            rec = {"kind": "palette"}
        rgb = apply_color(rgb, color_matrix(**cfg.obj_jitter.sample(rng)))
        center = (rng.uniform(0, W - 1), rng.uniform(0, H - 1))
        paste_piece(canvas, rgb, alpha, side, rng.uniform(-180.0, 180.0), center)
        records.append({**rec, "cutout": k, "side_px": round(float(side), 1),
                        "center": [round(float(c), 1) for c in center]})
    return records


class LookalikeCompositor(EffectsCompositor):
    """The :class:`.effects.EffectsCompositor` whose backgrounds first get look-alikes (:func:`draw_lookalikes`)
    from their own stream ``np.random.default_rng([seed, i, LOOKALIKE_STREAM])``: composite ``i`` has the effects
    compositor's object paste, effects and labels, over a background with pieces of the object's pixels."""

    def __init__(self, cutouts: Sequence[CutOut], backgrounds, config: LookalikeConfig = LookalikeConfig(),
                 seed: int = 0, stats: Counter | None = None):
        if not isinstance(config, LookalikeConfig):
            raise ValueError(f"config must be a LookalikeConfig (the look-alikes' parameters); got "
                             f"{type(config).__name__}")
        super().__init__(cutouts, backgrounds, config, seed, stats)
        self._index = 0

    def background(self, name: str, bg: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
        canvas, rec = super().background(name, bg, rng)
        own = np.random.default_rng([self.seed, self._index, LOOKALIKE_STREAM])
        rec["lookalikes"] = draw_lookalikes(self, canvas, own)
        self.stats["lookalikes"] += len(rec["lookalikes"])
        return canvas, rec

    def __call__(self, i: int):
        self._index = int(i)  # background() draws composite i's look-alikes
        return super().__call__(i)
