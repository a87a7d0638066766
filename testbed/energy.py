"""The energy audit of the communication two-port, from each port's own samples.

Each core records its port's force and velocity at each tick (the trace's ``fport_N`` and
``vport_m_per_s``, slave frame; which samples each scheme uses: common/schemes/*.py and
docs/schemes.md). The energy that went into the channel at the master port is
E_m(t) = T sum of F v over the master's ticks up to t; what came out at the slave port, E_s(t), the
same over the slave's. The energy stored in the channel is E_m(t) - E_s(t): the channel is passive
when it never goes below zero (it never gave out more than it took in), and the most negative value
is the energy it *produced*. Both ports' ticks are the instants the stored energy is looked at,
each counting every tick of either port up to and including it (the twin's order: a master and a
slave tick at one instant both count).

The schemes with a passivity observer (``tdpa``) also record it (``obs_J``: what the port may still
give out, after its controller); the audit keeps each side's minimum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from testbed.indices import region_of


@dataclass(frozen=True)
class EnergyAudit:
    in_J: float  # into the channel at the master port, over the trial
    out_J: float  # out of it at the slave port
    stored_final_J: float
    stored_min_J: float
    produced_J: float  # max(0, -stored_min_J): energy the channel generated
    observer_min_J: dict[str, float] | None  # a passivity observer's minimum per side (tdpa)

    @property
    def passive(self) -> bool:
        return self.produced_J <= 1e-9 * max(1.0, abs(self.in_J), abs(self.out_J))

    def as_dict(self) -> dict:
        return {"in_J": self.in_J, "out_J": self.out_J, "stored_final_J": self.stored_final_J,
                "stored_min_J": self.stored_min_J, "produced_J": self.produced_J, "passive": self.passive,
                "observer_min_J": self.observer_min_J}


def stored_energy(tm: np.ndarray, pm: np.ndarray, ts: np.ndarray, ps: np.ndarray, period_s: float,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(instants, stored energy at each): every tick of either port, in time order."""
    em = np.cumsum(pm) * period_s
    es = np.cumsum(ps) * period_s
    t = np.concatenate((tm, ts))
    order = np.argsort(t, kind="stable")
    t = t[order]
    im = np.searchsorted(tm, t, "right")  # master ticks up to and including t
    i_s = np.searchsorted(ts, t, "right")
    e_in = np.where(im > 0, em[np.maximum(im - 1, 0)], 0.0)
    e_out = np.where(i_s > 0, es[np.maximum(i_s - 1, 0)], 0.0)
    return t, e_in - e_out


def stored_energy_min(tm: np.ndarray, pm: np.ndarray, ts: np.ndarray, ps: np.ndarray, period_s: float,
                      ) -> float | None:
    """The minimum of `stored_energy` (None: no tick at all), without merging the two ports' ticks
    into one sorted array: at each master tick its own running sum less the slave's up to it, at
    each slave tick the other way round -- the same floats as `stored_energy`'s, so the same
    minimum to the bit. Each port's ticks must be in time order (a core's ticks are); where one
    port has two ticks at one instant the merged definition is computed instead (its value there
    counts both)."""
    return _stored_min(tm, _running_J(pm, period_s), ts, _running_J(ps, period_s))


def _running_J(p: np.ndarray, period_s: float) -> np.ndarray:
    """0, then `stored_energy`'s running sum (np.cumsum(p) * period_s, the same floats)."""
    out = np.empty(len(p) + 1)
    out[0] = 0.0
    np.cumsum(p, out=out[1:])
    out[1:] *= period_s
    return out


def _port_J(cols: dict[str, np.ndarray], period_s: float) -> tuple[np.ndarray, float]:
    """A port's `_running_J` and its total (sum(F v) * period_s), in one array of its own: F v is
    made in it, summed, then summed up in place (the same floats as `_running_J` of F v)."""
    out = np.empty(len(cols["t_s"]) + 1)
    out[0] = 0.0
    p = np.multiply(cols["fport_N"], cols["vport_m_per_s"], out=out[1:])
    total = float(p.sum() * period_s)
    np.cumsum(p, out=p)
    p *= period_s
    return out, total


