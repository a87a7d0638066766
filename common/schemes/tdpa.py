"""``tdpa``: the time-domain passivity approach on the communication two-port, over ``pf`` or ``pp``.

Each port observes its own power, split into input (energy entering the channel there) and output
(energy leaving it), and sends its cumulative input energy with every packet; the other side keeps
its own cumulative output below the input last received (a lost packet leaves it on the last value,
the conservative one), by a passivity controller acting on this tick's output:

* Master (impedance type: v_m in, force out): the scheme below gives F_m; in the slave frame
  F = F_m / H, power P = F v_m (> 0: the operator puts energy in). If the output -P T would take
  W_m = E_in,s,rx - E_out,m below 0, a damping alpha = -W / (T v_m^2) is added, F + alpha v_m,
  which brings W_m to exactly 0 (F = 0 where v_m is ~0). The device's clamp after it only lowers
  |F|, so it never undoes that.
* Slave (admittance type: F_s in, motion out): the command is a set point x_c that moves towards
  the received x_m at v_c = (x_m,rx - x_c) / T; the power out is F_s v_c, and when it would take
  W_s = E_in,m,rx - E_out,s below 0 the controller takes beta F_s off v_c (beta = -W / (T F_s^2)).
  The valve loop of the scheme below tracks x_c (and v_c, for ``pp``). The set point lags the
  master while the controller acts and catches up when energy allows: the drift closes by itself.
* Fields: the scheme below's, then the sender's cumulative input energy (J).
* Parameters: ``control.tdpa.over`` (``pf`` | ``pp``), ``control.tdpa.controller`` (false: the
  observers only, to see what the controller prevents), and the gains of the scheme below.
* The observer (``Y_OBS``, the trace's ``obs_J``): W after the controller, >= 0 at every tick with
  the controller on.

Source: J.-H. Ryu, D.-S. Kwon, B. Hannaford, "Stable teleoperation with time-domain passivity
control", IEEE T-RA 20(2), 2004; J. Artigas, J.-H. Ryu, C. Preusche, "Time domain passivity
control for position-position teleoperation architectures", Presence 19(5), 2010 (the network form:
the input energy sent with the packets).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from common.aot import Kernels
from common.schema import spec
from common.schemes.context import X_OPT, X_PC, Y_LAW, Y_OBS, Y_PAR, Y_PORT_F, Y_PORT_V, Y_SEEN, Y_TX

_CI, _CF = "i8[::1]", "f8[::1]"
KERNELS = Kernels(__file__, "common.schemes._tdpa_aot", {
    "master_law": f"f8({_CI}, {_CF}, b1, f8, f8, f8)",
    "slave_law": f"f8({_CI}, {_CF}, b1, f8, f8, f8)",
}, depends=("common.schemes.pf", "common.schemes.pp"))
njit = KERNELS.njit(refcounts=False)  # in-place kernels (common/aot.py)
pf = KERNELS.dependency("common.schemes.pf")
pp = KERNELS.dependency("common.schemes.pp")


@dataclass(frozen=True)
class TdpaParams:
    over: Literal["pf", "pp"] = field(default="pf", metadata=spec(doc="the scheme the passivity controller guards"))
    controller: bool = field(default=True, metadata=spec(doc="the passivity controllers on (false: observe only)"))


OVER_PF, OVER_PP = 0, 1
ENERGY = {"m2s": ("em_in_J", "energy"), "s2m": ("es_in_J", "energy")}  # the sender's cumulative input
LOSS_HANDLINGS = ("hold", "zero", "extrapolate", "kalman")
# own parameters after the scheme below's (which keep their offsets): the period
P_T = 8
# own state: cumulative input and output energy at this port (J), the slave's set point
T_EIN, T_EOUT, T_XC = range(3)
_TINY = 1e-12


def fields(over: str) -> tuple[tuple, tuple]:
    base = pf if over == "pf" else pp
    return base.M2S + (ENERGY["m2s"],), base.S2M + (ENERGY["s2m"],)


def _params(base: list[float], period_s: float) -> list[float]:
    return base + [0.0] * (P_T - len(base)) + [period_s]


def master_params(c, period_s: float) -> list[float]:
    return _params((pf if c.tdpa.over == "pf" else pp).master_params(c), period_s)


def slave_params(c, period_s: float) -> list[float]:
    return _params((pf if c.tdpa.over == "pf" else pp).slave_params(c), period_s)


@njit(cache=True, inline="always")
def _account(cf, power_in_W, T, e_in_rx):
    s = Y_LAW
    if power_in_W > 0.0:
        cf[s + T_EIN] += power_in_W * T
    else:
        cf[s + T_EOUT] -= power_in_W * T
    cf[Y_OBS] = e_in_rx - cf[s + T_EOUT]


@njit(cache=True)
def master_law(ci, cf, starved, xm_m, vm_m_per_s, fh_N):
    over = ci[X_OPT]
    if over == OVER_PF:
        f = pf.master_force(ci, cf, starved, xm_m)
        H, fmax, nb = cf[Y_PAR + pf.P_H], cf[Y_PAR + pf.P_FMAX], 2
    else:
        f = pp.master_force(ci, cf, starved, xm_m, vm_m_per_s)
        H, fmax, nb = cf[Y_PAR + pp.P_H], cf[Y_PAR + pp.P_FMAX], 2
    T = cf[Y_PAR + P_T]
    e_in_rx = cf[Y_SEEN + nb]
    f_sl = f / H
    p = f_sl * vm_m_per_s
    if ci[X_PC] and p < 0.0:
        w = e_in_rx - cf[Y_LAW + T_EOUT] + p * T
        if w < 0.0:
            v2 = vm_m_per_s * vm_m_per_s
            f_sl = f_sl - w / (T * v2) * vm_m_per_s if v2 > _TINY else 0.0
            f = f_sl * H
            f = fmax if f > fmax else (-fmax if f < -fmax else f)
            f_sl = f / H
    _account(cf, f_sl * vm_m_per_s, T, e_in_rx)
    cf[Y_TX], cf[Y_TX + 1], cf[Y_TX + 2] = xm_m, vm_m_per_s, cf[Y_LAW + T_EIN]
    cf[Y_PORT_F], cf[Y_PORT_V] = f_sl, vm_m_per_s
    return f


@njit(cache=True)
def slave_law(ci, cf, starved, xs_m, vs_m_per_s, fs_N):
    T = cf[Y_PAR + P_T]
    e_in_rx = cf[Y_SEEN + 2]
    x_c = cf[Y_LAW + T_XC]
    v_c = 0.0 if starved else (cf[Y_SEEN] - x_c) / T
    p = fs_N * v_c  # out of the channel, into the environment
    if ci[X_PC] and p > 0.0:
        w = e_in_rx - cf[Y_LAW + T_EOUT] - p * T
        if w < 0.0:
            f2 = fs_N * fs_N
            v_c = v_c + w / (T * f2) * fs_N if f2 > _TINY else 0.0
    x_c += v_c * T
    cf[Y_LAW + T_XC] = x_c
    _account(cf, -fs_N * v_c, T, e_in_rx)
    if ci[X_OPT] == OVER_PF:
        u = pf.slave_u(cf, starved, x_c, xs_m)
        cf[Y_TX + 1] = fs_N
    else:
        u = pp.slave_u(cf, starved, x_c, v_c, xs_m, vs_m_per_s)
        cf[Y_TX + 1] = vs_m_per_s
    cf[Y_TX], cf[Y_TX + 2] = xs_m, cf[Y_LAW + T_EIN]
    cf[Y_PORT_F], cf[Y_PORT_V] = fs_N, v_c
    return u


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
