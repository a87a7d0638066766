"""The real-time master's ticks, compiled: receive, the core, send, tick after tick, in one call.

As slave/serve.py, with the operator's intention read from a table the node fills ahead of the
ticks (master/node.py `IntentionTable`: the source asked at each tick's instant, in tick order,
as the twin asks it), since the source is Python. A master driven by a device (the bridge) ticks
in Python instead: its source is the human on the device, read at the tick.
"""

from __future__ import annotations

from common.aot import Kernels
from common.rt.kernels import SERVE_IO_SIG
from common.schemes import context as sc
from common.wire import SEQ_NEW

KERNELS = Kernels(__file__, "master._serve_aot", {
    "serve": f"i8({SERVE_IO_SIG}, i8[::1], f8[::1], f8[:, ::1], f8[::1], f8[::1], i8, f8, f8)",
}, depends=("master.core", "common.rt.kernels"))
njit = KERNELS.njit()
core = KERNELS.dependency("master.core")
rk = KERNELS.dependency("common.rt.kernels")


@njit(cache=True)
def serve(st, ft, io, rx, rxi, rxf, addr, q, hq, rrx, rw, tx, txi, txf, rtm, ci, cf, rows, x_int, v_int, k0,
          last_s, until_s):
    """The ticks from the core's next one until run time ``until_s`` (those before ``last_s``),
    each as common/rt/periodic.py's ``tick``, tick k's intention at ``[k - k0]`` of ``x_int`` and
    ``v_int``; a return code (common.rt.kernels.tick_begin's, or R_PLAN: the table ran out; Python
    fills it, or makes room, and calls again, and the tick that needed it runs then)."""
    while True:
        t = cf[core.MF_NEXT]
        i = ci[core.MI_K] - k0
        if i >= x_int.shape[0] and t < last_s:
            return rk.R_PLAN
        r = rk.tick_begin(st, ft, io, rx, rxi, rxf, addr, q, hq, rrx, rw, rtm, t, last_s, until_s,
                          ci[core.MI_RECORD] != 0 and ci[core.MI_ROWS] >= rows.shape[0])
        if r != rk.R_TICK:
            return r
        for j in range(st[rk.P_RX_FIRST], st[rk.P_RX_ROWS]):
            row = rrx[j]  # seq, tick, sent, due, received, applied, host_late, kept, fields
            if core.take(ci, cf, int(row[0]), row[rk.RX_P:], row[3]) != SEQ_NEW:  # at the delivery instant
                rk.refuse(st, row)
        seq = core.step(ci, cf, rows, t, x_int[i], v_int[i])
        silent = seq < 0  # the send policy kept the state home: the tick's seq goes out as a silent tick
        rk.tick_end(st, io, tx, txi, txf, addr, rtm, ci[core.MI_SEQ] - 1 if silent else seq, t,
                    cf[sc.Y_TX:sc.Y_TX + ci[sc.X_NF_TX]], cf[core.MF_NEXT], silent)


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
