"""The notebook's click tool state: which frame and keypoint come next, the clicks so far, undo, save."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..core import io

__all__ = ["ClickSession"]


class ClickSession:
    """State of the notebook's click tool: which frame and keypoint come next, and the clicks so far.

    The notebook wires it to matplotlib events (ipympl) or ipywidgets buttons; it is plain Python, so the
    same code runs headless (CI feeds it a committed click file) and is tested.

    Parameters
    ----------
    frames : frame ids to annotate, in order.
    keypoints : keypoint indices to click in each frame, in order.
    obj_id : the object's id (written to the click file).
    image_size : (width, height); clicks outside the image raise.
    """

    def __init__(self, frames: Sequence[int], keypoints: Sequence[int], obj_id: int = 1,
                 image_size: tuple[int, int] | None = None):
        if not frames or not keypoints:
            raise ValueError("frames and keypoints to annotate must not be empty")
        self.frames = [int(f) for f in frames]
        self.keypoints = [int(k) for k in keypoints]
        self.obj_id = int(obj_id)
        self.image_size = image_size
        self.clicks: dict[int, dict[int, np.ndarray]] = {}
        self._pos = 0  # index into frames x keypoints
        self._history: list[tuple[int, int, np.ndarray | None]] = []

    @property
    def done(self) -> bool:
        return self._pos >= len(self.frames) * len(self.keypoints)

    @property
    def current(self) -> tuple[int, int] | None:
        """(frame id, keypoint index) to click next, or None when done."""
        if self.done:
            return None
        return self.frames[self._pos // len(self.keypoints)], self.keypoints[self._pos % len(self.keypoints)]

    def click(self, u: float, v: float) -> tuple[int, int] | None:
        """Record a click (u, v) px for the current keypoint and move on; returns what was clicked."""
        if self.done:
            raise ValueError("every keypoint of every frame is annotated; save or undo")
        f, k = self.current
        if self.image_size is not None:
            w, h = self.image_size
            if not (-0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5):
                raise ValueError(f"frame {f} keypoint {k}: click ({u:.1f}, {v:.1f}) is outside the {w}x{h} image")
        self._history.append((f, k, self.clicks.get(f, {}).get(k)))
        self.clicks.setdefault(f, {})[k] = np.array([float(u), float(v)])
        self._pos += 1
        return f, k

    def skip(self) -> tuple[int, int] | None:
        """Move on without a click (the keypoint is not visible in this frame)."""
        if self.done:
            return None
        f, k = self.current
        self._history.append((f, k, self.clicks.get(f, {}).get(k)))
        self.clicks.get(f, {}).pop(k, None)
        self._pos += 1
        return f, k

    def undo(self) -> None:
        """Take back the last click or skip."""
        if not self._history:
            return
        f, k, before = self._history.pop()
        if before is None:
            self.clicks.get(f, {}).pop(k, None)
        else:
            self.clicks.setdefault(f, {})[k] = before
        self._pos -= 1

    def to_clicks(self) -> io.Clicks:
        return io.Clicks(obj_id=self.obj_id, frames={f: dict(v) for f, v in self.clicks.items() if v})

    def save(self, path, overwrite: bool = False) -> Path:
        """Write the click file (GUIDE format); an existing file is kept unless ``overwrite``.

        Raises ValueError when nothing is clicked yet (no empty file is written) and FileExistsError when
        ``path`` exists and ``overwrite`` is False.
        """
        clicks = self.to_clicks()
        if not clicks.frames:
            raise ValueError("nothing to save: no keypoint has been clicked yet")
        return io.write_clicks(path, clicks, overwrite=overwrite)
