"""A pool of decoded backgrounds, beyond the paper: a few held at once and refreshed from the stream, so N
composites decode about N / ``reuse`` photos and memory stays flat whatever N."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

__all__ = ["BackgroundPool"]


class BackgroundPool:
    """A few decoded backgrounds (``slots``) held at once, one replaced from the stream every ``reuse`` draws.

    The contents at draw ``i`` depend on ``i`` only (draws come in order 0, 1, 2, ...), so a composite is the same
    for a seed whatever N.
    """

    def __init__(self, stream: Iterator[tuple[str, np.ndarray]], slots: int = 8, reuse: int = 4):
        if slots < 1 or reuse < 1:
            raise ValueError(f"slots and reuse must be >= 1; got {slots}, {reuse}")
        self.stream = iter(stream)
        self.slots = [self._next() for _ in range(int(slots))]
        self.reuse = int(reuse)
        self._last = 0

    def _next(self) -> tuple[str, np.ndarray]:
        try:
            return next(self.stream)
        except StopIteration:
            raise ValueError("the background stream ended: give an endless one (the sources here cycle)") from None

    def draw(self, i: int, rng: np.random.Generator) -> tuple[str, np.ndarray]:
        """Background (name, image) for composite ``i``, picked by ``rng`` among the slots."""
        if i < self._last:
            raise ValueError(f"draws must come in order; asked for {i} after {self._last}")
        while self._last < i:
            self._last += 1
            if self._last % self.reuse == 0:
                self.slots[(self._last // self.reuse - 1) % len(self.slots)] = self._next()
        # int(uniform(0, n)) rather than integers(n): every draw of a composite takes one double of its stream
        return self.slots[int(rng.uniform(0, len(self.slots)))]
