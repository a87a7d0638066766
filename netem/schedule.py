"""Channel settings that follow a piecewise-linear function of time.

An operator walking away from the router, a router switched to half power, the Fig. 8 loss ramp:
each is one setting of the ``channel`` block following a list of (time, value) points. The
scenario's ``channel.schedule`` maps a setting name to its points:

    channel:
      model: bernoulli
      schedule:
        loss: {points: [[0, 0.0], [10, 0.5]], repeat_s: 10}   # Fig. 8: 0 -> 50 % in every 10 s
        radio.d_m: [[0, 40], [60, 120]]                       # shorthand: just the points
        radio: {pt_mW: [[0, 60], [30, 60], [30, 30]]}         # nested form; equal times = a step

Theory of operation (the whole of it):

- between two points the value is interpolated linearly; before the first point it is the first
  value, after the last point it stays at the last value (hold);
- two points at the same time make a step; at exactly that time the *later* value applies;
- with ``repeat_s`` the pattern repeats: the value at t is the value at ``t mod repeat_s``, and all
  point times must lie in [0, repeat_s];
- a scheduled setting replaces the static one (``channel.loss`` is ignored while ``loss`` is
  scheduled), and every point must satisfy the setting's own bounds (``loss`` in [0, 1], ...);
  interpolation between valid points stays valid because every bound is an interval;
- models read settings at the moment they need them (a frame's offer or transmission time), so a
  schedule costs nothing when it is absent.

Names are the setting's key path below ``channel`` (``loss``, ``radio.d_m``, ``burst.p_gb``);
an unknown or non-schedulable name is a one-line ConfigError naming the key and its value. Which
models read which settings is `MODEL_SETTINGS`: a schedule the chosen model would ignore is an
error too, because a silently ignored setting is a wrong experiment that looks right (the same
table refuses the static settings a model ignores: netem/config.py `check_reads`).
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Iterator, Mapping
from typing import Any, get_type_hints

import numpy as np

from common.errors import ConfigError
from common.schema import check_bounds

SECTIONS = ("radio", "burst")  # nested blocks whose numeric settings may be scheduled
TOP_LEVEL = ("delay_s", "jitter_s", "loss", "loss_m2s", "loss_s2m")

# Settings each model reads, static or scheduled (a trailing "." means the whole block); every
# model is listed. A schedule may name only what its model reads and is schedulable; a static
# setting the model does not read may not differ from its default (netem/config.py check_reads).
_DELAY_LINE = ("delay_s", "jitter_s", "jitter_dist")  # netem.models.simple.DelayLine
MODEL_SETTINGS: dict[str, tuple[str, ...]] = {
    "ideal": (),
    "delay": _DELAY_LINE,
    "bernoulli": (*_DELAY_LINE, "loss", "loss_m2s", "loss_s2m"),
    "phy": (*_DELAY_LINE, "radio.", "fading."),
    "retry": (*_DELAY_LINE, "radio.", "mac.", "fading."),
    "burst": (*_DELAY_LINE, "burst."),
    # no delay line; samples radio schedules every 1 ms (netem/models/dcf.py)
    "dcf": ("radio.", "mac.", "fading.", "stations"),
    # the recorded link decides fates and delays (no delay line of its own); ``loss`` adds an
    # independent loss on top (what `teleop thresholds` controls on a trace)
    "trace": ("trace.", "loss", "loss_m2s", "loss_s2m"),
}


def model_reads(model: str, name: str) -> bool:
    """Whether ``model`` reads setting ``name`` (a key path below ``channel``)."""
    return any(name == u or (u.endswith(".") and name.startswith(u)) for u in MODEL_SETTINGS.get(model, ()))


def reads_list(model: str) -> str:
    """What ``model`` reads, for messages: ``delay_s, jitter_s, radio.*`` or ``nothing``."""
    uses = MODEL_SETTINGS.get(model, ())
    return ", ".join(u + "*" if u.endswith(".") else u for u in uses) if uses else "nothing"


@dataclasses.dataclass(frozen=True)
class Ramp:
    """One setting's points; ``at(t)`` is the value at time t (s)."""

    t_s: tuple[float, ...]
    values: tuple[float, ...]
    repeat_s: float | None = None

    def at(self, t: float) -> float:
        ts, vs = self.t_s, self.values
        if self.repeat_s is not None:
            t = t % self.repeat_s
        i = bisect.bisect_right(ts, t)
        if i == 0:
            return vs[0]
        if i == len(ts):
            return vs[-1]
        t0, t1 = ts[i - 1], ts[i]
        v0 = vs[i - 1]
        return v0 + (vs[i] - v0) * (t - t0) / (t1 - t0)  # t0 < t1 here: a step has i past both

    def at_many(self, t: np.ndarray) -> np.ndarray:
        """Vectorised `at` (for analytic curves over many instants)."""
        t = np.asarray(t, dtype=float)
        if self.repeat_s is not None:
            t = np.mod(t, self.repeat_s)
        ts = np.asarray(self.t_s)
        vs = np.asarray(self.values)
        i = np.searchsorted(ts, t, side="right")
        lo = np.clip(i - 1, 0, len(ts) - 1)
        hi = np.clip(i, 0, len(ts) - 1)
        dt = ts[hi] - ts[lo]
        frac = np.where(dt > 0, (t - ts[lo]) / np.where(dt > 0, dt, 1.0), 0.0)
        out = vs[lo] + (vs[hi] - vs[lo]) * frac
        out = np.where(i == 0, vs[0], out)
        return np.where(i >= len(ts), vs[-1], out)

    def to_config(self) -> dict[str, Any]:
        d: dict[str, Any] = {"points": [[t, v] for t, v in zip(self.t_s, self.values, strict=True)]}
        if self.repeat_s is not None:
            d["repeat_s"] = self.repeat_s
        return d


