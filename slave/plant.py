"""The slave: a valve-controlled double-rod hydraulic actuator against a spring (Eqs. 6-14).

Theory of operation
-------------------
The model is const and the state lives outside it (Drake's rule). The state is a float64 array
of ``N_STATE`` entries, indexed by the ``S_*`` constants; the parameters are the float64 array of
``PlantParams.to_array()``, indexed by the ``P_*`` constants. Every kernel is a numba free
function on those two arrays:

    derivatives(state, u_V, p, out)   # the right-hand side the integrator sees
    step(state, u_V, n_sub, h_s, p)   # n_sub RK4 substeps of h_s, u_V held, in place,
                                      # stick-band crossings located inside the substep
    sensor_force_N(state, p)          # F_s, Eq. 12, what the force sensor reads

``Plant`` is the thin Python face of the kernels for the slave process, and ``warm_up()`` compiles
(or loads from the cache) every kernel before a real-time loop starts.

Sign convention: u > 0 moves the spool to x_v > 0, which connects chamber 1 (cap end, volume
A*x + V1bar) to supply and chamber 2 to tank, so the piston extends (x increases). F_s >= 0
pushes back against extension.

Where this differs from the paper's equations, and why, is in docs/plant.md. In short: a
regularised, sign-preserving orifice; Eq. 13 read as Karnopp, with a stick band that really
sticks (``karnopp_hold``, the default) or the paper's plain clamp (``paper_clamp``); the spring
placed at ``contact_m``; chamber pressures confined to [Pr, Ps]; inelastic
end-stops at 0 and L.
"""

from __future__ import annotations

import math

import numpy as np

from common.aot import Kernels
from slave.params import PlantParams

# Built ahead of time by `make` (common/aot.py): a slave then starts without numba, and each call
# costs ~0.3 us less than through numba's dispatcher. ``p`` may be read-only (Plant makes it so).
KERNELS = Kernels(__file__, "slave._plant_aot", {
    "step": "void(f8[::1], f8, i8, f8, f8[::1])",
    "step_sense": "UniTuple(f8, 5)(f8[::1], f8, i8, f8, f8[::1])",
    "sensor_force_N": "f8(f8[::1], f8[::1])",
    "derivatives": "void(f8[::1], f8, f8[::1], f8[::1])",
})
njit = KERNELS.njit(refcounts=False)  # numba's (no refcounts: in-place kernels), or as written when the build runs

# State indices.
S_X = 0  # piston position from the cap end, m (0..L)
S_V = 1  # piston velocity, m/s
S_P1 = 2  # chamber 1 (cap side) pressure, Pa
S_P2 = 3  # chamber 2 pressure, Pa
S_XV = 4  # spool position, m
S_VV = 5  # spool velocity, m/s
N_STATE = 6

# Parameter indices: the order of PlantParams.to_array().
P_PS = 0  # supply pressure, Pa
P_PR = 1  # tank pressure, Pa
P_MS = 2  # moving mass, kg
P_D = 3  # viscous damping D, N*s/m
P_L = 4  # stroke L, m
P_A = 5  # piston area A, m^2
P_V1 = 6  # line volume of chamber 1, m^3
P_V2 = 7  # line volume of chamber 2, m^3
P_W = 8  # orifice area gradient w, m^2/m
P_KV = 9  # spool position gain, m/V
P_WV = 10  # valve natural frequency, rad/s
P_ZV = 11  # valve damping ratio
P_BETA = 12  # bulk modulus, Pa
P_CD = 13  # discharge coefficient
P_RHO = 14  # fluid density, kg/m^3
P_KS = 15  # environment stiffness, N/m
P_CONTACT = 16  # spring contact position, m
P_PCR = 17  # orifice regularisation pressure, Pa
P_KARNOPP = 18  # 1.0: Karnopp dry friction (Eq. 13); 0.0: viscous only
P_VTH = 19  # stick band half-width, m/s
P_FS_POS = 20  # breakaway force towards +x, N
P_FS_NEG = 21  # breakaway force towards -x (magnitude), N
P_PF_A = 22  # v > v_pos_knee: F_f = a + b*v
P_PF_B = 23
P_PSL_A = 24  # v_th <= v <= v_pos_knee
P_PSL_B = 25
P_NSL_A = 26  # -v_neg_knee <= v <= -v_th
P_NSL_B = 27
P_NF_A = 28  # v < -v_neg_knee
P_NF_B = 29
P_VKNEE_POS = 30  # m/s
P_VKNEE_NEG = 31  # m/s (magnitude)
P_STICK_TAU = 32  # stick band velocity relaxation, s
P_HOLD = 33  # 1.0: the stick band also cancels D*v and relaxes v (karnopp_hold); 0.0: paper_clamp
N_PARAMS = 34

