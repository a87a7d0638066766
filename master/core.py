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
from common.layout import Layout
from common.messages import MasterState, SlaveState
from common.peer import PeriodicCore
from common.rt import kernels as _rk
from common.schemes import context as sc
from common.schemes import pf as _pf
from common.schemes.setup import configure
from common.wire import SEQ_NEW
from master.device import MasterParams
from master.operator import OperatorSource

MASTER_TRACE_COLUMNS = ("t_s", "xm_m", "vm_m_per_s", "fm_N", "xs_rx_m", "fs_rx_N", "s2m_rx", "watchdog",
                        "fport_N", "vport_m_per_s", "obs_J")
# A row also keeps the operator's intention of its tick (operator.csv), past the trace's columns.
ROW_COLS = len(MASTER_TRACE_COLUMNS) + 2
R_XINT, R_VINT = len(MASTER_TRACE_COLUMNS), len(MASTER_TRACE_COLUMNS) + 1

# The core's tick and take are compiled: the twin calls them through MasterCore, the real-time
# master from its compiled ticks (master/serve.py), so both run this one implementation. The
# operator's intention comes in as an argument: the source stays Python (a script, a replay, a
# device over the bridge). The control law is the scheme's (common/schemes/), dispatched here.
_CI, _CF = "i8[::1]", "f8[::1]"
KERNELS = Kernels(__file__, "master._core_aot", {
    "take": f"i8({_CI}, {_CF}, i8, f8[::1], f8)",
    "step": f"i8({_CI}, {_CF}, f8[:, ::1], f8, f8, f8)",
    "hand_step": "UniTuple(f8, 2)(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8)",
}, depends=("common.rt.kernels", "common.schemes.fill", "common.schemes.laws",
            "common.schemes.codec"))
njit = KERNELS.njit(refcounts=False)  # in-place kernels (common/aot.py)
rk = KERNELS.dependency("common.rt.kernels")
fill = KERNELS.dependency("common.schemes.fill")
laws = KERNELS.dependency("common.schemes.laws")
codec = KERNELS.dependency("common.schemes.codec")
eq16 = _pf.eq16

# The core's own context after the peer's slots (common.rt.kernels.core_state), before the
# scheme's (common/schemes/context.py): ints, then floats.
_mi = Layout(_rk.PEER_I)
MI_K, MI_SEQ, MI_ROWS, MI_RECORD, MI_IMPEDANCE = (_mi.field() for _ in range(5))
_mi.end(_rk.PEER_I + sc.ROLE_I, "the master's own ci")
_mf = Layout(_rk.PEER_F)
(MF_XM, MF_VM, MF_FM, MF_T_LAST, MF_T0, MF_SCALE, MF_OFFSET, MF_DEV_X, MF_DEV_V, MF_DM, MF_DC, MF_DKH, MF_FB,
 MF_FBV, MF_FH, MF_NEXT) = (_mf.field() for _ in range(16))
_mf.end(_rk.PEER_F + sc.ROLE_F, "the master's own cf")
F_PERIOD = _rk.F_PERIOD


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
def take(ci, cf, seq, pay, now_s):
    """A packet of the peer's (its seq and payload fields) delivered at ``now_s``: its verdict
    (common/schemes/laws.py; SEQ_NEW: taken)."""
    return laws.take(ci, cf, seq, pay, now_s)


