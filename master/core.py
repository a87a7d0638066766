"""The master's core: operator -> device -> x_m out; slave data in -> F_m (Eq. 16). Sans-I/O.

Per tick at time t (the step order, Drake-style): advance the device to t under the force rendered
since the last tick, read x_m(t), compute F_m(t) from the newest slave data received, emit x_m(t).
Slave data are held between arrivals (zero-order hold through losses); an older packet than the
newest seen is ignored, so reordering cannot move the master backwards in time. When no slave data
has arrived for ``control.master_watchdog_s`` the master renders zero force (a stale force held
for seconds is worse than none) until data flows again; ``watchdog_trips`` counts the outages.
"""

from __future__ import annotations

import math

import numpy as np

from common.aot import Kernels
from common.control import ControlParams
from common.messages import MasterState, SlaveState
from common.peer import PeriodicCore
from common.rt import kernels as _rk
from common.wire import SEQ_NEW
from master.device import MasterParams
from master.operator import OperatorSource

MASTER_TRACE_COLUMNS = ("t_s", "xm_m", "vm_m_per_s", "fm_N", "xs_rx_m", "fs_rx_N", "s2m_rx", "watchdog")
# A row also keeps the operator's intention of its tick (operator.csv), past the trace's columns.
ROW_COLS = len(MASTER_TRACE_COLUMNS) + 2
R_XINT, R_VINT = len(MASTER_TRACE_COLUMNS), len(MASTER_TRACE_COLUMNS) + 1

# The core's tick and take are compiled: the twin calls them through MasterCore, the real-time
# master from its compiled ticks (master/serve.py), so both run this one implementation. The
# operator's intention comes in as an argument: the source stays Python (a script, a replay, a
# device over the bridge).
_CI, _CF = "i8[::1]", "f8[::1]"
KERNELS = Kernels(__file__, "master._core_aot", {
    "take": f"i8({_CI}, {_CF}, i8, f8, f8, f8)",
    "step": f"i8({_CI}, {_CF}, f8[:, ::1], f8, f8, f8)",
    "eq16": "f8(f8, f8, f8, f8, f8, f8)",
    "hand_step": "UniTuple(f8, 2)(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8)",
}, depends=("common.rt.kernels",))
njit = KERNELS.njit()
rk = KERNELS.dependency("common.rt.kernels")

# The core's context after the peer's slots (common.rt.kernels.core_state): ints, then floats.
MI_K, MI_SEQ, MI_ROWS, MI_RECORD, MI_HAS_XS, MI_IMPEDANCE = range(_rk.PEER_I, _rk.PEER_I + 6)
(MF_XM, MF_VM, MF_FM, MF_XS_RX, MF_FS_RX, MF_T_LAST, MF_T0, MF_H, MF_G, MF_FMAX, MF_SCALE, MF_OFFSET,
 MF_DEV_X, MF_DEV_V, MF_DM, MF_DC, MF_DKH, MF_FB, MF_FBV, MF_NEXT) = range(_rk.PEER_F, _rk.PEER_F + 20)
F_PERIOD = _rk.F_PERIOD


@njit(cache=True)
def eq16(H, G, f_max, fs_rx_N, xm_m, xs_rx_m):
    """Eq. 16, F_m = H F_s* + G (x_m - x_s*), clamped to the device's peak (control.f_max_N)."""
    f = H * fs_rx_N + G * (xm_m - xs_rx_m)
    return f_max if f > f_max else (-f_max if f < -f_max else f)


@njit(cache=True)
def hand_step(x, v, dt_s, x_int, v_int, fm_N, m_kg, c_Ns_per_m, kh_N_per_m, fb_N, fb_v_m_per_s):
    """The device under Eq. 2 (master/device.py) over ``dt_s``, semi-implicit Euler, stable at
    servo-rate steps: the new (x, v), device frame."""
    fb = -fb_N * math.tanh(v / fb_v_m_per_s)
    a = (kh_N_per_m * (x_int - x) + c_Ns_per_m * (v_int - v) - fm_N + fb) / m_kg
    v += a * dt_s
    x += v * dt_s
    return x, v


@njit(cache=True)
def take(ci, cf, seq, xs_m, fs_N, now_s):
    """A slave packet (seq, x_s, F_s) delivered at ``now_s``: its verdict; SEQ_NEW takes it (a
    stale or duplicate one, or one beyond the sequence window, has no effect: common/wire.py)."""
    v = rk.peer_take(ci, cf, seq, now_s)
    if v == SEQ_NEW:
        cf[MF_XS_RX], cf[MF_FS_RX], ci[MI_HAS_XS] = xs_m, fs_N, 1
    return v