# At most this many stick-band edges are located inside one substep (a reversal under load
# crosses two); a substep that would need more is accepted as integrated.
MAX_EVENTS = 4
# At a located crossing v is set onto the edge, this far (relative) inside the new branch, so that
# the branch read back from v is the new one: the located point is off the edge by the cubic's
# error (<= 1.5e-9 m/s on the Fig. 7 task), on either side.
_INSIDE = 1e-12


@njit(cache=True, inline="always")
def _orifice(dp, p_cr):
    """sqrt(|dp|)*sign(dp), regularised to a straight line for |dp| << p_cr (finite slope)."""
    return dp / math.sqrt(math.sqrt(dp * dp + p_cr * p_cr))


@njit(cache=True, inline="always")
def _kq0(p):
    """Eqs. 6-7's orifice constant cd / sqrt(rho) (the paper's, no factor 2)."""
    return p[P_CD] / math.sqrt(p[P_RHO])


@njit(cache=True, inline="always")
def _band(v, p):
    """Which branch of Eq. 13 the velocity is on: -1, 0 (stick band) or +1."""
    if v >= p[P_VTH]:
        return 1
    if v <= -p[P_VTH]:
        return -1
    return 0


@njit(cache=True, inline="always")
def _friction_N(v, f_u, band, p):
    """Eq. 13 as Karnopp on branch ``band`` (see `_band`): the walls' force, positive against +x.

    The branch is an argument, not read from v, so that `step` can keep one branch for a whole
    (partial) substep and the right-hand side it integrates stays smooth; each formula is simply
    extended past the edge of its branch.
    """
    if band > 0:
        if v > p[P_VKNEE_POS]:
            return p[P_PF_A] + p[P_PF_B] * v
        return p[P_PSL_A] + p[P_PSL_B] * v
    if band < 0:
        if v < -p[P_VKNEE_NEG]:
            return p[P_NF_A] + p[P_NF_B] * v
        return p[P_NSL_A] + p[P_NSL_B] * v
    # Stick band, whatever the sign of v: the walls supply whatever force keeps the piston still,
    # up to breakaway (paper_clamp: F_f = F_u). karnopp_hold: "still" also cancels D*v and the
    # residual velocity itself (time constant stick_tau), otherwise a stuck piston creeps at up
    # to v_th for m/D = 0.25 s.
    f_hold = f_u + p[P_HOLD] * (p[P_MS] / p[P_STICK_TAU] - p[P_D]) * v
    return min(max(f_hold, -p[P_FS_NEG]), p[P_FS_POS])


