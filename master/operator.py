"""What moves the master: the operator's intended position, in the slave frame (m).

Sources, chosen by name (``operator.source``):
- ``script``: the task of Fig. 7 -- back and forth in free space and into the spring, each cycle's
  duration drawn from U[cycle_min_s, cycle_max_s] with the seeded generator;
- ``replay``: a recorded trajectory (CSV with ``t_s`` and ``xm_m`` columns), linearly interpolated,
  with rate, start offset and loop (master/recording.py, docs/replay.md);
- ``device``: a real haptic device over the UDP bridge (master/device_source.py, docs/bridge.md);
  only the real-time master has one.
Script and replay are pure functions of time (plus the generator given at construction). Whether
the master device follows the intention rigidly or through the hand's impedance is the master's
business (``master.hand``), not the source's.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from common.bridge.device import DeviceSourceParams
from common.errors import ConfigError, InputFileError
from common.records import csv_rows
from common.schema import spec

if TYPE_CHECKING:
    from master.device import MasterParams


@dataclass(frozen=True)
class ScriptParams:
    home_m: float = field(default=0.30, metadata=spec(ge=0, doc="where each cycle starts and ends"))
    free_peak_m: float = field(default=0.34, metadata=spec(ge=0, doc="turning point of a free-space cycle"))
    contact_force_N: float = field(default=2100.0, metadata=spec(ge=0, doc="spring force a contact cycle aims for"))
    cycle_min_s: float = field(default=1.0, metadata=spec(gt=0))
    cycle_max_s: float = field(default=4.0, metadata=spec(gt=0))
    pattern: tuple[str, ...] = ("free", "contact")
    start_hold_s: float = field(default=0.5, metadata=spec(ge=0, doc="hold at home before the first cycle"))

    def check(self, path: str) -> None:
        if self.cycle_max_s < self.cycle_min_s:
            raise ConfigError(f"{path}.cycle_max_s", self.cycle_max_s, f"must be >= cycle_min_s={self.cycle_min_s}")
        for i, kind in enumerate(self.pattern):
            if kind not in ("free", "contact"):
                raise ConfigError(f"{path}.pattern[{i}]", kind, "expected free or contact")
        if not self.pattern:
            raise ConfigError(f"{path}.pattern", [], "needs at least one cycle kind")


@dataclass(frozen=True)
class ReplayParams:
    file: str | None = field(default=None, metadata=spec(doc="CSV with t_s and xm_m columns, or a run directory"))
    loop: bool = False
    mode: str = field(default="stimulus", metadata=spec(doc="stimulus (hand rigid) | operator (hand impedance)"))
    rate: float = field(default=1.0, metadata=spec(gt=0, le=100, doc="recorded seconds played per run second"))
    start_s: float = field(default=0.0, metadata=spec(ge=0, doc="where in the recording the run starts"))
    column: str = field(default="xm_m", metadata=spec(doc="the recorded position column (xm_m or xint_m)"))

    def check(self, path: str) -> None:
        if self.mode not in ("stimulus", "operator"):
            raise ConfigError(f"{path}.mode", self.mode, "expected stimulus or operator")


@dataclass(frozen=True)
class OperatorParams:
    source: str = field(default="script", metadata=spec(doc="script | replay | device"))
    script: ScriptParams = field(default_factory=ScriptParams)
    replay: ReplayParams = field(default_factory=ReplayParams)
    device: DeviceSourceParams = field(default_factory=DeviceSourceParams)

    def check(self, path: str) -> None:
        if self.source not in SOURCES:
            raise ConfigError(f"{path}.source", self.source, f"expected one of {', '.join(SOURCES)}")
        if self.source == "replay" and not self.replay.file:
            raise ConfigError(f"{path}.replay.file", None, "source 'replay' needs a trajectory file")


class OperatorSource(Protocol):
    def intention(self, t_s: float) -> tuple[float, float]:
        """Intended (position m, velocity m/s) in the slave frame at time t_s."""
        ...


def intentions(source: OperatorSource, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``source.intention`` at each of the ascending instants ``t_s``, in order: in one call where
    the source has one (the script: ``ScriptedTask.intentions``), else one instant at a time."""
    many = getattr(source, "intentions", None)
    if many is not None:
        return many(t_s)
    asked = np.array([source.intention(t) for t in np.asarray(t_s, dtype=np.float64).tolist()]).reshape(-1, 2)
    return np.ascontiguousarray(asked[:, 0]), np.ascontiguousarray(asked[:, 1])


