"""Bilateral control schemes, chosen by name (``control.scheme``), as the channel models are.

Each scheme is one module that a reader finds whole: both laws (compiled; the master's and the
slave's cores call them from their one ``step``, so the twin, the real-time testbed and the
reference verdict share them), what each direction carries (named fields with a kind, which says
how a missing sample is filled: common/schemes/fill.py), its parameters and their defaults, the
loss handlings it accepts, and the source of its equations (the module's docstring). docs/schemes.md
has the equations side by side.

| name | module | m2s | s2m |
|---|---|---|---|
| ``pf`` | pf.py | x_m, v_m | x_s, F_s |
| ``pp`` | pp.py | x_m, v_m | x_s, v_s |
| ``wave`` | wave.py | u_m, x_m | w_s, x_s |
| ``tdpa`` | tdpa.py | (pf / pp's), E_in | (pf / pp's), E_in |
| ``4ch`` | fourch.py | x_m, v_m, F_h | x_s, v_s, F_e |
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from common.schemes import fourch, pf, pp, tdpa, wave
from common.schemes.context import KINDS, LOSS_HANDLINGS, NPAY, S_4CH, S_PF, S_PP, S_TDPA, S_WAVE, SEND_POLICIES

Field = tuple[str, str]  # (name with unit, kind)


@dataclass(frozen=True)
class Scheme:
    name: str
    id: int
    doc: str
    loss_handlings: tuple[str, ...]
    reads: tuple[str, ...]  # the control settings it reads (a block name covers the block)
    m2s: Callable[[Any], tuple[Field, ...]]  # the fields of each direction, for these settings
    s2m: Callable[[Any], tuple[Field, ...]]
    master_params: Callable[[Any, float], list[float]]
    slave_params: Callable[[Any, float], list[float]]
    slave_state: Callable[[Any, float], list[float]]  # the slave law's own state at x0


def _fixed(fields: tuple[Field, ...]) -> Callable[[Any], tuple[Field, ...]]:
    return lambda _c: fields


def _no_state(_c: Any, _x0: float) -> list[float]:
    return []


_BASE = ("K_V_per_m", "u_max_V", "H", "f_max_N", "slave_watchdog_s", "master_watchdog_s")

REGISTRY: dict[str, Scheme] = {s.name: s for s in (
    Scheme("pf", S_PF, "position-force, the paper's Eqs. 15-16", pf.LOSS_HANDLINGS,
           _BASE + ("G_N_per_m",), _fixed(pf.M2S), _fixed(pf.S2M),
           lambda c, _p: pf.master_params(c), lambda c, _p: pf.slave_params(c), _no_state),
    Scheme("pp", S_PP, "position-position, a PD coupling at both sides", pp.LOSS_HANDLINGS,
           _BASE + ("pp",), _fixed(pp.M2S), _fixed(pp.S2M),
           lambda c, _p: pp.master_params(c), lambda c, _p: pp.slave_params(c), _no_state),
    Scheme("wave", S_WAVE, "wave variables (Niemeyer and Slotine)", wave.LOSS_HANDLINGS,
           _BASE + ("wave",), _fixed(wave.M2S), _fixed(wave.S2M),
           wave.master_params, wave.slave_params, lambda _c, x0: [0.0, 0.0, x0]),
    Scheme("tdpa", S_TDPA, "time-domain passivity (Ryu, Hannaford; Artigas and Ryu) over pf or pp",
           tdpa.LOSS_HANDLINGS, _BASE + ("G_N_per_m", "pp", "tdpa"),
           lambda c: tdpa.fields(c.tdpa.over)[0], lambda c: tdpa.fields(c.tdpa.over)[1],
           tdpa.master_params, tdpa.slave_params, lambda _c, x0: [0.0, 0.0, x0]),
    Scheme("4ch", S_4CH, "Lawrence's four-channel architecture", fourch.LOSS_HANDLINGS, _BASE + ("fourch",),
           _fixed(fourch.M2S), _fixed(fourch.S2M), lambda c, _p: fourch.master_params(c),
           lambda c, _p: fourch.slave_params(c), _no_state),
)}
assert [s.id for s in REGISTRY.values()] == list(range(len(REGISTRY)))


def get(name: str) -> Scheme:
    return REGISTRY[name]


def kinds(fields: tuple[Field, ...]) -> list[int]:
    return [KINDS[k] for _n, k in fields]


__all__ = ["LOSS_HANDLINGS", "NPAY", "REGISTRY", "SEND_POLICIES", "Scheme", "get", "kinds"]
