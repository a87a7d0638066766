"""``wave``: wave variables (Niemeyer and Slotine), in the slave frame, with wave impedance b.

The master sends u_m = (b v_m + F_m,sl) / sqrt(2b) and decodes the slave's wave w into its force;
the slave decodes u into a velocity command and sends w_s = (b v_sd - F_s) / sqrt(2b):

* Master: y = the received w, through a first-order filter (``filter_Hz``; 0: none);
  F_m,sl = b v_m - sqrt(2b) y; u_m = sqrt(2b) v_m - y; the device renders F_m = H F_m,sl, clamped
  to ``control.f_max_N`` (zero before any slave wave and while starved; the wave is computed anyway:
  the channel's port is the wave's, the clamp is the device's).
* Slave: y = the received u, filtered the same way; v_sd = (sqrt(2b) y - F_s) / b;
  w_s = y - sqrt(2 / b) F_s; the slave tracks x_sd, the integral of v_sd, with pf's valve loop
  u = sat(K (x_sd - x_s)) (zero while starved, and x_sd restarts at x_s). A bounded drift
  correction moves x_sd towards the received x_m by at most ``drift_max_m_per_s``
  (``drift_gain_per_s`` times the gap; 0: off): it acts on the slave's set point, outside the wave
  two-port, so it does not enter the channel's energy. Without it every lost or zeroed wave is
  motion the slave never makes, and the position drifts away for good.
* master -> slave: u_m (the wave, sqrt(W)), x_m (m, for the drift correction); slave -> master:
  w_s, x_s.
* Loss: ``zero`` (a missing wave carries no energy) and ``passive`` keep the channel passive;
  ``hold`` repeats a wave and can make the channel generate energy (docs/schemes.md). ``passive``
  limits the filter's output so that the energy it lets out (T y^2 / 2 a tick) never exceeds the
  energy of the waves that arrived (T w^2 / 2 each): a held wave is used only while there is
  energy for it.
* Energy audit ports: the master's (F_m,sl, v_m), the slave's (F_s, v_sd); the power in at the
  master minus the power out at the slave is (u_m^2 - y_m^2)/2 - (y_s^2 - w_s^2)/2.

Source: G. Niemeyer and J.-J. E. Slotine, "Stable adaptive teleoperation", IEEE J. Oceanic
Engineering 16(1), 1991, and "Telemanipulation with time delays", IJRR 23(9), 2004 (the filter and
the drift correction); passive reconstruction after C. Secchi, S. Stramigioli, C. Fantuzzi,
"Position drift compensation in port-Hamiltonian based telemanipulation", IROS 2006.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from common.aot import Kernels
from common.schema import spec
from common.schemes.context import (
    L_PASSIVE,
    X_LOSS,
    X_MISSING,
    X_TAKEN,
    Y_LAW,
    Y_OBS,
    Y_PAR,
    Y_PORT_F,
    Y_PORT_V,
    Y_RX,
    Y_SEEN,
    Y_TX,
)

_CI, _CF = "i8[::1]", "f8[::1]"
KERNELS = Kernels(__file__, "common.schemes._wave_aot", {
    "master_law": f"f8({_CI}, {_CF}, b1, f8, f8, f8)",
    "slave_law": f"f8({_CI}, {_CF}, b1, f8, f8, f8)",
})
njit = KERNELS.njit(refcounts=False)  # in-place kernels (common/aot.py)


@dataclass(frozen=True)
class WaveParams:
    b_Ns_per_m: float = field(default=2.0e3, metadata=spec(gt=0, doc="wave impedance (slave frame, N s/m)"))
    filter_Hz: float = field(default=100.0, metadata=spec(ge=0, doc="first-order filter on received waves (0: none)"))
    drift_gain_per_s: float = field(default=50.0, metadata=spec(
        ge=0, doc="slave set point pulled to x_m,rx at this rate (0: off)"))
    drift_max_m_per_s: float = field(default=0.2, metadata=spec(ge=0, doc="bound on the drift correction's speed"))


M2S = (("um_sqrtW", "wave"), ("xm_m", "position"))
S2M = (("ws_sqrtW", "wave"), ("xs_m", "position"))
LOSS_HANDLINGS = ("hold", "zero", "passive")
# parameters: both sides
P_B, P_A, P_T, P_H, P_FMAX, P_K, P_UMAX, P_DRIFT, P_DRIFT_MAX = range(9)
# own state: the filter's output, the passive reserve (J), the slave's set point x_sd
W_Y, W_RESERVE, W_XSD = range(3)


def _common(c, period_s: float) -> list[float]:
    w = c.wave
    a = math.exp(-2.0 * math.pi * w.filter_Hz * period_s) if w.filter_Hz > 0 else 0.0
    return [w.b_Ns_per_m, a, period_s, c.H, c.f_max_N, c.K_V_per_m, c.u_max_V, w.drift_gain_per_s,
            w.drift_max_m_per_s]


def master_params(c, period_s: float) -> list[float]:
    return _common(c, period_s)


def slave_params(c, period_s: float) -> list[float]:
    return _common(c, period_s)


@njit(cache=True, inline="always")
def clamp(v, lim):
    return lim if v > lim else (-lim if v < -lim else v)


@njit(cache=True)
def received_wave(ci, cf):
    """The wave the law uses this tick: the seen one (after the loss handling) through the filter;
    under ``passive`` limited so that the filter never lets out more energy than arrived. The
    balance (arrived minus let out) is the side's observer, under every loss handling."""
    p, s = Y_PAR, Y_LAW
    a, T = cf[p + P_A], cf[p + P_T]
    y = a * cf[s + W_Y] + (1.0 - a) * cf[Y_SEEN]
    reserve = cf[s + W_RESERVE]
    if ci[X_MISSING] == 0 and ci[X_TAKEN] > 0:
        reserve += 0.5 * T * cf[Y_RX] * cf[Y_RX]
    out = 0.5 * T * y * y
    if out > reserve and ci[X_LOSS] == L_PASSIVE:
        y = math.copysign(math.sqrt(2.0 * reserve / T), y)
        out = reserve
    cf[s + W_RESERVE] = reserve - out
    cf[Y_OBS] = reserve - out  # < 0: this side let out more wave energy than arrived (a held wave)
    cf[s + W_Y] = y
    return y


