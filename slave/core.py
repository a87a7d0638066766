"""The slave's core: x_m* in -> u (Eq. 15) -> plant -> (x_s, F_s) out. Sans-I/O.

Per tick at time t: read x_s(t) and F_s(t), compute u = sat(K (x_m* - x_s)) from the newest master
position received (held through losses; older packets ignored), emit (x_s, F_s) stamped t, then
integrate the plant from t to t + period with u held (the valve input is a zero-order hold).
Before the first master packet the slave holds its initial position. When no master command has
arrived for ``control.slave_watchdog_s`` the watchdog brings the valve to null (u = 0): the
critically-centred valve then blocks both chambers and the piston holds where it is, instead of
chasing a position that is no longer being commanded. The first fresh command resumes tracking;
``watchdog_trips`` counts the outages.
"""

from __future__ import annotations

import numpy as np

from common.aot import Kernels
from common.control import ControlParams
from common.errors import ConfigError
from common.layout import Layout
from common.messages import MasterState, SlaveState
from common.peer import PeriodicCore
from common.rt import kernels as _rk
from common.schemes import context as sc
from common.schemes.setup import configure
from common.wire import SEQ_NEW
from slave.plant import S_P1, S_P2, S_V, S_X, Plant, sensor_force_N

SLAVE_TRACE_COLUMNS = ("t_s", "xs_m", "vs_m_per_s", "fs_N", "u_V", "xm_rx_m", "p1_Pa", "p2_Pa", "m2s_rx", "watchdog",
                       "fport_N", "vport_m_per_s", "obs_J")

# The core's tick and take are compiled: the twin calls them through SlaveCore, the real-time slave
# from its compiled tick (slave/serve.py), so both run this one implementation. Built ahead of time
# by `make` (common/aot.py), with the plant, the peer's window and the schemes compiled into the
# same module. The control law is the scheme's (common/schemes/), dispatched here.
_CI, _CF, _ROWS = "i8[::1]", "f8[::1]", "f8[:, ::1]"
KERNELS = Kernels(__file__, "slave._core_aot", {
    "take": f"i8({_CI}, {_CF}, i8, f8[::1], f8)",
    "step": f"i8({_CI}, {_CF}, f8[::1], f8[::1], {_ROWS}, f8)",
}, depends=("slave.plant", "common.rt.kernels", "common.schemes.fill", "common.schemes.laws",
            "common.schemes.codec"))
njit = KERNELS.njit(refcounts=False)  # in-place kernels (common/aot.py)
plant_k = KERNELS.dependency("slave.plant")
rk = KERNELS.dependency("common.rt.kernels")
fill = KERNELS.dependency("common.schemes.fill")
laws = KERNELS.dependency("common.schemes.laws")
codec = KERNELS.dependency("common.schemes.codec")

# The core's context (Drake's rule: the model is const, the state lives here), after the peer's
# slots (common.rt.kernels.core_state), before the scheme's (common/schemes/context.py).
_si = Layout(_rk.PEER_I)
SI_K, SI_SEQ, SI_ROWS, SI_NSUB, SI_RECORD = (_si.field() for _ in range(5))
_si.end(_rk.PEER_I + sc.ROLE_I, "the slave's own ci")
_sf = Layout(_rk.PEER_F)
SF_U, SF_X, SF_V, SF_P1, SF_P2, SF_F, SF_T0, SF_H, SF_NEXT = (_sf.field() for _ in range(9))
_sf.end(_rk.PEER_F + sc.ROLE_F, "the slave's own cf")
F_PERIOD = _rk.F_PERIOD


def substeps(period_s: float, substep_s: float) -> int:
    """RK4 substeps per control period; the step must divide the period into whole substeps."""
    n_sub = round(period_s / substep_s)
    if n_sub < 1 or abs(n_sub * substep_s - period_s) > 1e-9:
        raise ConfigError("plant.substep_s", substep_s,
                          f"must divide the control period {period_s * 1e3:g} ms into whole substeps")
    return n_sub


@njit(cache=True)
def take(ci, cf, seq, pay, now_s):
    """A packet of the peer's (its seq and payload fields) delivered at ``now_s``: its verdict
    (common/schemes/laws.py; SEQ_NEW: taken)."""
    return laws.take(ci, cf, seq, pay, now_s)


