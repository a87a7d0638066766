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

from common.control import ControlParams
from common.errors import ConfigError
from common.messages import MasterState, SlaveState
from common.peer import PeerState, PeriodicCore
from common.wire import SEQ_NEW
from slave.plant import S_P1, S_P2, S_V, S_X, Plant, sensor_force_N, step_sense

SLAVE_TRACE_COLUMNS = ("t_s", "xs_m", "vs_m_per_s", "fs_N", "u_V", "xm_rx_m", "p1_Pa", "p2_Pa", "m2s_rx", "watchdog")


def substeps(period_s: float, substep_s: float) -> int:
    """RK4 substeps per control period; the step must divide the period into whole substeps."""
    n_sub = round(period_s / substep_s)
    if n_sub < 1 or abs(n_sub * substep_s - period_s) > 1e-9:
        raise ConfigError("plant.substep_s", substep_s,
                          f"must divide the control period {period_s * 1e3:g} ms into whole substeps")
    return n_sub


class SlaveCore(PeriodicCore):
    def __init__(self, control: ControlParams, plant: Plant, period_s: float, t0_s: float = 0.0,
                 record: bool = True) -> None:
        self.c = control
        self.plant = plant
        self.period_s = period_s
        self.t0_s = t0_s
        self._k = 0
        self._next_s = t0_s
        self.state = plant.new_state()
        self.xm_rx_m = float(self.state[S_X])
        self.peer = PeerState(period_s, t0_s, control.slave_watchdog_s)
        self._seq = 0
        self.u = 0.0
        self.trace: list[tuple] | None = [] if record else None
        n_sub = substeps(period_s, plant.params.substep_s)
        self._n_sub = n_sub
        self._h = period_s / n_sub
        self._p = plant.p
        s = self.state  # what the first tick reads; later ticks get it back from step_sense
        self._sensed = (float(s[S_X]), float(s[S_V]), float(s[S_P1]), float(s[S_P2]), sensor_force_N(s, self._p))

    def on_master_state(self, msg: MasterState, now_s: float) -> bool:
        """Take a master packet; False (and no effect) for a stale or duplicate one, or one beyond the
        sequence window (common/wire.py: a bogus seq must not lock the real stream out)."""
        if self.peer.check(msg.seq, now_s) != SEQ_NEW:
            return False
        self.xm_rx_m = msg.xm_m
        return True

    def tick(self, now_s: float) -> SlaveState:
        # Written for the twin's speed: locals instead of repeated attribute reads; the arithmetic
        # is unchanged, operation for operation.
        x, v, p1, p2, f = self._sensed
        c = self.c
        starved, new = self.peer.at_tick(now_s)
        xm_rx_m = self.xm_rx_m
        if starved:
            u = 0.0
        else:
            u = c.K_V_per_m * (xm_rx_m - x)
            u_max = c.u_max_V
            u = u_max if u > u_max else (-u_max if u < -u_max else u)
        self.u = u
        trace = self.trace
        if trace is not None:
            trace.append((now_s, x, v, f, u, xm_rx_m, p1, p2, new, 1.0 if starved else 0.0))
        seq = self._seq
        self._seq = seq + 1
        self._sensed = step_sense(self.state, u, self._n_sub, self._h, self._p)
        k = self._k + 1
        self._k = k
        self._next_s = self.t0_s + k * self.period_s
        return SlaveState(seq, now_s, x, f)