class Schedule:
    """Setting name -> `Ramp`. Empty by default; built by common.schema via `from_config`.

    Deliberately not a dataclass: common.schema builds dataclasses field by field, while this one
    has a free-form shape of its own.
    """

    __slots__ = ("_ramps",)

    def __init__(self, ramps: Mapping[str, Ramp] | None = None) -> None:
        self._ramps: dict[str, Ramp] = dict(ramps or {})

    @classmethod
    def from_config(cls, value: Any, path: str) -> Schedule:
        if value is None:
            return cls()
        if not isinstance(value, Mapping):
            raise ConfigError(path, value, "expected a mapping of setting name -> points")
        known = schedulable_settings()
        ramps: dict[str, Ramp] = {}
        for name, raw in _flatten(value, path):
            key = f"{path}.{name}" if path else name
            meta = known.get(name)
            if meta is None:
                raise ConfigError(key, raw, f"not a schedulable setting (schedulable: {', '.join(known)})")
            ramps[name] = _ramp(raw, key, meta)
        if "radio.pt_mW" in ramps and "radio.pt_dBm" in ramps:
            raise ConfigError(
                f"{path}.radio.pt_dBm",
                ramps["radio.pt_dBm"].to_config(),
                "schedule pt_mW or pt_dBm, not both",
            )
        return cls(ramps)

    def to_config(self) -> dict[str, Any]:
        return {name: r.to_config() for name, r in self._ramps.items()}

    def get(self, name: str) -> Ramp | None:
        return self._ramps.get(name)

    def value(self, name: str, t: float, static: float) -> float:
        r = self._ramps.get(name)
        return static if r is None else r.at(t)

    def section(self, prefix: str) -> dict[str, Ramp]:
        """Ramps under ``prefix`` ("radio") keyed by the bare field name ("d_m")."""
        p = prefix + "."
        return {n[len(p) :]: r for n, r in self._ramps.items() if n.startswith(p)}

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._ramps)

    def items(self) -> Iterator[tuple[str, Ramp]]:
        return iter(self._ramps.items())

    def __contains__(self, name: object) -> bool:
        return name in self._ramps

    def __bool__(self) -> bool:
        return bool(self._ramps)

    def __len__(self) -> int:
        return len(self._ramps)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Schedule) and self._ramps == other._ramps

    def __hash__(self) -> int:
        return hash(tuple(sorted(self._ramps.items())))

    def __repr__(self) -> str:
        return f"Schedule({self.to_config()!r})"


