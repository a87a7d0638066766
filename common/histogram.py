"""Bounded-memory percentiles for long runs: a log-spaced histogram with 1 % resolution.

A 10-minute run at 5 kHz each way makes millions of timing samples; keeping them in lists grows
memory without bound. Counts in fixed log bins (100 ns .. 1000 s, 1 % wide) cost a constant 20 KB
and give any percentile to within 1 %. Values below the first bin (zero, or slightly negative
from clock rounding) count in bin 0; the exact minimum and maximum are kept aside.
"""

from __future__ import annotations

import math

import numpy as np

_LO = 1e-7
_HI = 1e3
_STEP = math.log(1.01)
_NBINS = int(math.ceil(math.log(_HI / _LO) / _STEP)) + 1


def sample_percentiles(values, scale: float = 1.0) -> dict[str, float | None]:
    """p50, p90, p99, max, mean and n of samples kept whole (numpy's linear rule), times ``scale``
    (1e3: ms, 1e6: us). The one rule for raw samples; `LogHistogram` gives the same to its 1 %
    bins for runs too long to keep them."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {"p50": None, "p90": None, "p99": None, "max": None, "mean": None, "n": 0}
    p50, p90, p99 = np.percentile(a, [50, 90, 99]) * scale
    return {"p50": float(p50), "p90": float(p90), "p99": float(p99), "max": float(a.max() * scale),
            "mean": float(a.mean() * scale), "n": int(a.size)}


class LogHistogram:
    def __init__(self) -> None:
        self.counts = np.zeros(_NBINS, dtype=np.int64)
        self.n = 0
        self.min = math.inf
        self.max = -math.inf

    def add_many(self, xs: list[float] | np.ndarray) -> None:
        # Plain ufuncs with ``out=`` (no np.clip / np.floor, no list -> array): a fold of a flush's
        # 1 000 samples runs on a real-time thread (~35 us, from ~110 us).
        a = np.asarray(xs, dtype=float)
        if a.size == 0:
            return
        self.n += int(a.size)
        self.min = min(self.min, float(a.min()))
        self.max = max(self.max, float(a.max()))
        x = np.maximum(a, _LO)
        np.divide(x, _LO, out=x)
        np.log(x, out=x)
        np.divide(x, _STEP, out=x)
        idx = x.astype(np.int64)  # truncation is floor here: x >= 0 (NaN -> the most negative int)
        np.minimum(idx, _NBINS - 1, out=idx)  # two ufuncs: np.clip costs twice as much
        np.maximum(idx, 0, out=idx)
        self.counts += np.bincount(idx, minlength=_NBINS)

    def percentile(self, q: float) -> float | None:
        if self.n == 0:
            return None
        if q <= 0:
            return self.min
        if q >= 100:
            return self.max
        rank = q / 100.0 * (self.n - 1)
        i = int(np.searchsorted(np.cumsum(self.counts), rank, side="right"))
        x = _LO * math.exp((i + 0.5) * _STEP)  # the bin's geometric centre
        return min(max(x, self.min), self.max)

    def summary_us(self) -> dict[str, float | None]:
        if self.n == 0:
            return {"p50": None, "p90": None, "p99": None, "max": None, "n": 0}
        p = {f"p{q}": self.percentile(q) * 1e6 for q in (50, 90, 99)}  # type: ignore[operator]
        return {**p, "max": self.max * 1e6, "n": self.n}


# Samples a flush lets wait before it folds them (~8 kB): a fold is one housekeeping step on a
# real-time thread, ~50-75 us at this size (common.rt.loop.HotLoop.every).
FOLD_AT = 1024


class Samples:
    """Samples appended in the hot path (a plain list append, or a whole array with ``extend``)
    and folded into a `LogHistogram` whenever the owner flushes, so memory stays bounded however
    long the run."""

    def __init__(self) -> None:
        self.buf: list[float] = []
        self._arrays: list[np.ndarray] = []
        self._in_arrays = 0  # samples in them
        self._max = -math.inf  # of the samples extended (not yet folded ones included): live()
        self.hist = LogHistogram()
        self.append = self.buf.append

    def extend(self, a: np.ndarray) -> None:
        """Many samples at once, kept as the array they came in (no Python float per sample)."""
        if len(a):
            self._arrays.append(a)
            self._in_arrays += len(a)
            self._max = max(self._max, float(a.max()))

    def live(self) -> tuple[float | None, float | None]:
        """(p99, max) for a status line, without folding more than a flush would: p99 as of the
        last fold (a few thousand samples ago at most), the max of every sample so far."""
        self.fold(FOLD_AT)
        if self.buf:
            self._max = max(self._max, max(self.buf))
        worst = max(self._max, self.hist.max)  # -inf: no sample yet
        return self.hist.percentile(99), (None if worst == -math.inf else worst)

    def pending(self) -> int:
        return len(self.buf) + self._in_arrays

    def fold(self, at_least: int = 0) -> None:
        """Into the histogram, if ``at_least`` samples wait (a flush folds a few thousand at a time:
        each fold costs ~20 us of a real-time thread whatever its size)."""
        if at_least and self.pending() < at_least:
            return
        if self.buf:
            self._arrays.append(np.asarray(self.buf, dtype=float))
            self.buf.clear()
        if self._arrays:
            a = self._arrays
            self.hist.add_many(a[0] if len(a) == 1 else np.concatenate(a))
            a.clear()
            self._in_arrays = 0

    def summary_us(self) -> dict[str, float | None]:
        self.fold()
        return self.hist.summary_us()