@njit(cache=True)
def master_law(ci, cf, starved, xm_m, vm_m_per_s, fh_N):
    p = Y_PAR
    b = cf[p + P_B]
    s2b = math.sqrt(2.0 * b)
    y = received_wave(ci, cf)
    f_sl = b * vm_m_per_s - s2b * y
    cf[Y_TX], cf[Y_TX + 1] = s2b * vm_m_per_s - y, xm_m
    cf[Y_PORT_F], cf[Y_PORT_V] = f_sl, vm_m_per_s
    if ci[X_TAKEN] == 0 or starved:
        return 0.0
    return clamp(cf[p + P_H] * f_sl, cf[p + P_FMAX])


@njit(cache=True)
def slave_law(ci, cf, starved, xs_m, vs_m_per_s, fs_N):
    p, s = Y_PAR, Y_LAW
    b, T = cf[p + P_B], cf[p + P_T]
    s2b = math.sqrt(2.0 * b)
    y = received_wave(ci, cf)
    v_sd = (s2b * y - fs_N) / b
    cf[Y_TX], cf[Y_TX + 1] = y - s2b / b * fs_N, xs_m
    cf[Y_PORT_F], cf[Y_PORT_V] = fs_N, v_sd
    if starved:
        cf[s + W_XSD] = xs_m
        return 0.0
    x_sd = cf[s + W_XSD] + v_sd * T
    if cf[p + P_DRIFT] > 0.0 and ci[X_TAKEN] > 0:
        x_sd += T * clamp(cf[p + P_DRIFT] * (cf[Y_SEEN + 1] - x_sd), cf[p + P_DRIFT_MAX])
    cf[s + W_XSD] = x_sd
    return clamp(cf[p + P_K] * (x_sd - xs_m), cf[p + P_UMAX])


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