def check_model_settings(schedule: Schedule, model: str, path: str) -> None:
    """Raise if ``schedule`` names a setting ``model`` would ignore."""
    if not schedule:
        return
    for name, ramp in schedule.items():
        if not model_reads(model, name):
            raise ConfigError(
                f"{path}.{name}",
                ramp.to_config(),
                f"model {model} ignores this setting (it reads: {reads_list(model)})",
            )


def schedulable_settings() -> dict[str, Mapping[str, Any]]:
    """Every schedulable name -> its field metadata (bounds), read off the config dataclasses."""
    from netem.config import ChannelConfig

    out: dict[str, Mapping[str, Any]] = {}
    top = {f.name: f for f in dataclasses.fields(ChannelConfig)}
    for name in TOP_LEVEL:
        if name in top:
            out[name] = top[name].metadata
    hints = get_type_hints(ChannelConfig)
    for sec in SECTIONS:
        if sec not in hints:
            continue
        cls = hints[sec]
        sub_hints = get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if sub_hints[f.name] in (float, float | None):
                out[f"{sec}.{f.name}"] = f.metadata
    return out


def _flatten(value: Mapping[str, Any], path: str, prefix: str = "") -> Iterator[tuple[str, Any]]:
    for k, v in value.items():
        name = f"{prefix}{k}"
        if not prefix and k in SECTIONS and isinstance(v, Mapping) and "points" not in v:
            yield from _flatten(v, path, f"{k}.")
        else:
            yield name, v


def _ramp(raw: Any, key: str, meta: Mapping[str, Any]) -> Ramp:
    repeat: Any = None
    if isinstance(raw, Mapping):
        extra = [k for k in raw if k not in ("points", "repeat_s")]
        if extra:
            raise ConfigError(f"{key}.{extra[0]}", raw[extra[0]], "unknown key (known: points, repeat_s)")
        if "points" not in raw:
            raise ConfigError(f"{key}.points", None, "required setting is missing")
        points, repeat = raw["points"], raw.get("repeat_s")
    else:
        points = raw
    if not isinstance(points, list | tuple) or not points:
        raise ConfigError(key, raw, "expected a list of [time_s, value] points")
    ts: list[float] = []
    vs: list[float] = []
    for i, p in enumerate(points):
        pk = f"{key}[{i}]"
        if not isinstance(p, list | tuple) or len(p) != 2:
            raise ConfigError(pk, p, "expected a [time_s, value] pair")
        t = _number(p[0], pk, "time")
        v = _number(p[1], pk, "value")
        if t < 0:
            raise ConfigError(pk, p, "times must be >= 0")
        if ts and t < ts[-1]:
            raise ConfigError(pk, p, f"times must not decrease (previous {ts[-1]:g} s)")
        if len(ts) >= 2 and t == ts[-1] == ts[-2]:
            raise ConfigError(pk, p, "at most two points may share a time (a step)")
        _check_bounds(v, pk, p, meta)
        ts.append(t)
        vs.append(v)
    rep: float | None = None
    if repeat is not None:
        rep = _number(repeat, f"{key}.repeat_s", "period")
        if rep <= 0:
            raise ConfigError(f"{key}.repeat_s", repeat, "must be > 0")
        if ts[-1] > rep:
            raise ConfigError(f"{key}.repeat_s", repeat, f"shorter than the last point's time ({ts[-1]:g} s)")
    return Ramp(tuple(ts), tuple(vs), rep)


def _number(x: Any, key: str, what: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise ConfigError(key, x, f"{what} must be a finite number")
    return float(x)


def _check_bounds(v: float, key: str, raw: Any, meta: Mapping[str, Any]) -> None:
    check_bounds(v, key, raw, meta, what="value")