@njit(cache=True)
def step(ci, cf, state, p, rows, now_s):
    """The tick at ``now_s``: what the law sees of the master (the loss handling:
    common/schemes/fill.py), u from the scheme's law and the sensed x_s, F_s (Eq. 15 for pf; 0 when
    starved), the trace row (into ``rows`` when recording: the caller leaves room), then the plant
    over one period with u held. The seq of the state it sends (its fields in Y_TX), -1 when the send
    policy keeps it home (common/schemes/codec.py)."""
    x, v, p1, p2, f = cf[SF_X], cf[SF_V], cf[SF_P1], cf[SF_P2], cf[SF_F]
    starved, new = rk.peer_at_tick(ci, cf, now_s)
    fill.fill(ci, cf, new)
    u = laws.slave(ci, cf, starved, x, v, f)
    cf[SF_U] = u
    if ci[SI_RECORD]:
        r = rows[ci[SI_ROWS]]
        r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7] = now_s, x, v, f, u, cf[sc.Y_SEEN], p1, p2
        r[8], r[9] = new, 1.0 if starved else 0.0
        r[10], r[11], r[12] = cf[sc.Y_PORT_F], cf[sc.Y_PORT_V], cf[sc.Y_OBS]
        ci[SI_ROWS] += 1
    seq = ci[SI_SEQ]  # the tick's index: a state the codec keeps home leaves a gap in the seqs sent
    ci[SI_SEQ] = seq + 1
    cf[SF_X], cf[SF_V], cf[SF_P1], cf[SF_P2], cf[SF_F] = plant_k.step_sense(state, u, ci[SI_NSUB], cf[SF_H], p)
    k = ci[SI_K] + 1
    ci[SI_K] = k
    cf[SF_NEXT] = cf[SF_T0] + k * cf[F_PERIOD]
    if ci[sc.X_SEND] == sc.D_DEADBAND and not codec.deadband(ci, cf):
        return -1
    return seq


class SlaveCore(PeriodicCore):
    """The slave's core: its context in ``ci``/``cf`` (common/rt/kernels.py's slots, then ``SI_*``
    / ``SF_*``), the plant's state, and the trace rows (``trace``)."""

    K_SLOT, SEQ_SLOT, ROWS_SLOT, RECORD_SLOT, NEXT_SLOT = SI_K, SI_SEQ, SI_ROWS, SI_RECORD, SF_NEXT
    TRACE_COLS = len(SLAVE_TRACE_COLUMNS)

    def __init__(self, control: ControlParams, plant: Plant, period_s: float, t0_s: float = 0.0,
                 record: bool = True) -> None:
        self.c = control
        self.plant = plant
        self.state = plant.new_state()
        self._p = plant.p
        self._context(period_s, t0_s, control.slave_watchdog_s, record, self.TRACE_COLS)
        ci, cf = self.ci, self.cf
        n_sub = substeps(period_s, plant.params.substep_s)
        ci[SI_NSUB] = n_sub
        s = self.state  # what the first tick reads; later ticks get it back from the plant's step
        cf[SF_X], cf[SF_V], cf[SF_P1], cf[SF_P2] = s[S_X], s[S_V], s[S_P1], s[S_P2]
        cf[SF_F] = sensor_force_N(s, self._p)
        configure(ci, cf, control, "slave", period_s, float(s[S_X]))
        self._ntx = int(ci[sc.X_NF_TX])
        cf[SF_T0], cf[SF_H] = t0_s, period_s / n_sub

    def on_master_state(self, msg: MasterState, now_s: float) -> bool:
        """Take a master packet; False (and no effect) for a stale or duplicate one, or one beyond the
        sequence window (common/wire.py: a bogus seq must not lock the real stream out)."""
        return take(self.ci, self.cf, msg.seq, np.asarray(msg.pay, dtype=np.float64), now_s) == SEQ_NEW

    def tick(self, now_s: float) -> SlaveState | None:
        """The tick at ``now_s``; the state it sends (None: the send policy keeps it home)."""
        self._room()
        cf = self.cf
        seq = step(self.ci, cf, self.state, self._p, self.rows, now_s)
        return None if seq < 0 else SlaveState(seq, now_s, *cf[sc.Y_TX:sc.Y_TX + self._ntx].tolist())

    @property
    def u(self) -> float:
        return float(self.cf[SF_U])

    @property
    def xm_rx_m(self) -> float:
        """The newest master packet's first field (pf: x_m; before any, x0)."""
        return float(self.cf[sc.Y_RX])

    @property
    def fs_N(self) -> float:
        """F_s as the slave reads it at its next tick."""
        return float(self.cf[SF_F])


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