@njit(cache=True, inline="always")
def _rhs(x, v, p1, p2, xv, vv, u, band, p, kq0):
    """Time derivatives of the six states on friction branch ``band``, with the constraints;
    ``kq0`` = cd / sqrt(rho) (`_kq0`), computed once per step by the caller."""
    ps = p[P_PS]
    pr = p[P_PR]
    area = p[P_A]
    stroke = p[P_L]
    # End-stops: a piston at a stop and pressed into it is at rest there (inelastic impact).
    at_lo = x <= 0.0
    at_hi = x >= stroke
    if (at_lo and v < 0.0) or (at_hi and v > 0.0):
        v = 0.0

    # Servovalve, Eq. 14.
    wv = p[P_WV]
    dvv = wv * wv * (p[P_KV] * u - xv) - 2.0 * p[P_ZV] * wv * vv

    # Orifices, Eqs. 6-7 (paper's constant cd/sqrt(rho), no factor 2), regularised.
    kq = kq0 * p[P_W] * xv
    p_cr = p[P_PCR]
    if xv >= 0.0:  # 1 <- supply, 2 -> tank
        q1 = kq * _orifice(ps - p1, p_cr)
        q2 = kq * _orifice(p2 - pr, p_cr)
    else:  # 1 -> tank, 2 <- supply (kq < 0)
        q1 = kq * _orifice(p1 - pr, p_cr)
        q2 = kq * _orifice(ps - p2, p_cr)

    # Continuity, Eqs. 9-10; a pressure at a bound cannot move past it.
    beta = p[P_BETA]
    dp1 = beta / (area * x + p[P_V1]) * (q1 - area * v)
    dp2 = beta / (area * (stroke - x) + p[P_V2]) * (-q2 + area * v)
    if (p1 <= pr and dp1 < 0.0) or (p1 >= ps and dp1 > 0.0):
        dp1 = 0.0
    if (p2 <= pr and dp2 < 0.0) or (p2 >= ps and dp2 > 0.0):
        dp2 = 0.0

    # Piston, Eq. 11, with the spring of Eq. 12 and the friction of Eq. 13.
    contact = p[P_CONTACT]
    fs_N = p[P_KS] * (x - contact) if x > contact else 0.0
    f_u = area * (p1 - p2) - fs_N
    f_f = _friction_N(v, f_u, band, p) if p[P_KARNOPP] != 0.0 else 0.0
    acc = (f_u - p[P_D] * v - f_f) / p[P_MS]
    if (at_lo and v <= 0.0 and acc < 0.0) or (at_hi and v >= 0.0 and acc > 0.0):
        acc = 0.0
    return v, acc, dp1, dp2, vv, dvv


@njit(cache=True)
def derivatives(state, u_V, p, out):
    """Write d(state)/dt into ``out``: the right-hand side ``step`` integrates."""
    v = state[S_V]
    d = _rhs(state[S_X], v, state[S_P1], state[S_P2], state[S_XV], state[S_VV], u_V, _band(v, p), p, _kq0(p))
    for i in range(N_STATE):
        out[i] = d[i]


@njit(cache=True, inline="always")
def _rk4(x, v, p1, p2, xv, vv, u, band, h, p, kq0):
    """One classical RK4 step of ``_rhs`` on friction branch ``band``, without projection."""
    h2 = 0.5 * h
    a0, a1, a2, a3, a4, a5 = _rhs(x, v, p1, p2, xv, vv, u, band, p, kq0)
    b0, b1, b2, b3, b4, b5 = _rhs(
        x + h2 * a0, v + h2 * a1, p1 + h2 * a2, p2 + h2 * a3, xv + h2 * a4, vv + h2 * a5, u,
        band, p, kq0,
    )
    c0, c1, c2, c3, c4, c5 = _rhs(
        x + h2 * b0, v + h2 * b1, p1 + h2 * b2, p2 + h2 * b3, xv + h2 * b4, vv + h2 * b5, u,
        band, p, kq0,
    )
    d0, d1, d2, d3, d4, d5 = _rhs(
        x + h * c0, v + h * c1, p1 + h * c2, p2 + h * c3, xv + h * c4, vv + h * c5, u, band, p, kq0
    )
    h6 = h / 6.0
    return (
        x + h6 * (a0 + 2.0 * (b0 + c0) + d0),
        v + h6 * (a1 + 2.0 * (b1 + c1) + d1),
        p1 + h6 * (a2 + 2.0 * (b2 + c2) + d2),
        p2 + h6 * (a3 + 2.0 * (b3 + c3) + d3),
        xv + h6 * (a4 + 2.0 * (b4 + c4) + d4),
        vv + h6 * (a5 + 2.0 * (b5 + c5) + d5),
    )


