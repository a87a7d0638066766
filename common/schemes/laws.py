"""The schemes' laws, dispatched by the scheme id in the core's context: what the master's and the
slave's one compiled ``step`` call (master/core.py, slave/core.py), and the take of a packet both
share. A new scheme adds its module, its id (context.py), its registry entry (__init__.py) and a
line in each dispatcher here."""

from __future__ import annotations

from common.aot import Kernels
from common.schemes import context as sc
from common.wire import SEQ_NEW

_CI, _CF = "i8[::1]", "f8[::1]"
_LAW = f"f8({_CI}, {_CF}, b1, f8, f8, f8)"
KERNELS = Kernels(__file__, "common.schemes._laws_aot", {
    "take": f"i8({_CI}, {_CF}, i8, f8[::1], f8)",
    "master": _LAW,
    "slave": _LAW,
}, depends=("common.rt.kernels", "common.schemes.fill", "common.schemes.pf", "common.schemes.pp",
            "common.schemes.wave", "common.schemes.tdpa", "common.schemes.fourch"))
njit = KERNELS.njit(refcounts=False)  # in-place kernels (common/aot.py)
rk = KERNELS.dependency("common.rt.kernels")
fill = KERNELS.dependency("common.schemes.fill")
pf = KERNELS.dependency("common.schemes.pf")
pp = KERNELS.dependency("common.schemes.pp")
wave = KERNELS.dependency("common.schemes.wave")
tdpa = KERNELS.dependency("common.schemes.tdpa")
fourch = KERNELS.dependency("common.schemes.fourch")


@njit(cache=True)
def take(ci, cf, seq, pay, now_s):
    """A packet (its seq and payload fields) delivered at ``now_s``: its verdict; SEQ_NEW takes it
    (a stale or duplicate one, or one beyond the sequence window, has no effect: common/wire.py)."""
    v = rk.peer_take(ci, cf, seq, now_s)
    if v == SEQ_NEW:
        fill.take(ci, cf, seq, pay)
    return v


@njit(cache=True)
def master(ci, cf, starved, xm_m, vm_m_per_s, fh_N):
    """The scheme's master law: F_m (device N), and the payload to send in Y_TX."""
    s = ci[sc.X_SCHEME]
    if s == sc.S_PF:
        return pf.master_law(ci, cf, starved, xm_m, vm_m_per_s, fh_N)
    if s == sc.S_PP:
        return pp.master_law(ci, cf, starved, xm_m, vm_m_per_s, fh_N)
    if s == sc.S_WAVE:
        return wave.master_law(ci, cf, starved, xm_m, vm_m_per_s, fh_N)
    if s == sc.S_TDPA:
        return tdpa.master_law(ci, cf, starved, xm_m, vm_m_per_s, fh_N)
    return fourch.master_law(ci, cf, starved, xm_m, vm_m_per_s, fh_N)


@njit(cache=True)
def slave(ci, cf, starved, xs_m, vs_m_per_s, fs_N):
    """The scheme's slave law: the valve input u (V), and the payload to send in Y_TX."""
    s = ci[sc.X_SCHEME]
    if s == sc.S_PF:
        return pf.slave_law(ci, cf, starved, xs_m, vs_m_per_s, fs_N)
    if s == sc.S_PP:
        return pp.slave_law(ci, cf, starved, xs_m, vs_m_per_s, fs_N)
    if s == sc.S_WAVE:
        return wave.slave_law(ci, cf, starved, xs_m, vs_m_per_s, fs_N)
    if s == sc.S_TDPA:
        return tdpa.slave_law(ci, cf, starved, xs_m, vs_m_per_s, fs_N)
    return fourch.slave_law(ci, cf, starved, xs_m, vs_m_per_s, fs_N)


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