@njit(cache=True)
def step(ci, cf, rows, now_s, x_int, v_int):
    """The tick at ``now_s`` with the operator's intention (x_int, v_int; slave frame): the device
    moved to ``now_s`` under the force rendered since the last tick (rigid: it is the intention),
    what the law sees of the slave (the loss handling: common/schemes/fill.py), F_m from the
    scheme's law (0 before any slave data, or when starved), the trace row (into ``rows`` when
    recording: the caller leaves room). The seq of the state it sends (its fields in Y_TX), -1 when
    the send policy keeps it home (common/schemes/codec.py)."""
    if ci[MI_IMPEDANCE]:
        scale, offset = cf[MF_SCALE], cf[MF_OFFSET]
        x, v = hand_step(cf[MF_DEV_X], cf[MF_DEV_V], now_s - cf[MF_T_LAST], (x_int - offset) / scale,
                         v_int / scale, cf[MF_FM], cf[MF_DM], cf[MF_DC], cf[MF_DKH], cf[MF_FB], cf[MF_FBV])
        cf[MF_DEV_X], cf[MF_DEV_V] = x, v
        xm_m, vm_m_per_s = offset + scale * x, v * scale
        # the hand's force on the device (Eq. 2's spring and damper): what a four-channel master sends
        cf[MF_FH] = cf[MF_DKH] * ((x_int - offset) / scale - x) + cf[MF_DC] * (v_int / scale - v)
    else:
        xm_m, vm_m_per_s = x_int, v_int
        cf[MF_FH] = cf[MF_FM]  # a rigid hand holds against whatever the device rendered
    cf[MF_XM], cf[MF_VM], cf[MF_T_LAST] = xm_m, vm_m_per_s, now_s
    starved, new = rk.peer_at_tick(ci, cf, now_s)
    fill.fill(ci, cf, new)
    f = laws.master(ci, cf, starved, xm_m, vm_m_per_s, cf[MF_FH])
    cf[MF_FM] = f
    if ci[MI_RECORD]:
        r = rows[ci[MI_ROWS]]
        r[0], r[1], r[2], r[3] = now_s, xm_m, vm_m_per_s, f
        r[4], r[5] = cf[sc.Y_SEEN] if ci[sc.X_TAKEN] else np.nan, cf[sc.Y_SEEN + 1]
        r[6], r[7] = new, 1.0 if starved else 0.0
        r[8], r[9], r[10] = cf[sc.Y_PORT_F], cf[sc.Y_PORT_V], cf[sc.Y_OBS]
        r[R_XINT], r[R_VINT] = x_int, v_int
        ci[MI_ROWS] += 1
    seq = ci[MI_SEQ]  # the tick's index: a state the codec keeps home leaves a gap in the seqs sent
    ci[MI_SEQ] = seq + 1
    k = ci[MI_K] + 1
    ci[MI_K] = k
    cf[MF_NEXT] = cf[MF_T0] + k * cf[F_PERIOD]
    if ci[sc.X_SEND] == sc.D_DEADBAND and not codec.deadband(ci, cf):
        return -1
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
        configure(ci, cf, control, "master", period_s)
        self._ntx = int(ci[sc.X_NF_TX])
        ci[MI_IMPEDANCE] = int(master.hand == "impedance")
        cf[MF_XM], cf[MF_T_LAST], cf[MF_T0] = x_int, t0_s, t0_s
        cf[MF_SCALE], cf[MF_OFFSET], cf[MF_DEV_X] = master.scale, master.offset_m, master.to_device(x_int)
        cf[MF_DM], cf[MF_DC], cf[MF_DKH], cf[MF_FB], cf[MF_FBV] = (d.m_kg, d.c_Ns_per_m, d.kh_N_per_m, d.fb_N,
                                                                   d.fb_v_m_per_s)

    def on_slave_state(self, msg: SlaveState, now_s: float) -> bool:
        """Take a slave packet; False (and no effect) for a stale or duplicate one, or one beyond the
        sequence window (common/wire.py: a bogus seq must not lock the real stream out)."""
        return take(self.ci, self.cf, msg.seq, np.asarray(msg.pay, dtype=np.float64), now_s) == SEQ_NEW

    def tick(self, now_s: float) -> MasterState | None:
        """The tick at ``now_s``; the state it sends (None: the send policy keeps it home)."""
        x_int, v_int = self.source.intention(now_s)
        self._room()
        cf = self.cf
        seq = step(self.ci, cf, self.rows, now_s, x_int, v_int)
        return None if seq < 0 else MasterState(seq, now_s, *cf[sc.Y_TX:sc.Y_TX + self._ntx].tolist())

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
        """The newest slave packet's first field (pf: x_s; None: nothing yet)."""
        return float(self.cf[sc.Y_RX]) if self.ci[sc.X_TAKEN] else None

    @property
    def fs_rx_N(self) -> float:
        """The newest slave packet's second field (pf: F_s)."""
        return float(self.cf[sc.Y_RX + 1])


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