@njit(cache=True, inline="always")
def _project(x, v, p1, p2, p):
    """Back onto the admissible set: x in [0, L] (no velocity into a stop), P in [Pr, Ps]."""
    if x <= 0.0:
        x = 0.0
        v = max(v, 0.0)
    elif x >= p[P_L]:
        x = p[P_L]
        v = min(v, 0.0)
    pr = p[P_PR]
    ps = p[P_PS]
    return x, v, min(max(p1, pr), ps), min(max(p2, pr), ps)


@njit(cache=True)
def _crossing(v0, a0, v1, a1, edge):
    """Where in [0, 1] of a substep the cubic Hermite of (v0, a0) -> (v1, a1) meets ``edge``.

    a0, a1 are the accelerations times the substep. The cubic has RK4's order of accuracy, so
    locating costs two right-hand sides (plus the RK4 step up to the crossing), not a search
    over RK4 steps. v0 - edge and v1 - edge have opposite signs (or v0 is on the edge), so
    bisection always converges; 40 halvings put it within 1e-12 of the substep.
    """
    lo = 0.0
    hi = 1.0
    g_lo = v0 - edge
    if g_lo == 0.0:
        return 0.0
    for _ in range(40):
        s = 0.5 * (lo + hi)
        s2 = s * s
        s3 = s2 * s
        g = ((2.0 * s3 - 3.0 * s2 + 1.0) * v0 + (s3 - 2.0 * s2 + s) * a0
             + (3.0 * s2 - 2.0 * s3) * v1 + (s3 - s2) * a1 - edge)
        if (g < 0.0) == (g_lo < 0.0):
            lo = s
            g_lo = g
        else:
            hi = s
    return 0.5 * (lo + hi)


@njit(cache=True)
def step(state, u_V, n_sub, h_s, p):
    """Advance ``state`` in place by ``n_sub`` RK4 substeps of ``h_s``, holding ``u_V``.

    Scalars only (no array is allocated). After each substep the state is projected back onto
    its admissible set. Karnopp friction jumps where v enters the stick band (by up to
    breakaway+ plus breakaway- at a reversal), and a fixed step across a jump is only
    first-order accurate. So each substep integrates on one friction branch (`_friction_N`),
    and when it ends on another branch the crossing of the band's edge is located on the
    substep's cubic Hermite (`_crossing`): the substep is redone up to the crossing on the old
    branch, then continued on the new one (up to ``MAX_EVENTS`` crossings per substep).
    """
    x = state[S_X]
    v = state[S_V]
    p1 = state[S_P1]
    p2 = state[S_P2]
    xv = state[S_XV]
    vv = state[S_VV]
    karnopp = p[P_KARNOPP] != 0.0
    kq0 = _kq0(p)  # the orifices' constant: once per step, not in each of the 4+ right-hand sides
    v_th = p[P_VTH]
    for _ in range(n_sub):
        h = h_s
        for n_events in range(MAX_EVENTS + 1):
            band = _band(v, p)
            nx, nv, np1, np2, nxv, nvv = _rk4(x, v, p1, p2, xv, vv, u_V, band, h, p, kq0)
            new_band = _band(nv, p)
            if not karnopp or new_band == band or n_events == MAX_EVENTS:
                break
            # The edge left first: the current branch's own edge (from the band: the one v ends
            # beyond). Both accelerations on the old branch, so the cubic follows the smooth
            # trajectory that the RK4 step integrated.
            edge = float(band if band != 0 else new_band) * v_th
            a0 = _rhs(x, v, p1, p2, xv, vv, u_V, band, p, kq0)[1]
            a1 = _rhs(nx, nv, np1, np2, nxv, nvv, u_V, band, p, kq0)[1]
            tau = h * _crossing(v, h * a0, nv, h * a1, edge)
            x, v, p1, p2, xv, vv = _rk4(x, v, p1, p2, xv, vv, u_V, band, tau, p, kq0)
            # Onto the edge, just inside the branch beyond it, so that the next pass reads the
            # new branch from v: a change of the cubic's error (see docs/plant.md).
            v = edge * (1.0 - _INSIDE if band != 0 else 1.0 + _INSIDE)
            x, v, p1, p2 = _project(x, v, p1, p2, p)
            h -= tau
        x, v, p1, p2 = _project(nx, nv, np1, np2, p)
        xv = nxv
        vv = nvv
    state[S_X] = x
    state[S_V] = v
    state[S_P1] = p1
    state[S_P2] = p2
    state[S_XV] = xv
    state[S_VV] = vv


