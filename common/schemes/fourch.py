"""``4ch``: Lawrence's four-channel architecture, for a force-display master and a valve-driven slave.

Lawrence (IEEE T-RA 9(5), 1993) sends velocity and force both ways: the master's force is
F_cm = C_m v_m + C_4 v_s,rx - C_6 F_h + C_2 F_e,rx, the slave's F_cs = -C_s v_s + C_1 v_m,rx +
C_3 F_h,rx - C_5 F_e, and at zero delay it is transparent when C_1 = Z_s + C_s, C_4 = -(Z_m + C_m),
C_2 = 1 + C_6, C_3 = 1 + C_5. Here the position channels are this project's (the slave's valve
loop of pf, the master's position coupling of pf), and the force channels Lawrence's, in the slave
frame (forces at the master divided by H):

* Master: F_m,sl = C_2 F_e,rx + Kc (x_m - x_s,rx) + Bc (v_m - v_s,rx) - C_6 F_h; the device renders
  F_m = H F_m,sl clamped to ``control.f_max_N`` (zero before any slave data and while starved).
  F_h is the operator's force on the device: with the rigid hand the force it holds against, the
  F_m rendered at the tick before; with the Eq. 2 hand model its spring and damper.
* Slave: u = sat(K (x_m,rx - x_s) + Kv (v_m,rx - v_s) + Kf (C_3 F_h,rx - (1 + C_5) F_e)): the
  force channel drives the valve by the force error (the valve is the actuator's flow source, so a
  force command becomes a flow); zero while starved.
* master -> slave: x_m, v_m, F_h (slave frame); slave -> master: x_s, v_s, F_e (= F_s). Three fields:
  the real-time testbed needs ``traffic.payload_B`` >= 56.
* Defaults: the transparent set with C_5 = C_6 = 0 (C_2 = C_3 = 1); Kc = G / H (pf's coupling);
  Kf by the zero-delay, zero-loss rule of docs/schemes.md.
* Energy audit ports: the master's (F_m / H, v_m), the slave's (F_s, v_s).

Source: D. A. Lawrence, "Stability and transparency in bilateral teleoperation", IEEE Trans.
Robotics and Automation 9(5), 1993; K. Hashtrudi-Zaad and S. E. Salcudean, "Transparency in
time-delayed systems and the effect of local force feedback", IEEE T-RA 18(1), 2002 (C_5, C_6).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from common.aot import Kernels
from common.schema import spec
from common.schemes.context import X_TAKEN, Y_PAR, Y_PORT_F, Y_PORT_V, Y_SEEN, Y_TX

_CI, _CF = "i8[::1]", "f8[::1]"
KERNELS = Kernels(__file__, "common.schemes._fourch_aot", {
    "master_law": f"f8({_CI}, {_CF}, b1, f8, f8, f8)",
    "slave_law": f"f8({_CI}, {_CF}, b1, f8, f8, f8)",
})
njit = KERNELS.njit(refcounts=False)  # in-place kernels (common/aot.py)


@dataclass(frozen=True)
class FourChParams:
    C2: float = field(default=1.0, metadata=spec(doc="environment force fed to the master (1 + C6: transparent)"))
    C3: float = field(default=1.0, metadata=spec(doc="operator force fed to the slave (1 + C5: transparent)"))
    C5: float = field(default=0.0, metadata=spec(doc="the slave's local force feedback"))
    C6: float = field(default=0.0, metadata=spec(doc="the master's local force feedback"))
    Kc_N_per_m: float = field(default=1500.0, metadata=spec(
        ge=0, doc="master position coupling (slave frame; pf's G / H)"))
    Bc_Ns_per_m: float = field(default=0.0, metadata=spec(ge=0, doc="master velocity coupling (slave frame)"))
    Kv_V_s_per_m: float = field(default=0.0, metadata=spec(ge=0, doc="slave velocity-error gain"))
    Kf_V_per_N: float = field(default=2e-4, metadata=spec(ge=0, doc="slave force-error gain (valve V per N)"))


M2S = (("xm_m", "position"), ("vm_m_per_s", "velocity"), ("fh_N", "force"))
S2M = (("xs_m", "position"), ("vs_m_per_s", "velocity"), ("fs_N", "force"))
LOSS_HANDLINGS = ("hold", "zero", "extrapolate", "kalman")
P_H, P_FMAX, P_C2, P_C6, P_KC, P_BC = range(6)
P_K, P_UMAX, P_KV, P_KF, P_C3, P_C5 = range(6)


def master_params(c) -> list[float]:
    p = c.fourch
    return [c.H, c.f_max_N, p.C2, p.C6, p.Kc_N_per_m, p.Bc_Ns_per_m]


def slave_params(c) -> list[float]:
    p = c.fourch
    return [c.K_V_per_m, c.u_max_V, p.Kv_V_s_per_m, p.Kf_V_per_N, p.C3, p.C5]


@njit(cache=True, inline="always")
def clamp(v, lim):
    return lim if v > lim else (-lim if v < -lim else v)


@njit(cache=True)
def master_law(ci, cf, starved, xm_m, vm_m_per_s, fh_N):
    p = Y_PAR
    H = cf[p + P_H]
    fh_sl = fh_N / H
    cf[Y_TX], cf[Y_TX + 1], cf[Y_TX + 2] = xm_m, vm_m_per_s, fh_sl
    f = 0.0
    if ci[X_TAKEN] > 0 and not starved:
        f_sl = (cf[p + P_C2] * cf[Y_SEEN + 2] + cf[p + P_KC] * (xm_m - cf[Y_SEEN])
                + cf[p + P_BC] * (vm_m_per_s - cf[Y_SEEN + 1]) - cf[p + P_C6] * fh_sl)
        f = clamp(H * f_sl, cf[p + P_FMAX])
    cf[Y_PORT_F], cf[Y_PORT_V] = f / H, vm_m_per_s
    return f


@njit(cache=True)
def slave_law(ci, cf, starved, xs_m, vs_m_per_s, fs_N):
    p = Y_PAR
    cf[Y_TX], cf[Y_TX + 1], cf[Y_TX + 2] = xs_m, vs_m_per_s, fs_N
    cf[Y_PORT_F], cf[Y_PORT_V] = fs_N, vs_m_per_s
    if starved:
        return 0.0
    u = (cf[p + P_K] * (cf[Y_SEEN] - xs_m) + cf[p + P_KV] * (cf[Y_SEEN + 1] - vs_m_per_s)
         + cf[p + P_KF] * (cf[p + P_C3] * cf[Y_SEEN + 2] - (1.0 + cf[p + P_C5]) * fs_N))
    return clamp(u, cf[p + P_UMAX])


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
