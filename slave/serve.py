"""The real-time slave's ticks, compiled: receive, the core, send, tick after tick, in one call.

In Python a slave tick cost ~60 us of CPU at 5 kHz, half of it the interpreter between the
compiled receive, the core and the compiled send (docs/realtime.md, "Where a tick's CPU goes").
Here one numba function runs the ticks themselves -- sleep to the deadline, `tick_rx` (drain,
checks, the causal queue, the wait for fates), the core's `take` for each packet due and its
`step`, `tick_tx` -- and returns to Python only when the hot loop has housekeeping due, when every
tick ran, or when a ring or a record is full. The core is slave/core.py's, the twin's: the same
compiled `take` and `step`, here called from compiled code rather than through SlaveCore.
"""

from __future__ import annotations

from common.aot import Kernels
from common.rt.kernels import SERVE_IO_SIG
from common.schemes import context as sc
from common.wire import SEQ_NEW

KERNELS = Kernels(__file__, "slave._serve_aot", {
    "serve": f"i8({SERVE_IO_SIG}, i8[::1], f8[::1], f8[::1], f8[::1], f8[:, ::1], f8, f8)",
}, depends=("slave.core", "common.rt.kernels"))
njit = KERNELS.njit()
core = KERNELS.dependency("slave.core")
rk = KERNELS.dependency("common.rt.kernels")


@njit(cache=True)
def serve(st, ft, io, rx, rxi, rxf, addr, q, hq, rrx, rw, tx, txi, txf, rtm, ci, cf, state, p, rows,
          last_s, until_s):
    """The ticks from the core's next one until run time ``until_s`` (those before ``last_s``),
    each as common/rt/periodic.py's ``tick``; a return code (common.rt.kernels.tick_begin's: on
    R_ROOM / R_ROWS Python makes room and calls again, and the tick that needed it runs then)."""
    while True:
        t = cf[core.SF_NEXT]
        r = rk.tick_begin(st, ft, io, rx, rxi, rxf, addr, q, hq, rrx, rw, rtm, t, last_s, until_s,
                          ci[core.SI_RECORD] != 0 and ci[core.SI_ROWS] >= rows.shape[0])
        if r != rk.R_TICK:
            return r
        for j in range(st[rk.P_RX_FIRST], st[rk.P_RX_ROWS]):
            row = rrx[j]  # seq, tick, sent, due, received, applied, host_late, kept, fields
            if core.take(ci, cf, int(row[0]), row[rk.RX_P:], row[3]) != SEQ_NEW:  # the core sees the delivery instant
                rk.refuse(st, row)
        seq = core.step(ci, cf, state, p, rows, t)
        silent = seq < 0  # the send policy kept the state home: the tick's seq goes out as a silent tick
        rk.tick_end(st, io, tx, txi, txf, addr, rtm, ci[core.SI_SEQ] - 1 if silent else seq, t,
                    cf[sc.Y_TX:sc.Y_TX + ci[sc.X_NF_TX]], cf[core.SF_NEXT], silent)


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