@njit(cache=True)
def sensor_force_N(state, p):
    """F_s (Eq. 12): the spring's push-back, ks*(x - contact) beyond contact, else 0."""
    x = state[S_X]
    contact = p[P_CONTACT]
    return p[P_KS] * (x - contact) if x > contact else 0.0


@njit(cache=True)
def step_sense(state, u_V, n_sub, h_s, p):
    """`step`, then what the slave reads at its next tick: (x, v, P1, P2, F_s) of the new state.

    One call instead of a step, a sensor call and four array reads: the slave core's hot path.
    """
    step(state, u_V, n_sub, h_s, p)
    return state[S_X], state[S_V], state[S_P1], state[S_P2], sensor_force_N(state, p)


def initial_state(params: PlantParams) -> np.ndarray:
    """At rest at x0, both chambers at (Ps + Pr)/2, spool at null."""
    state = np.zeros(N_STATE, dtype=np.float64)
    state[S_X] = params.x0_m
    state[S_P1] = state[S_P2] = 0.5 * (params.ps_Pa + params.pr_Pa)
    return state


class Plant:
    """The kernels bound to one const parameter set; states are arrays the caller owns.

    ``p`` is read-only: the model never changes during a run. ``step`` advances by a whole
    number of RK4 substeps of ``params.substep_s`` (the last used ratio is cached).
    """

    def __init__(self, params: PlantParams) -> None:
        params.check("plant")
        self.params = params
        self.p = params.to_array()
        self.p.setflags(write=False)
        self._dt_s = math.nan
        self._n_sub = 0
        self._h_s = 0.0

    def new_state(self) -> np.ndarray:
        return initial_state(self.params)

    def step(self, state: np.ndarray, u_V: float, dt_s: float) -> None:
        """Advance ``state`` in place by ``dt_s`` with the valve input held at ``u_V``."""
        if dt_s != self._dt_s:
            self._n_sub, self._h_s = self._split(dt_s)
            self._dt_s = dt_s
        step(state, float(u_V), self._n_sub, self._h_s, self.p)

    def force_N(self, state: np.ndarray) -> float:
        return float(sensor_force_N(state, self.p))

    def _split(self, dt_s: float) -> tuple[int, float]:
        ratio = dt_s / self.params.substep_s
        n_sub = round(ratio)
        if n_sub < 1 or abs(ratio - n_sub) > 1e-6 * n_sub:
            raise ValueError(
                f"dt_s={dt_s!r} is not a whole number of substeps of {self.params.substep_s!r} s"
            )
        return n_sub, dt_s / n_sub


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel, for both writable and read-only ``p``.

    Call it before a real-time loop: a first call that compiles takes seconds.
    """
    params = PlantParams()
    p = params.to_array()
    p_ro = params.to_array()
    p_ro.setflags(write=False)
    out = np.empty(N_STATE, dtype=np.float64)
    for arr in (p, p_ro):
        state = initial_state(params)
        derivatives(state, 0.0, arr, out)
        step(state, 0.0, 1, params.substep_s, arr)
        sensor_force_N(state, arr)
        step_sense(state, 0.0, 1, params.substep_s, arr)


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
