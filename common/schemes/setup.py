"""A core's scheme blocks written from the control settings (common/schemes/context.py)."""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import numpy as np

from common.schemes import REGISTRY, kinds
from common.schemes import context as sc

Role = Literal["master", "slave"]


def fields(control: Any, direction: Literal["m2s", "s2m"]) -> tuple[tuple[str, str], ...]:
    """The named fields ``direction`` carries under ``control``'s scheme."""
    s = REGISTRY[control.scheme]
    return s.m2s(control) if direction == "m2s" else s.s2m(control)


def field_names(control: Any, direction: Literal["m2s", "s2m"]) -> tuple[str, ...]:
    """The names of ``direction``'s fields under ``control``'s scheme, in their order on the wire."""
    return tuple(n for n, _k in fields(control, direction))


def configure(ci: np.ndarray, cf: np.ndarray, control: Any, role: Role, period_s: float,
              x0_m: float = 0.0) -> None:
    """The scheme's blocks of a new core: which scheme and loss handling, how many fields each way
    and their kinds, its parameters and its own initial state (the slave's at its position x0)."""
    s = REGISTRY[control.scheme]
    rx = fields(control, "s2m" if role == "master" else "m2s")
    tx = fields(control, "m2s" if role == "master" else "s2m")
    ci[sc.X_SCHEME] = s.id
    ci[sc.X_LOSS] = sc.LOSS_HANDLINGS.index(control.loss_handling)
    ci[sc.X_NF_RX], ci[sc.X_NF_TX] = len(rx), len(tx)
    ci[sc.X_KIND:sc.X_KIND + len(rx)] = kinds(rx)
    ci[sc.X_KIND_TX:sc.X_KIND_TX + len(tx)] = kinds(tx)
    ci[sc.X_SEND] = sc.SEND_POLICIES.index(control.send)
    db = control.deadband
    floors = {sc.K_POS: db.position_m, sc.K_VEL: db.velocity_m_per_s, sc.K_FORCE: db.force_N,
              sc.K_WAVE: db.wave_sqrtW, sc.K_ENERGY: 0.0}
    cf[sc.Y_DB_K] = db.k
    ci[sc.X_QUIET_MAX] = max(0, round(db.max_silence_s / period_s) - 1)  # ticks of silence between two sends
    cf[sc.Y_DB_FLOOR:sc.Y_DB_FLOOR + len(tx)] = [floors[k] for k in kinds(tx)]
    if s.name == "tdpa":
        ci[sc.X_OPT] = 0 if control.tdpa.over == "pf" else 1
        ci[sc.X_PC] = int(control.tdpa.controller)
    par = (s.master_params if role == "master" else s.slave_params)(control, period_s)
    assert len(par) <= sc.NPAR, (s.name, len(par))
    cf[sc.Y_PAR:sc.Y_PAR + len(par)] = par
    if role == "slave":
        # before the first master packet the slave holds where it is: a position field starts at x0
        for i, k in enumerate(kinds(rx)):
            if k == sc.K_POS:
                cf[sc.Y_RX + i] = x0_m
        state = s.slave_state(control, x0_m)
        cf[sc.Y_LAW:sc.Y_LAW + len(state)] = state
    cf[sc.Y_OBS] = np.nan  # a scheme with an observer writes it at every tick
    cf[sc.Y_LOSS_CAP] = control.loss.extrapolate_cap_ticks
    cf[sc.Y_KF_Q] = control.loss.kalman_tracking_index ** 2
    cf[sc.Y_RX_SEQ], cf[sc.Y_RX_PREV_SEQ] = -1.0, -2.0


# What the indices need of each role (Table III: x_m and F_m at the master, x_s and F_s at the
# slave), by name: every scheme carries the positions, not every one the forces.
_JUDGED = {"master": (("xm_m", "position"), ("fm_N", "force")), "slave": (("xs_m", "position"), ("fs_N", "force"))}


def report(control: Any, role: Role) -> tuple[tuple[str, str], ...]:
    """The report fields of an outside process in ``role`` (docs/wire.md, "Report fields"): what the
    indices need of it that its scheme's fields do not carry, written after them in the padding of
    every datagram it sends. The netem records them; no receiver reads them, so they change nothing
    on the emulated link. pf's master reports nothing: its force is Eq. 16 of what the netem
    delivered to it, which the testbed renders itself (testbed/external.py)."""
    if role == "master" and control.scheme == "pf":
        return ()
    sent = set(field_names(control, "m2s" if role == "master" else "s2m"))
    return tuple(f for f in _JUDGED[role] if f[0] not in sent)


def run_params(control: Any) -> dict[str, Any]:
    """The control settings the scheme reads (``ControlParams.reads``), by name, a block as a dict of
    its fields: what RUN tells an outside process (docs/wire.md)."""
    out: dict[str, Any] = {}
    for name in sorted(control.reads()):
        v = getattr(control, name)
        out[name] = dataclasses.asdict(v) if dataclasses.is_dataclass(v) and not isinstance(v, type) else v
    return out
