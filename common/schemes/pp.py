"""``pp``: position-position, a PD coupling at both sides; no force sensor in the loop.

* Master: F_m = H (Kp (x_m - x_s,rx) + Bp (v_m - v_s,rx)), clamped to ``control.f_max_N``; zero
  before any slave data and while starved. The operator feels the coupling, not the environment:
  in contact the felt force (F_m / H) is Kp times the position error.
* Slave: u = sat(K (x_m,rx - x_s) + Kd (v_m,rx - v_s)) (the valve is the actuator's velocity
  source, so its proportional loop already has zero steady-state error; Kd adds damping of the
  coupling error); zero while starved.
* master -> slave: x_m, v_m; slave -> master: x_s, v_s.
* Parameters: ``control.pp.Kp_N_per_m``, ``control.pp.Bp_Ns_per_m`` (slave frame), ``control.pp.Kd_V_s_per_m``,
  and pf's ``K_V_per_m``, ``u_max_V``, ``H``, ``f_max_N``.
* Energy audit ports: the master's (F_m / H, v_m), the slave's (F_s, v_s).

Source: the classic position-error scheme (e.g. Hokayem and Spong, Automatica 2006, Sec. 2);
the gains' rule is docs/schemes.md's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from common.aot import Kernels
from common.schema import spec
from common.schemes.context import X_TAKEN, Y_PAR, Y_PORT_F, Y_PORT_V, Y_SEEN, Y_TX

_CI, _CF = "i8[::1]", "f8[::1]"
KERNELS = Kernels(__file__, "common.schemes._pp_aot", {
    "master_law": f"f8({_CI}, {_CF}, b1, f8, f8, f8)",
    "slave_law": f"f8({_CI}, {_CF}, b1, f8, f8, f8)",
})
njit = KERNELS.njit(refcounts=False)  # in-place kernels (common/aot.py)


@dataclass(frozen=True)
class PpParams:
    Kp_N_per_m: float = field(default=4.0e5, metadata=spec(ge=0, doc="master coupling stiffness (slave-frame N per m): "
                                                         "800 N/m at the Omni with H = 1e-3, scale 2"))
    Bp_Ns_per_m: float = field(default=0.0, metadata=spec(ge=0, doc="master coupling damping (slave-frame N s/m)"))
    Kd_V_s_per_m: float = field(default=0.0, metadata=spec(ge=0, doc="slave velocity-error gain (V per m/s)"))


M2S = (("xm_m", "position"), ("vm_m_per_s", "velocity"))
S2M = (("xs_m", "position"), ("vs_m_per_s", "velocity"))
LOSS_HANDLINGS = ("hold", "zero", "extrapolate", "kalman")
P_H, P_KP, P_BP, P_FMAX = range(4)
P_K, P_KD, P_UMAX = range(3)


def master_params(c) -> list[float]:
    return [c.H, c.pp.Kp_N_per_m, c.pp.Bp_Ns_per_m, c.f_max_N]


def slave_params(c) -> list[float]:
    return [c.K_V_per_m, c.pp.Kd_V_s_per_m, c.u_max_V]


@njit(cache=True, inline="always")
def clamp(v, lim):
    return lim if v > lim else (-lim if v < -lim else v)


@njit(cache=True)
def master_force(ci, cf, starved, xm_m, vm_m_per_s):
    if ci[X_TAKEN] == 0 or starved:
        return 0.0
    p = Y_PAR
    f_sl = cf[p + P_KP] * (xm_m - cf[Y_SEEN]) + cf[p + P_BP] * (vm_m_per_s - cf[Y_SEEN + 1])
    return clamp(cf[p + P_H] * f_sl, cf[p + P_FMAX])


@njit(cache=True)
def master_law(ci, cf, starved, xm_m, vm_m_per_s, fh_N):
    f = master_force(ci, cf, starved, xm_m, vm_m_per_s)
    cf[Y_TX], cf[Y_TX + 1] = xm_m, vm_m_per_s
    cf[Y_PORT_F], cf[Y_PORT_V] = f / cf[Y_PAR + P_H], vm_m_per_s
    return f


@njit(cache=True)
def slave_u(cf, starved, xcmd_m, vcmd_m_per_s, xs_m, vs_m_per_s):
    if starved:
        return 0.0
    p = Y_PAR
    return clamp(cf[p + P_K] * (xcmd_m - xs_m) + cf[p + P_KD] * (vcmd_m_per_s - vs_m_per_s), cf[p + P_UMAX])


@njit(cache=True)
def slave_law(ci, cf, starved, xs_m, vs_m_per_s, fs_N):
    u = slave_u(cf, starved, cf[Y_SEEN], cf[Y_SEEN + 1], xs_m, vs_m_per_s)
    cf[Y_TX], cf[Y_TX + 1] = xs_m, vs_m_per_s
    cf[Y_PORT_F], cf[Y_PORT_V] = fs_N, vs_m_per_s
    return u


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
