"""Declared layouts: named blocks laid end to end in one flat array (Drake's context, compiled).

Why flat arrays at all: numba reference-counts every array argument of every non-inlined call, and
passing two arrays instead of twenty made a dcf event ~5x cheaper (netem/models/dcf_core.py). Why
declared: an offset written by hand is one slot too many away from a silent overwrite (numba does
not bounds-check). Each block is a ``field`` call that returns its offset, so inserting a field
moves the ones after it; ``end`` checks the whole still fits the array it lives in. The offsets are
plain module-level ints computed once at import, which numba freezes into the kernels as
compile-time constants (as fast as literals). A block given a ``view`` name becomes a named numpy
view (`views`) for the Python side.
"""

from __future__ import annotations

import math

import numpy as np


class Layout:
    """Named blocks laid end to end in one flat array; each `field` call returns the next offset."""

    def __init__(self, start: int = 0) -> None:
        self.start = start
        self.size = start
        self._views: list[tuple[str, int, tuple[int, ...]]] = []

    def field(self, *shape: int, view: str = "") -> int:
        """Reserve ``prod(shape)`` elements (one by default); their offset."""
        off = self.size
        self.size += math.prod(shape)
        if view:
            self._views.append((view, off, shape))
        return off

    def end(self, capacity: int, what: str) -> int:
        """The layout's end, checked against the ``capacity`` of the array ``what`` it lays out:
        an import-time error instead of a silent write past the array."""
        if self.size > capacity:
            raise AssertionError(f"{what}: the declared layout needs {self.size} slots, the array has {capacity}")
        return self.size

    def views(self, buf: np.ndarray) -> dict[str, np.ndarray]:
        return {name: buf[off:off + math.prod(shape)].reshape(shape) for name, off, shape in self._views}