def _stored_min(tm: np.ndarray, em: np.ndarray, ts: np.ndarray, es: np.ndarray) -> float | None:
    """`stored_energy_min` from the two ports' `_running_J` (em[k]: the first k master ticks')."""
    if not len(tm) and not len(ts):
        return None
    if not ((tm[1:] > tm[:-1]).all() and (ts[1:] > ts[:-1]).all()):  # `stored_energy`'s own steps
        t = np.sort(np.concatenate((tm, ts)), kind="stable")
        return float((em[np.searchsorted(tm, t, "right")] - es[np.searchsorted(ts, t, "right")]).min())
    e_out, e_in = _sums_up_to(tm, ts, em, es)
    lo = math.inf
    if len(tm):
        lo = float(np.subtract(em[1:], e_out).min())
    if len(ts):
        lo = min(lo, float(np.subtract(e_in, es[1:]).min()))
    return lo


def _sums_up_to(tm: np.ndarray, ts: np.ndarray, em: np.ndarray, es: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The slave's running sum at each master tick (over its ticks at or before it) and the
    master's at each slave tick. Interleaved ticks (each slave tick at or after its master tick and
    before the next: the twin's) have known counts -- i or i + 1 slave ticks by master tick i, j + 1
    master ticks by slave tick j -- and any others are counted by a binary search."""
    n_m, n_s = len(tm), len(ts)
    if n_m and n_s and n_s <= n_m <= n_s + 1 and (ts >= tm[:n_s]).all() and (ts[:n_m - 1] < tm[1:]).all():
        e_out = es[:n_m]  # slave ticks 0 .. i-1 by master tick i; slave tick i too when at its instant
        same = ts == tm[:n_s]
        if same.any():
            e_out = e_out.copy()
            e_out[:n_s] = np.where(same, es[1:], e_out[:n_s])
        return e_out, em[1:n_s + 1]
    return es[np.searchsorted(ts, tm, "right")], em[np.searchsorted(tm, ts, "right")]


def _observer_min(cols: dict[str, np.ndarray]) -> float | None:
    obs = cols.get("obs_J")
    if obs is None or not len(obs):
        return None
    lo = obs.min()
    if lo == lo:  # no NaN: nanmin's value, in one pass
        return float(lo)
    if np.isnan(obs).all():
        return None
    return float(np.nanmin(obs))


def audit(master: dict[str, np.ndarray], slave: dict[str, np.ndarray], period_s: float) -> EnergyAudit:
    """The audit of one trial from the two cores' trace columns."""
    em, e_in = _port_J(master, period_s)
    es, e_out = _port_J(slave, period_s)
    e_min = _stored_min(master["t_s"], em, slave["t_s"], es)
    lo = 0.0 if e_min is None else e_min
    obs = {k: v for k, v in (("master", _observer_min(master)), ("slave", _observer_min(slave))) if v is not None}
    return EnergyAudit(e_in, e_out, e_in - e_out, lo, max(0.0, -lo), obs or None)


def judged(region: str, binding: dict[str, list[str]], energy: EnergyAudit | None, thresholds,
           params, duration_s: float) -> tuple[str, dict[str, list[str]]]:
    """The region and the binding indices with the produced energy judged too, where the
    thresholds have it (``indices.thresholds.produced_J``: per window, as the integrals are
    normalised to ``indices.normalise_to_s``); unchanged otherwise."""
    lim = thresholds.produced_J
    if lim is None or energy is None:
        return region, binding
    window = params.normalise_to_s
    value = energy.produced_J * (window / (duration_s - params.start_s) if window else 1.0)
    out = {k: [*v] for k, v in binding.items()}
    for level, bound in zip(("lower", "upper"), lim, strict=True):
        if value > bound:
            out[level].append("produced_J")
    return region_of(out), out


class EnergyAccumulator:
    """The audit folded segment by segment (the twin without traces): each segment holds both
    ports' ticks up to the same instant, so the running sums carry over exactly."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.e_in = self.e_out = 0.0
        self.lo = 0.0
        self.obs: dict[str, float] = {}

    def add(self, master: dict[str, np.ndarray], slave: dict[str, np.ndarray]) -> None:
        em, e_in = _port_J(master, self.period_s)
        es, e_out = _port_J(slave, self.period_s)
        e_min = _stored_min(master["t_s"], em, slave["t_s"], es)
        if e_min is not None:
            self.lo = min(self.lo, e_min + self.e_in - self.e_out)
        self.e_in += e_in
        self.e_out += e_out
        for side, cols in (("master", master), ("slave", slave)):
            m = _observer_min(cols)
            if m is not None:
                self.obs[side] = min(self.obs.get(side, m), m)

    def result(self) -> EnergyAudit:
        return EnergyAudit(self.e_in, self.e_out, self.e_in - self.e_out, self.lo, max(0.0, -self.lo),
                           self.obs or None)