@njit(cache=True)
def step(ci, cf, rows, now_s, x_int, v_int):
    """The tick at ``now_s`` with the operator's intention (x_int, v_int; slave frame): the device
    moved to ``now_s`` under the force rendered since the last tick (rigid: it is the intention),
    F_m from the held slave data (Eq. 16; 0 before any, or when starved), the trace row (into
    ``rows`` when recording: the caller leaves room). The seq of the state it sends (x_m, v_m in
    MF_XM, MF_VM)."""
    if ci[MI_IMPEDANCE]:
        scale, offset = cf[MF_SCALE], cf[MF_OFFSET]
        x, v = hand_step(cf[MF_DEV_X], cf[MF_DEV_V], now_s - cf[MF_T_LAST], (x_int - offset) / scale,
                         v_int / scale, cf[MF_FM], cf[MF_DM], cf[MF_DC], cf[MF_DKH], cf[MF_FB], cf[MF_FBV])
        cf[MF_DEV_X], cf[MF_DEV_V] = x, v
        xm_m, vm_m_per_s = offset + scale * x, v * scale
    else:
        xm_m, vm_m_per_s = x_int, v_int
    cf[MF_XM], cf[MF_VM], cf[MF_T_LAST] = xm_m, vm_m_per_s, now_s
    starved, new = rk.peer_at_tick(ci, cf, now_s)
    has_xs = ci[MI_HAS_XS] != 0
    xs_rx_m = cf[MF_XS_RX]
    f = 0.0 if not has_xs or starved else eq16(cf[MF_H], cf[MF_G], cf[MF_FMAX], cf[MF_FS_RX], xm_m, xs_rx_m)
    cf[MF_FM] = f
    if ci[MI_RECORD]:
        r = rows[ci[MI_ROWS]]
        r[0], r[1], r[2], r[3], r[4], r[5] = now_s, xm_m, vm_m_per_s, f, xs_rx_m if has_xs else np.nan, cf[MF_FS_RX]
        r[6], r[7], r[8], r[9] = new, 1.0 if starved else 0.0, x_int, v_int
        ci[MI_ROWS] += 1
    seq = ci[MI_SEQ]
    ci[MI_SEQ] = seq + 1
    k = ci[MI_K] + 1
    ci[MI_K] = k
    cf[MF_NEXT] = cf[MF_T0] + k * cf[F_PERIOD]
    return seq


def eq16_force_N(c: ControlParams, fs_rx_N: float, xm_m: float, xs_rx_m: float) -> float:
    """Eq. 16 with the control block's gains and clamp (`eq16`)."""
    return float(eq16(c.H, c.G_N_per_m, c.f_max_N, fs_rx_N, xm_m, xs_rx_m))


class MasterCore(PeriodicCore):
    """The master's core: its context in ``ci``/``cf`` (common/rt/kernels.py's slots, then
    ``MI_*`` / ``MF_*``), the trace rows (``trace``), the operator ``source`` asked at each tick."""

    K_SLOT, SEQ_SLOT, ROWS_SLOT, RECORD_SLOT, NEXT_SLOT = MI_K, MI_SEQ, MI_ROWS, MI_RECORD, MF_NEXT
    TRACE_COLS = len(MASTER_TRACE_COLUMNS)

    def __init__(
        self, control: ControlParams, master: MasterParams, source: OperatorSource, period_s: float,
        t0_s: float = 0.0, record: bool = True,
    ) -> None:
        self.c = control
        self.m = master
        self.source = source
        self._context(period_s, t0_s, control.master_watchdog_s, record, ROW_COLS)
        ci, cf = self.ci, self.cf
        x_int, _ = source.intention(t0_s)
        d = master.device
        ci[MI_IMPEDANCE] = int(master.hand == "impedance")
        cf[MF_XM], cf[MF_T_LAST], cf[MF_T0] = x_int, t0_s, t0_s
        cf[MF_H], cf[MF_G], cf[MF_FMAX] = control.H, control.G_N_per_m, control.f_max_N
        cf[MF_SCALE], cf[MF_OFFSET], cf[MF_DEV_X] = master.scale, master.offset_m, master.to_device(x_int)
        cf[MF_DM], cf[MF_DC], cf[MF_DKH], cf[MF_FB], cf[MF_FBV] = (d.m_kg, d.c_Ns_per_m, d.kh_N_per_m, d.fb_N,
                                                                   d.fb_v_m_per_s)

    def on_slave_state(self, msg: SlaveState, now_s: float) -> bool:
        """Take a slave packet; False (and no effect) for a stale or duplicate one, or one beyond the
        sequence window (common/wire.py: a bogus seq must not lock the real stream out)."""
        return take(self.ci, self.cf, msg.seq, msg.xs_m, msg.fs_N, now_s) == SEQ_NEW

    def tick(self, now_s: float) -> MasterState:
        x_int, v_int = self.source.intention(now_s)
        self._room()
        cf = self.cf
        seq = step(self.ci, cf, self.rows, now_s, x_int, v_int)
        return MasterState(seq, now_s, float(cf[MF_XM]), float(cf[MF_VM]))

    @property
    def xm_m(self) -> float:
        return float(self.cf[MF_XM])

    @property
    def vm_m_per_s(self) -> float:
        return float(self.cf[MF_VM])

    @property
    def fm_N(self) -> float:
        return float(self.cf[MF_FM])

    @property
    def xs_rx_m(self) -> float | None:
        """The newest slave position received (None: nothing yet)."""
        return float(self.cf[MF_XS_RX]) if self.ci[MI_HAS_XS] else None

    @property
    def fs_rx_N(self) -> float:
        return float(self.cf[MF_FS_RX])


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
