"""The twin's commonest loop, compiled: two cores ticking in alternation, the fates planned.

`testbed.twin._run_alternating` (a channel that adds no delay, the ticks alternating master,
slave, master, ...: S1-S8 and every zero-delay per-packet model) spends three quarters of its time
in the interpreter between the compiled cores: the operator's intention, the messages, the rows'
room, the calls. Here the loop itself is compiled around the very same ``step`` and ``take`` of
master/core.py and slave/core.py, in the same order with the same floats, so a trial is the Python
loop's to the last bit (tests/test_twin_speed.py compares the traces). The operator's source stays
Python: its intentions are asked at every tick's instant, in tick order, before the loop (as the
real-time master's table does, master/node.py).
"""

from __future__ import annotations

from common.aot import Kernels
from common.schemes import context as sc

_I, _F, _R = "i8[::1]", "f8[::1]", "f8[:, ::1]"
KERNELS = Kernels(__file__, "testbed._twin_loop_aot", {
    "alternating": f"i8({_I}, {_F}, {_R}, {_F}, {_F}, {_I}, {_F}, {_F}, {_F}, {_R}, {_F}, {_F}, {_F}, {_F})",
}, depends=("master.core", "slave.core"))
njit = KERNELS.njit(refcounts=False)  # in-place kernels (common/aot.py)
mcore = KERNELS.dependency("master.core")
score = KERNELS.dependency("slave.core")


@njit(cache=True)
def alternating(mci, mcf, mrows, x_int, v_int, sci, scf, state, p, srows, tm, td_m, ts, td_s):
    """Tick i: the master's step at ``tm[i]``, its state to the slave at ``td_m[i]`` (NaN: lost),
    the slave's step at ``ts[i]``, its state to the master at ``td_s[i]``; then the master's last
    tick when it has one more. The deliveries each way, packed as m2s * 2^32 + s2m. The rows must
    have room for every tick (``PeriodicCore.reserve``)."""
    # The loop is a kernel of its own: a build compiles an exported entry with numba's reference
    # counts, and each of the loop's payload slices would be counted up and down (common/aot.py).
    return _ticks_in_turn(mci, mcf, mrows, x_int, v_int, sci, scf, state, p, srows, tm, td_m, ts, td_s)


@njit(cache=True)
def _ticks_in_turn(mci, mcf, mrows, x_int, v_int, sci, scf, state, p, srows, tm, td_m, ts, td_s):
    n_m = n_s = 0
    for i in range(ts.shape[0]):
        seq = mcore.step(mci, mcf, mrows, tm[i], x_int[i], v_int[i])
        d = td_m[i]
        if d == d:  # delivered, at its offer instant
            score.take(sci, scf, seq, mcf[sc.Y_TX:sc.Y_TX + sc.NPAY], d)
            n_m += 1
        sseq = score.step(sci, scf, state, p, srows, ts[i])
        d = td_s[i]
        if d == d:
            mcore.take(mci, mcf, sseq, scf[sc.Y_TX:sc.Y_TX + sc.NPAY], d)
            n_s += 1
    k = ts.shape[0]
    if tm.shape[0] > k:  # the master's last tick; the slave's falls past the end
        seq = mcore.step(mci, mcf, mrows, tm[k], x_int[k], v_int[k])
        d = td_m[k]
        if d == d:
            score.take(sci, scf, seq, mcf[sc.Y_TX:sc.Y_TX + sc.NPAY], d)
            n_m += 1
    return (n_m << 32) + n_s


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
