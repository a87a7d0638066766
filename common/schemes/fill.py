"""What a receiver does with a payload: take it when it is new, fill the ticks that got none.

``take`` keeps the newest packet's values and the previous ones (for extrapolation). ``fill``, at
each tick, writes what the law sees (``Y_SEEN``) from them under the run's loss handling:

* ``hold``: the newest values (the paper's zero-order hold);
* ``zero``: an effort or a wave that did not arrive is 0 (a missing force is no force, a missing
  wave carries no energy: the passive choice for waves); positions and energies hold, since a
  position of 0 m is a command to the cap end, not an absence, and a cumulative energy only grows;
* ``extrapolate``: each field continued along the line through the two newest samples, one sender
  tick per receiver tick, for at most ``control.loss.extrapolate_cap_ticks`` ticks (then it holds:
  a line continued through a long burst runs away);
* ``kalman``: a constant-velocity Kalman filter per field (measurement noise 1, process noise the
  tracking index squared: with that ratio fixed the gain depends only on when samples came, so one
  covariance serves every field); it predicts every tick and corrects on each new sample;
* ``passive``: hold here; the wave scheme limits what a held wave may emit to the energy the waves
  that did arrive brought (common/schemes/wave.py), so the channel generates none.

Energies (TDPA) always hold: the last cumulative value received is the conservative one.
"""

from __future__ import annotations

from common.aot import Kernels
from common.schemes.context import (
    K_ENERGY,
    K_POS,
    L_EXTRAPOLATE,
    L_KALMAN,
    L_ZERO,
    X_KIND,
    X_LOSS,
    X_MISSING,
    X_NF_RX,
    X_TAKEN,
    Y_KF,
    Y_KF_Q,
    Y_KP,
    Y_LOSS_CAP,
    Y_RX,
    Y_RX_PREV,
    Y_RX_PREV_SEQ,
    Y_RX_SEQ,
    Y_SEEN,
)

_CI, _CF = "i8[::1]", "f8[::1]"
KERNELS = Kernels(__file__, "common.schemes._fill_aot", {
    "take": f"void({_CI}, {_CF}, i8, f8[::1])",
    "fill": f"void({_CI}, {_CF}, i8)",
})
njit = KERNELS.njit(refcounts=False)  # in-place kernels (common/aot.py)


@njit(cache=True)
def take(ci, cf, seq, pay):
    """A new packet's values (``pay``, the received fields) become the newest; the newest the one
    before."""
    for i in range(ci[X_NF_RX]):
        cf[Y_RX_PREV + i] = cf[Y_RX + i]
        cf[Y_RX + i] = pay[i]
    cf[Y_RX_PREV_SEQ] = cf[Y_RX_SEQ]
    cf[Y_RX_SEQ] = seq
    ci[X_TAKEN] += 1


@njit(cache=True)
def _kalman(ci, cf, fresh):
    """One tick of the constant-velocity filter (time in ticks): predict, then correct when fresh."""
    p00, p01, p11 = cf[Y_KP], cf[Y_KP + 1], cf[Y_KP + 2]
    q = cf[Y_KF_Q]
    # predict: x = F x, P = F P F' + Q (white acceleration, one tick)
    p00, p01, p11 = p00 + 2.0 * p01 + p11 + 0.25 * q, p01 + p11 + 0.5 * q, p11 + q
    g0 = g1 = 0.0
    if fresh:
        s = p00 + 1.0
        g0, g1 = p00 / s, p01 / s
        p00, p01, p11 = (1.0 - g0) * p00, (1.0 - g0) * p01, p11 - g1 * p01
    cf[Y_KP], cf[Y_KP + 1], cf[Y_KP + 2] = p00, p01, p11
    for i in range(ci[X_NF_RX]):
        o = Y_KF + 2 * i
        y, r = cf[o] + cf[o + 1], cf[o + 1]
        if ci[X_KIND + i] == K_ENERGY:
            y, r = cf[Y_RX + i], 0.0
        elif fresh:
            e = cf[Y_RX + i] - y
            y, r = y + g0 * e, r + g1 * e
        cf[o], cf[o + 1] = y, r
        cf[Y_SEEN + i] = y


@njit(cache=True)
def fill(ci, cf, new):
    """What the law sees at this tick, ``new`` packets taken since the last one (see above)."""
    fresh = new > 0
    missing = 0 if fresh else ci[X_MISSING] + 1
    ci[X_MISSING] = missing
    n = ci[X_NF_RX]
    loss = ci[X_LOSS]
    if ci[X_TAKEN] == 0:  # nothing yet: the core's initial values (the slave holds where it is)
        for i in range(n):
            cf[Y_SEEN + i] = cf[Y_RX + i]
        return
    if loss == L_KALMAN:
        if ci[X_TAKEN] == 1 and fresh:  # the first sample starts the filter at rest on it
            for i in range(n):
                cf[Y_KF + 2 * i], cf[Y_KF + 2 * i + 1] = cf[Y_RX + i], 0.0
            cf[Y_KP], cf[Y_KP + 1], cf[Y_KP + 2] = 1.0, 0.0, 1.0
            for i in range(n):
                cf[Y_SEEN + i] = cf[Y_RX + i]
            return
        _kalman(ci, cf, fresh)
        return
    for i in range(n):
        y = cf[Y_RX + i]
        kind = ci[X_KIND + i]
        if missing and kind != K_ENERGY:
            if loss == L_ZERO and kind != K_POS:
                y = 0.0
            elif loss == L_EXTRAPOLATE and ci[X_TAKEN] > 1:
                gap = cf[Y_RX_SEQ] - cf[Y_RX_PREV_SEQ]
                steps = min(float(missing), cf[Y_LOSS_CAP])
                y += (y - cf[Y_RX_PREV + i]) / gap * steps
        cf[Y_SEEN + i] = y


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