class ScriptedTask:
    """Fig. 7: raised-cosine strokes home -> turning point -> home, cycle after cycle.

    A contact cycle's turning point is ``contact_m + contact_force_N / ks``: the position at which
    the spring would push back with the target force if the slave tracked perfectly.
    """

    def __init__(self, p: ScriptParams, contact_m: float, ks_N_per_m: float, rng: np.random.Generator) -> None:
        self.p = p
        self._rng = rng
        depth = p.contact_force_N / ks_N_per_m if ks_N_per_m > 0 else 0.0
        self._peaks = {"free": p.free_peak_m, "contact": contact_m + depth}
        self._starts = [p.start_hold_s]  # start time of cycle i
        self._durations: list[float] = []
        self._kinds: list[str] = []
        self._cycle = (0.0, 0.0, 1.0, 0.0)  # (start, end, omega, amplitude) of the last query's cycle

    def _extend_to(self, t_s: float) -> None:
        while self._starts[-1] <= t_s:
            i = len(self._durations)
            self._durations.append(float(self._rng.uniform(self.p.cycle_min_s, self.p.cycle_max_s)))
            self._kinds.append(self.p.pattern[i % len(self.p.pattern)])
            self._starts.append(self._starts[-1] + self._durations[-1])

    def intention(self, t_s: float) -> tuple[float, float]:
        if t_s < self.p.start_hold_s:
            return self.p.home_m, 0.0
        start, end, w, amp = self._cycle
        if not start <= t_s < end:
            self._extend_to(t_s)
            i = bisect.bisect_right(self._starts, t_s) - 1
            start, T = self._starts[i], self._durations[i]
            w = 2.0 * math.pi / T
            amp = self._peaks[self._kinds[i]] - self.p.home_m
            self._cycle = (start, start + T, w, amp)
        ph = w * (t_s - start)
        return self.p.home_m + 0.5 * amp * (1.0 - math.cos(ph)), 0.5 * amp * w * math.sin(ph)

    def intentions(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``intention`` at each of the ascending instants ``t_s``, in one compiled call
        (master/strokes.py): the same floats, the same draws of the cycles."""
        from master.strokes import raised_cosine

        t = np.ascontiguousarray(t_s, dtype=np.float64)
        x, v = np.empty(len(t)), np.empty(len(t))
        if not len(t):
            return x, v
        self._extend_to(float(t[-1]))
        n = len(self._durations)
        starts = np.array(self._starts[:n])
        # as ``intention`` computes them: end = start + T, w = 2 pi / T, the turning point less home
        ends = np.array([s + d for s, d in zip(self._starts, self._durations, strict=False)])
        omegas = np.array([2.0 * math.pi / d for d in self._durations])
        amps = np.array([self._peaks[k] - self.p.home_m for k in self._kinds])
        raised_cosine(t, starts, ends, omegas, amps, self.p.home_m, self.p.start_hold_s, x, v)
        return x, v

    def cycles(self, until_s: float) -> list[tuple[float, float, str]]:
        """(start, duration, kind) of every cycle that starts before ``until_s`` (for reports)."""
        self._extend_to(until_s)
        return [(s, d, k) for s, d, k in zip(self._starts, self._durations, self._kinds, strict=False) if s < until_s]


class ReplayedTrajectory:
    """A recorded x_m(t), linearly interpolated; held at the ends (or looped)."""

    def __init__(self, t_s: np.ndarray, xm_m: np.ndarray, loop: bool = False) -> None:
        self.t = np.asarray(t_s, dtype=float)
        self.x = np.asarray(xm_m, dtype=float)
        self.loop = loop
        self._tl = self.t.tolist()

    @classmethod
    def from_csv(cls, path: str | Path, loop: bool = False) -> ReplayedTrajectory:
        t, x = read_trajectory_csv(path)
        return cls(t, x, loop)

    def wrap(self, t_s: float) -> float:
        """The recording's own time for ``t_s`` (folded back into it when looping)."""
        t0, t1 = self._tl[0], self._tl[-1]
        return t0 + (t_s - t0) % (t1 - t0) if self.loop and t1 > t0 else t_s

    def segment(self, t_s: float) -> tuple[int, float]:
        """The recorded segment ``[t_i, t_i+1]`` holding ``t_s`` (within the recording) and how far
        along it ``t_s`` is (0..1): what every column recorded with x is interpolated with."""
        tl = self._tl
        i = min(bisect.bisect_right(tl, t_s) - 1, len(tl) - 2)
        return i, (t_s - tl[i]) / (tl[i + 1] - tl[i])

    def intention(self, t_s: float) -> tuple[float, float]:
        t_s = self.wrap(t_s)
        if t_s <= self._tl[0]:
            return float(self.x[0]), 0.0
        if t_s >= self._tl[-1]:
            return float(self.x[-1]), 0.0
        i, a = self.segment(t_s)
        dx = self.x[i + 1] - self.x[i]
        return float(self.x[i] + a * dx), float(dx / (self._tl[i + 1] - self._tl[i]))


def read_trajectory_csv(path: str | Path, t_col: str = "t_s", x_col: str = "xm_m") -> tuple[np.ndarray, np.ndarray]:
    """Read (t, x) columns; every problem is a one-line InputFileError naming file, row and value."""
    p = Path(path)
    ts: list[float] = []
    xs: list[float] = []
    with csv_rows(p) as (cols, rows):
        for c in (t_col, x_col):
            if c not in cols:
                raise InputFileError(f"{p}: no column {c!r} (columns: {', '.join(cols) or 'none'})")
        ti, xi = cols.index(t_col), cols.index(x_col)
        for row_no, row in rows:
            cells = [row[i] if i < len(row) else None for i in (ti, xi)]
            try:
                t, x = float(cells[0]), float(cells[1])  # type: ignore[arg-type]
            except (TypeError, ValueError):
                raise InputFileError(f"{p}:{row_no}: {t_col}={cells[0]!r}, {x_col}={cells[1]!r}: not numbers") from None
            if not (math.isfinite(t) and math.isfinite(x)):
                raise InputFileError(f"{p}:{row_no}: non-finite value ({t_col}={t}, {x_col}={x})")
            if ts and t <= ts[-1]:
                raise InputFileError(f"{p}:{row_no}: {t_col}={t} does not increase (previous {ts[-1]})")
            ts.append(t)
            xs.append(x)
    if len(ts) < 2:
        raise InputFileError(f"{p}: needs at least two rows of {t_col}, {x_col}")
    return np.array(ts), np.array(xs)


class Spring(NamedTuple):
    """The environment the scripted task presses into: where contact starts and how stiff it is."""

    contact_m: float
    ks_N_per_m: float


def _script(p: OperatorParams, spring: Spring, rng: np.random.Generator, master: MasterParams | None):
    return ScriptedTask(p.script, spring.contact_m, spring.ks_N_per_m, rng)


def _replay(p: OperatorParams, spring: Spring, rng: np.random.Generator, master: MasterParams | None):
    from master.recording import make_replay

    return make_replay(p.replay)


def _device(p: OperatorParams, spring: Spring, rng: np.random.Generator, master: MasterParams | None):
    # A device needs the master's mapping, which only the real-time master passes: a device
    # cannot drive a virtual-time trial.
    if master is None:
        raise ConfigError("operator.source", "device", "a device drives only the real-time testbed (teleop run)")
    from common.bridge.device import DeviceSource

    return DeviceSource(p.device, master.scale, master.offset_m)


# ``operator.source`` -> the factory of that source, like netem.models.REGISTRY for channels.
REGISTRY: dict[str, Callable[..., OperatorSource]] = {"script": _script, "replay": _replay, "device": _device}
SOURCES = tuple(REGISTRY)


def make_source(p: OperatorParams, spring: Spring, rng: np.random.Generator,
                master: MasterParams | None = None) -> OperatorSource:
    """The source ``p.source`` names (``rng``: the run's "operator" stream)."""
    return REGISTRY[p.source](p, spring, rng, master)
