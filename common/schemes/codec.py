"""What a sender puts on the air: every tick (``every_tick``), or the perceptual deadband.

The deadband of the haptic codecs (Hinterseer, Chaudhari, Steinbach et al., IEEE Trans. Signal
Processing 56(2), 2008; the kinesthetic codecs of IEEE 1918.1.1): a tick's state goes out only
when one of its fields moved from the value last sent by more than its threshold,
``k |last| + floor`` (Weber's law, fraction ``control.deadband.k``), and the receiver holds or
predicts in between (its loss handling: common/schemes/fill.py). Which floor a field gets follows
its kind. A position has no perceptual zero (its distance from the cap end means nothing to the
hand), so positions move on their floor alone; forces, velocities and waves on Weber's fraction
plus a floor (a value near zero would otherwise send at every tick); energies never send on their
own (TDPA's cumulative energy travels with whatever goes out, which is conservative).

A heartbeat: at least one state every ``control.deadband.max_silence_s`` (by default half the
receivers' watchdog, 50 ms), since a still signal must not look like a dead link to the peer's
watchdog, which would then zero the force or null the valve.

A state that stays home keeps its sequence number: seq is the tick's index, so a gap in the seqs
the receiver takes is the ticks the codec kept silent (and the channel lost).
"""

from __future__ import annotations

from common.aot import Kernels
from common.schemes.context import (
    K_ENERGY,
    K_POS,
    X_KIND_TX,
    X_NF_TX,
    X_QUIET,
    X_QUIET_MAX,
    X_SENT,
    X_SUPPRESSED,
    Y_DB,
    Y_DB_FLOOR,
    Y_DB_K,
    Y_TX,
)

KERNELS = Kernels(__file__, "common.schemes._codec_aot", {"deadband": "b1(i8[::1], f8[::1])"})
njit = KERNELS.njit(refcounts=False)  # in-place kernels (common/aot.py)


@njit(cache=True)
def deadband(ci, cf):
    """Whether this tick's payload (Y_TX) goes out; the values last sent follow it when it does."""
    # the first state always goes out, and one at least every X_QUIET_MAX ticks (the peer's
    # watchdog would otherwise take a still signal for a dead link)
    send = ci[X_SENT] == 0 or ci[X_QUIET] >= ci[X_QUIET_MAX]
    k = cf[Y_DB_K]
    n = ci[X_NF_TX]
    for i in range(n):
        kind = ci[X_KIND_TX + i]
        if kind == K_ENERGY:
            continue
        last = cf[Y_DB + i]
        lim = cf[Y_DB_FLOOR + i] + (0.0 if kind == K_POS else k * abs(last))
        if abs(cf[Y_TX + i] - last) > lim:
            send = True
            break
    if send:
        for i in range(n):
            cf[Y_DB + i] = cf[Y_TX + i]
        ci[X_SENT] += 1
        ci[X_QUIET] = 0
    else:
        ci[X_SUPPRESSED] += 1
        ci[X_QUIET] += 1
    return send


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
