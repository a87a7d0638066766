"""The Fig. 7 script's intentions at many instants in one compiled call (master/operator.py
``ScriptedTask.intentions``).

A 10 s trial asks the operator 10 000 times; one Python call each was a fifth of the twin's trial
(testbed/twin.py) and of the real-time master's set-up. The cycles (their starts, lengths and
turning points: the operator's random draws) stay Python's; only the raised cosine is here, in
``ScriptedTask.intention``'s very operations and order (no fastmath: numba calls the same libm
cos and sin as Python), so every float is the per-instant call's (tests/test_master.py).
"""

from __future__ import annotations

import math

from common.aot import Kernels

_F = "f8[::1]"
KERNELS = Kernels(__file__, "master._strokes_aot", {
    "raised_cosine": f"void({_F}, {_F}, {_F}, {_F}, {_F}, f8, f8, {_F}, {_F})",
})
njit = KERNELS.njit()


@njit(cache=True)
def raised_cosine(t_s, starts, ends, omegas, amps, home_m, hold_s, x_m, v_m_per_s):
    """(x, v) at the instants ``t_s`` (ascending) into ``x_m``, ``v_m_per_s``: ``home_m`` at rest
    before ``hold_s``, then cycle i (``starts[i] <= t < ends[i]``) the raised cosine of
    ``omegas[i]`` and ``amps[i]``. The cycles cover every instant from ``hold_s`` on."""
    i = 0
    for k in range(t_s.shape[0]):
        t = t_s[k]
        if t < hold_s:
            x_m[k], v_m_per_s[k] = home_m, 0.0
            continue
        while t >= ends[i]:
            i += 1
        amp, w = amps[i], omegas[i]
        ph = w * (t - starts[i])
        x_m[k] = home_m + 0.5 * amp * (1.0 - math.cos(ph))
        v_m_per_s[k] = 0.5 * amp * w * math.sin(ph)


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
