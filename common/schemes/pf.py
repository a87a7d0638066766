"""``pf``: position-force, the paper's scheme (Eqs. 15-16).

* Master: F_m = H F_s,rx + G (x_m - x_s,rx), clamped to the device's peak ``control.f_max_N``
  (Eq. 16); zero before any slave data and while starved (the watchdog).
* Slave: u = sat(K (x_m,rx - x_s)) at the valve's rating ``control.u_max_V`` (Eq. 15); zero
  (valve at null: the piston holds) while starved.
* master -> slave: x_m (m, slave frame), v_m (m/s); slave -> master: x_s (m), F_s (N). Wire v3's
  layout: the first two payload fields.
* Parameters: ``control.K_V_per_m``, ``u_max_V``, ``H``, ``G_N_per_m``, ``f_max_N`` (docs/tuning.md).
* Energy audit ports: the master's (F_m / H, v_m), the slave's (F_s, v_s).

Source: the paper, Eqs. 15 and 16.
"""

from __future__ import annotations

from common.aot import Kernels
from common.schemes.context import X_TAKEN, Y_PAR, Y_PORT_F, Y_PORT_V, Y_SEEN, Y_TX

_CI, _CF = "i8[::1]", "f8[::1]"
KERNELS = Kernels(__file__, "common.schemes._pf_aot", {
    "eq16": "f8(f8, f8, f8, f8, f8, f8)",
    "master_law": f"f8({_CI}, {_CF}, b1, f8, f8, f8)",
    "slave_law": f"f8({_CI}, {_CF}, b1, f8, f8, f8)",
})
njit = KERNELS.njit(refcounts=False)  # in-place kernels (common/aot.py)

M2S = (("xm_m", "position"), ("vm_m_per_s", "velocity"))
S2M = (("xs_m", "position"), ("fs_N", "force"))
LOSS_HANDLINGS = ("hold", "zero", "extrapolate", "kalman")
# the master's parameters (Y_PAR + ...), then the slave's (its own context, the same offsets)
P_H, P_G, P_FMAX = range(3)
P_K, P_UMAX = range(2)


def master_params(c) -> list[float]:
    return [c.H, c.G_N_per_m, c.f_max_N]


def slave_params(c) -> list[float]:
    return [c.K_V_per_m, c.u_max_V]


@njit(cache=True)
def eq16(H, G, f_max, fs_rx_N, xm_m, xs_rx_m):
    """Eq. 16, F_m = H F_s* + G (x_m - x_s*), clamped to the device's peak (control.f_max_N)."""
    f = H * fs_rx_N + G * (xm_m - xs_rx_m)
    return f_max if f > f_max else (-f_max if f < -f_max else f)


@njit(cache=True, inline="always")
def clamp(v, lim):
    return lim if v > lim else (-lim if v < -lim else v)


@njit(cache=True)
def master_force(ci, cf, starved, xm_m):
    """Eq. 16 on what the law sees; 0 before any slave data and while starved."""
    if ci[X_TAKEN] == 0 or starved:
        return 0.0
    p = Y_PAR
    return eq16(cf[p + P_H], cf[p + P_G], cf[p + P_FMAX], cf[Y_SEEN + 1], xm_m, cf[Y_SEEN])


@njit(cache=True)
def master_law(ci, cf, starved, xm_m, vm_m_per_s, fh_N):
    f = master_force(ci, cf, starved, xm_m)
    cf[Y_TX], cf[Y_TX + 1] = xm_m, vm_m_per_s
    cf[Y_PORT_F], cf[Y_PORT_V] = f / cf[Y_PAR + P_H], vm_m_per_s
    return f


@njit(cache=True)
def slave_u(cf, starved, xcmd_m, xs_m):
    """Eq. 15 towards the command ``xcmd_m``; 0 while starved."""
    if starved:
        return 0.0
    return clamp(cf[Y_PAR + P_K] * (xcmd_m - xs_m), cf[Y_PAR + P_UMAX])


@njit(cache=True)
def slave_law(ci, cf, starved, xs_m, vs_m_per_s, fs_N):
    u = slave_u(cf, starved, cf[Y_SEEN], xs_m)
    cf[Y_TX], cf[Y_TX + 1] = xs_m, fs_N
    cf[Y_PORT_F], cf[Y_PORT_V] = fs_N, vs_m_per_s
    return u


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
