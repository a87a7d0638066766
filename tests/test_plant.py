"""The slave's hydraulic actuator (slave/plant.py) against hand numbers and an independent solver.

The figures in the first block are recomputed here from Table II, not copied from the reference
note; where they differ from it the test says so. The stiff reference at the bottom is written
from the equations in docs/plant.md, on PlantParams fields, without touching the kernel.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest

from common.control import ControlParams
from common.errors import ConfigError
from common.schema import build
from master.operator import ScriptedTask, ScriptParams
from slave import plant as pl
from slave.params import FrictionParams, PlantParams

# Table II comes from the defaults; the settings that are ours (not the paper's) are pinned here so
# that retuning a default elsewhere does not silently move these scenarios.
DEFAULT = PlantParams(x0_m=0.25, contact_m=0.35, ks_N_per_m=45e3, p_cr_Pa=1e4, substep_s=1e-4)
VISCOUS = dataclasses.replace(DEFAULT, friction=FrictionParams(model="viscous_only"))
PAPER = dataclasses.replace(DEFAULT, friction=FrictionParams(model="paper_clamp"))
TICK_S = 1e-3
# u(t, state at the tick): what the valve gets over the tick that starts at t.
Law = Callable[[float, np.ndarray], float]


@pytest.fixture(scope="module", autouse=True)
def _compiled() -> None:
    pl.warm_up()


def simulate(
    params: PlantParams,
    u_of: Callable[[float], float],
    T_s: float,
    state: np.ndarray | None = None,
    h_s: float = 1e-4,
    tick_s: float = TICK_S,
) -> np.ndarray:
    """The state at every tick (row 0 = start), u held over each tick as the slave loop does."""
    return _run(params, lambda t, s: u_of(t), T_s, state, h_s, tick_s)


def _run(
    params: PlantParams, law: Law, T_s: float, state: np.ndarray | None, h_s: float, tick_s: float
) -> np.ndarray:
    p = params.to_array()
    s = pl.initial_state(params) if state is None else state.copy()
    n_sub = round(tick_s / h_s)
    n = round(T_s / tick_s)
    out = np.empty((n + 1, pl.N_STATE))
    out[0] = s
    for k in range(n):
        pl.step(s, law(k * tick_s, s), n_sub, tick_s / n_sub, p)
        out[k + 1] = s
    return out


def at(params: PlantParams, **values: float) -> np.ndarray:
    """initial_state with some entries overridden, by S_* name (x=, v=, p1=, ...)."""
    s = pl.initial_state(params)
    for name, value in values.items():
        s[getattr(pl, f"S_{name.upper()}")] = value
    return s


def kq_per_V(params: PlantParams) -> float:
    """Orifice constant times spool travel per volt, with the paper's cd/sqrt(rho) (no 2)."""
    return params.cd / math.sqrt(params.rho_kg_per_m3) * params.w_m2_per_m * params.kv_m_per_V


def hydraulic_stiffness(params: PlantParams, x: float) -> float:
    a = params.area_m2
    v1 = a * x + params.v1_line_m3
    v2 = a * (params.stroke_m - x) + params.v2_line_m3
    return params.beta_Pa * a * a * (1 / v1 + 1 / v2)


# --- hand numbers ------------------------------------------------------------------------------


def test_orders_of_magnitude_from_table_ii() -> None:
    p = DEFAULT
    k_mid = hydraulic_stiffness(p, p.stroke_m / 2)
    assert k_mid == pytest.approx(1.96e6, rel=0.005)
    f_mid = math.sqrt(k_mid / p.ms_kg) / (2 * math.pi)
    assert f_mid == pytest.approx(63.6, abs=0.1)
    f_end = math.sqrt(hydraulic_stiffness(p, 0.0) / p.ms_kg) / (2 * math.pi)
    assert f_end == pytest.approx(87, abs=1)  # the note's "~86 Hz near the ends"
    assert p.area_m2 * p.ps_Pa == pytest.approx(10.9e3, rel=0.005)
    # No-load flow gain with the paper's constant: each orifice sees Ps/2.
    gain = kq_per_V(p) * math.sqrt(p.ps_Pa / 2) / p.area_m2
    assert gain == pytest.approx(0.0803, rel=0.002)
    # The reference note's "~0.11 m/s per volt" is this times sqrt(2): it used sqrt(2/rho).
    assert gain * math.sqrt(2) == pytest.approx(0.11, rel=0.05)


@pytest.mark.parametrize("x", [0.02, DEFAULT.stroke_m / 2, DEFAULT.stroke_m - 0.02])
def test_linearised_kernel_has_the_hydraulic_natural_frequency(x: float) -> None:
    """Eigenvalues of the kernel's Jacobian (valve closed, no dry friction) vs sqrt(K_h/m)."""
    free = dataclasses.replace(VISCOUS, ks_N_per_m=0.0)
    p = free.to_array()
    s0 = at(free, x=x)
    steps = [1e-7, 1e-6, 10.0, 10.0]  # x, v, P1, P2
    jac = np.empty((4, 4))
    fp, fm = np.empty(pl.N_STATE), np.empty(pl.N_STATE)
    for j, dj in enumerate(steps):
        sp, sm = s0.copy(), s0.copy()
        sp[j] += dj
        sm[j] -= dj
        pl.derivatives(sp, 0.0, p, fp)
        pl.derivatives(sm, 0.0, p, fm)
        jac[:, j] = (fp[:4] - fm[:4]) / (2 * dj)
    eig = np.linalg.eigvals(jac)
    pole = eig[np.argmax(eig.imag)]
    omega = math.sqrt(hydraulic_stiffness(VISCOUS, x) / VISCOUS.ms_kg)
    assert abs(pole) == pytest.approx(omega, rel=1e-6)
    assert pole.real == pytest.approx(-VISCOUS.d_Ns_per_m / (2 * VISCOUS.ms_kg), rel=1e-4)


def test_free_oscillation_frequency_in_time_domain() -> None:
    """A velocity kick with the valve closed rings at the mid-stroke hydraulic frequency."""
    x_mid = VISCOUS.stroke_m / 2
    traj = simulate(VISCOUS, lambda t: 0.0, 0.5, at(VISCOUS, x=x_mid, v=0.01), h_s=1e-4)
    dx = traj[:, pl.S_X] - x_mid
    # Upward zero crossings of x - x_mid minus its mean, interpolated between ticks.
    dx = dx - dx.mean()
    ups = [k + dx[k] / (dx[k] - dx[k + 1]) for k in range(len(dx) - 1) if dx[k] < 0 <= dx[k + 1]]
    f = (len(ups) - 1) / ((ups[-1] - ups[0]) * TICK_S)
    assert f == pytest.approx(math.sqrt(hydraulic_stiffness(VISCOUS, x_mid) / VISCOUS.ms_kg)
                              / (2 * math.pi), rel=0.005)


def test_servovalve_step_response() -> None:
    """Eq. 14: x_v settles at kv*u with the overshoot of a zeta = 0.5 second-order system."""
    traj = simulate(DEFAULT, lambda t: 2.0, 0.05, h_s=1e-6, tick_s=1e-5)  # sample the peak
    xv = traj[:, pl.S_XV]
    target = DEFAULT.kv_m_per_V * 2.0
    assert xv[-1] == pytest.approx(target, rel=1e-6)
    z = DEFAULT.zeta_v
    assert xv.max() / target - 1 == pytest.approx(math.exp(-math.pi * z / math.sqrt(1 - z * z)),
                                                  abs=0.005)


# --- free motion -------------------------------------------------------------------------------


@pytest.mark.parametrize("params", [DEFAULT, PAPER, VISCOUS],
                         ids=["karnopp_hold", "paper_clamp", "viscous_only"])
def test_no_motion_at_zero_input_with_balanced_pressures(params: PlantParams) -> None:
    s0 = pl.initial_state(params)
    traj = simulate(params, lambda t: 0.0, 1.0)
    np.testing.assert_array_equal(traj[-1], s0)


def _steady_speed(params: PlantParams, u_V: float) -> float:
    """|v| where the two orifices pass A*|v| and A*(P1 - P2) carries D*v + friction (Eqs. 6-13).

    In steady motion Q1 = Q2 = A*v, so both orifices see the same drop s and
    A*(Ps - Pr - 2*s) = |load|: |v| = kq*|u|*sqrt((Ps - Pr - |load|/A)/2)/A.
    """
    f = params.friction
    sign = 1.0 if u_V > 0 else -1.0
    v = 0.0  # the speed, |v|
    for _ in range(50):
        load = params.d_Ns_per_m * v
        if f.model != "viscous_only":
            if sign > 0:
                a, b = f.pos_fast if v > f.v_pos_knee_m_per_s else f.pos_slow
                load += a + b * v
            else:
                a, b = f.neg_fast if v > f.v_neg_knee_m_per_s else f.neg_slow
                load -= a + b * -v
        dp = (params.ps_Pa - params.pr_Pa - load / params.area_m2) / 2
        v = kq_per_V(params) * abs(u_V) * math.sqrt(dp) / params.area_m2
    return sign * v


@pytest.mark.parametrize(
    ("params", "u_V"),
    [(VISCOUS, 1.0), (VISCOUS, -1.0), (DEFAULT, 2.5), (DEFAULT, -2.5)],
    ids=["viscous+1V", "viscous-1V", "karnopp+2.5V", "karnopp-2.5V"],
)
def test_steady_velocity_matches_flow_gain(params: PlantParams, u_V: float) -> None:
    """u > 0 extends, u < 0 retracts, at the speed the orifice equations predict."""
    t1, t2 = 0.2, 0.5
    traj = simulate(params, lambda t: u_V, t2)
    x = traj[:, pl.S_X]
    mean_v = (x[round(t2 / TICK_S)] - x[round(t1 / TICK_S)]) / (t2 - t1)
    expected = _steady_speed(params, u_V)
    assert math.copysign(1, mean_v) == math.copysign(1, u_V)
    assert mean_v == pytest.approx(expected, rel=0.01)
    # Still in free motion: no contact, no stop, or the comparison means nothing.
    assert DEFAULT.contact_m > x.max() and x.min() > 0


# --- contact and stall -------------------------------------------------------------------------


def test_sensor_force_is_a_one_sided_spring_at_contact() -> None:
    p = DEFAULT.to_array()
    assert pl.sensor_force_N(at(DEFAULT, x=DEFAULT.contact_m - 0.01), p) == 0.0
    assert pl.sensor_force_N(at(DEFAULT, x=DEFAULT.contact_m), p) == 0.0
    assert pl.sensor_force_N(at(DEFAULT, x=DEFAULT.contact_m + 0.01), p) == pytest.approx(450.0)


def test_stall_against_spring_viscous_only_reaches_a_ps() -> None:
    traj = simulate(VISCOUS, lambda t: 10.0, 2.0)
    end = traj[-1]
    stall = VISCOUS.area_m2 * (VISCOUS.ps_Pa - VISCOUS.pr_Pa)
    assert pl.sensor_force_N(end, VISCOUS.to_array()) == pytest.approx(stall, rel=1e-4)
    assert end[pl.S_P1] == pytest.approx(VISCOUS.ps_Pa, abs=1e3)
    assert end[pl.S_P2] == pytest.approx(VISCOUS.pr_Pa, abs=1e3)
    assert end[pl.S_X] < VISCOUS.stroke_m  # the spring stopped it, not the end-stop


def test_stall_against_spring_with_friction_stops_within_breakaway_of_a_ps() -> None:
    """With dry friction the piston sticks once A*(P1-P2) - F_s is below breakaway."""
    traj = simulate(DEFAULT, lambda t: 10.0, 1.5)
    end = traj[-1]
    fs_N = pl.sensor_force_N(end, DEFAULT.to_array())
    stall = DEFAULT.area_m2 * (DEFAULT.ps_Pa - DEFAULT.pr_Pa)
    assert stall - DEFAULT.friction.static_pos_N <= fs_N <= stall
    assert fs_N > 0.9 * stall
    assert abs(end[pl.S_V]) < 1e-9
    np.testing.assert_allclose(traj[-200:, pl.S_X], end[pl.S_X], atol=1e-9)  # stuck, not creeping


# --- friction: the stick band ------------------------------------------------------------------


def _with_load(params: PlantParams, f_u: float, **values: float) -> np.ndarray:
    """Valve closed, P1 - P2 = f_u/A about the mean pressure, no spring contact."""
    mid = 0.5 * (params.ps_Pa + params.pr_Pa)
    dp = f_u / params.area_m2
    return at(params, p1=mid + dp / 2, p2=mid - dp / 2, **values)


@pytest.mark.parametrize("params", [DEFAULT, PAPER], ids=["karnopp_hold", "paper_clamp"])
@pytest.mark.parametrize("fraction", [0.9, -0.9, 0.99, -0.99])
def test_stick_band_holds_below_breakaway(fraction: float, params: PlantParams) -> None:
    f = params.friction
    f_u = fraction * (f.static_pos_N if fraction > 0 else f.static_neg_N)
    s0 = _with_load(params, f_u)
    traj = simulate(params, lambda t: 0.0, 1.0, s0)
    np.testing.assert_array_equal(traj[-1], s0)


@pytest.mark.parametrize("v0", [0.0, 0.004, -0.004, 0.001, -0.001])
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_breakaway_above_static_force_whatever_the_sign_of_v(v0: float, direction: float) -> None:
    """The Karnopp reading: inside the band only F_u decides (a literal Eq. 13 sticks forever)."""
    f = DEFAULT.friction
    static = f.static_pos_N if direction > 0 else f.static_neg_N
    f_u = direction * 1.1 * static
    s = _with_load(DEFAULT, f_u, v=v0)
    d = np.empty(pl.N_STATE)
    pl.derivatives(s, 0.0, DEFAULT.to_array(), d)
    expected = (f_u - DEFAULT.d_Ns_per_m * v0 - direction * static) / DEFAULT.ms_kg
    assert d[pl.S_V] == pytest.approx(expected, rel=1e-9)
    assert math.copysign(1, d[pl.S_V]) == direction


def test_breakaway_then_moves() -> None:
    s0 = _with_load(DEFAULT, 1.1 * DEFAULT.friction.static_pos_N)
    traj = simulate(DEFAULT, lambda t: 0.0, 0.2, s0)
    assert traj[:, pl.S_X].max() - s0[pl.S_X] > 2e-5


def test_stick_band_does_not_creep() -> None:
    """Entering the band with v = 0.8 v_th and no load, the piston stops within v0*tau.

    Friction = F_u alone (the paper) would leave only D to stop it: v0*m/D = 1 mm of creep.
    """
    v0 = 0.8 * DEFAULT.friction.v_th_m_per_s
    s0 = at(DEFAULT, v=v0)
    traj = simulate(DEFAULT, lambda t: 0.0, 0.1, s0)
    creep = traj[-1, pl.S_X] - s0[pl.S_X]
    assert 0 < creep <= 1.01 * v0 * DEFAULT.friction.stick_tau_s
    assert abs(traj[-1, pl.S_V]) < 1e-12
    assert v0 * DEFAULT.ms_kg / DEFAULT.d_Ns_per_m > 100 * creep


def test_paper_clamp_creeps_with_the_viscous_time_constant() -> None:
    """paper_clamp: in the band F_f = F_u cancels the load only, so m v' = -D v exactly.

    The closed chambers push back (~2 N per um), but below breakaway the clamp cancels that too.
    50 ms keeps it there (0.18 mm of creep: ~360 N); karnopp_hold stops within v0 * tau = 4 um.
    """
    v0 = 0.8 * PAPER.friction.v_th_m_per_s
    T = 0.05
    traj = simulate(PAPER, lambda t: 0.0, T, at(PAPER, v=v0))
    creep = traj[-1, pl.S_X] - traj[0, pl.S_X]
    m_over_d = PAPER.ms_kg / PAPER.d_Ns_per_m
    assert creep == pytest.approx(v0 * m_over_d * (1 - math.exp(-T / m_over_d)), rel=1e-9)
    assert traj[-1, pl.S_V] == pytest.approx(v0 * math.exp(-T / m_over_d), rel=1e-9)
    assert creep > 40 * v0 * DEFAULT.friction.stick_tau_s


# --- guards: pressures and end-stops -----------------------------------------------------------


def _square(amplitude: float, hz: float) -> Callable[[float], float]:
    return lambda t: amplitude if (t * hz) % 1 < 0.5 else -amplitude


def test_pressures_stay_in_bounds_under_aggressive_motion() -> None:
    p = DEFAULT
    for u_of, s0 in [
        (_square(10.0, 5.0), at(p, x=0.30)),  # bang-bang into and out of the spring
        (lambda t: 10.0 * math.sin(2 * math.pi * 8 * t), at(p, x=0.34)),
        (lambda t: 0.0, at(p, x=0.30, v=3.0)),  # sealed chambers hit by 3 m/s: both bounds
    ]:
        traj = simulate(p, u_of, 1.0, s0)
        assert np.isfinite(traj).all()
        for i in (pl.S_P1, pl.S_P2):
            assert traj[:, i].min() >= p.pr_Pa and traj[:, i].max() <= p.ps_Pa
    # The last case really did need the guard, and the piston still comes to rest.
    assert traj[:, pl.S_P1].min() == p.pr_Pa and traj[:, pl.S_P2].max() == p.ps_Pa
    assert traj[-1, pl.S_V] == pytest.approx(0.0, abs=1e-9)


def test_end_stops_hold() -> None:
    free = dataclasses.replace(DEFAULT, ks_N_per_m=0.0)
    traj = simulate(free, _square(10.0, 0.5), 2.0)  # +10 V for 1 s, then -10 V for 1 s
    x = traj[:, pl.S_X]
    assert x.min() >= 0.0 and x.max() <= free.stroke_m
    k_hi, k_lo = round(0.99 / TICK_S), round(1.99 / TICK_S)
    assert x[k_hi] == free.stroke_m and traj[k_hi, pl.S_V] == 0.0
    assert x[k_lo] == 0.0 and traj[k_lo, pl.S_V] == 0.0
    assert traj[k_hi, pl.S_P1] == pytest.approx(free.ps_Pa, rel=1e-3)  # pressing on the stop
    assert traj[k_lo, pl.S_P2] == pytest.approx(free.ps_Pa, rel=1e-3)
    assert (x == free.stroke_m).sum() > 100 and (x == 0.0).sum() > 100


# --- numerics ----------------------------------------------------------------------------------


def _aggressive_sine(t: float) -> float:
    """A few volts about an offset: reversals under load, pushes the spring to ~7 kN and back."""
    return 3.0 + 6.0 * math.sin(2 * math.pi * 2.0 * t)


AGGRESSIVE = [
    pytest.param(_aggressive_sine, 0.33, id="sine"),
    pytest.param(_square(10.0, 5.0), 0.30, id="bang-bang"),
]


@pytest.mark.parametrize(("u_of", "x0"), AGGRESSIVE)
def test_substep_convergence(u_of: Callable[[float], float], x0: float) -> None:
    coarse = simulate(DEFAULT, u_of, 1.0, at(DEFAULT, x=x0), h_s=1e-4)
    fine = simulate(DEFAULT, u_of, 1.0, at(DEFAULT, x=x0), h_s=5e-5)
    # 0.2 um with the band crossings located (1.6 um when they were only refined 10x).
    assert np.abs(coarse[:, pl.S_X] - fine[:, pl.S_X]).max() < 1e-6
    assert coarse[:, pl.S_X].max() > DEFAULT.contact_m + 0.02  # it did push the spring


JITTED = ["_orifice", "_kq0", "_friction_N", "_rhs", "_rk4", "_project", "_band", "_crossing",
          "derivatives"]


def _as_written(name: str) -> Callable:
    """The Python function behind a kernel: numba's ``py_func``, or (with the ahead-of-time build
    in use, common/aot.py) the function as written, which the build replaced."""
    f = pl.KERNELS.as_written.get(name, getattr(pl, name))
    return getattr(f, "py_func", f)


def test_jitted_step_equals_pure_python(monkeypatch: pytest.MonkeyPatch) -> None:
    """step (compiled: JIT or ahead of time) vs the Python it was compiled from, with every helper
    it calls also swapped for its Python.

    From rest into the spring, then reversing: breakaway, band crossings (located inside the
    substeps) and contact are all exercised.
    """
    p = DEFAULT.to_array()
    s0 = at(DEFAULT, x=DEFAULT.contact_m - 0.002)
    inputs = [8.0] * 30 + [-8.0] * 30
    jit_states = []
    s = s0.copy()
    for u in inputs:
        pl.step(s, u, 10, 1e-4, p)
        jit_states.append(s.copy())
    d_jit = np.empty(pl.N_STATE)
    pl.derivatives(s, 3.0, p, d_jit)

    for name in JITTED:
        monkeypatch.setattr(pl, name, _as_written(name))
    py_states = []
    s = s0.copy()
    step_py = _as_written("step")
    for u in inputs:
        step_py(s, u, 10, 1e-4, p)
        py_states.append(s.copy())
    d_py = np.empty(pl.N_STATE)
    pl.derivatives(s, 3.0, p, d_py)

    jit_arr, py_arr = np.array(jit_states), np.array(py_states)
    assert jit_arr[:, pl.S_X].max() > DEFAULT.contact_m
    assert (np.diff(np.sign(jit_arr[:, pl.S_V])) != 0).any()  # it reversed
    scale = np.array([1.0, 1.0, DEFAULT.ps_Pa, DEFAULT.ps_Pa, 1e-3, 1.0])
    np.testing.assert_allclose(jit_arr / scale, py_arr / scale, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d_jit, d_py, rtol=1e-10, atol=1e-12)


# --- the independent stiff reference -----------------------------------------------------------


def _reference_rhs(prm: PlantParams) -> Callable[[float, np.ndarray, float], list[float]]:
    """Eqs. 6-14 as in docs/plant.md, from PlantParams fields (no guards: the runs avoid them)."""
    f = prm.friction
    ps, pr, a, stroke, m, damp = (prm.ps_Pa, prm.pr_Pa, prm.area_m2, prm.stroke_m, prm.ms_kg,
                                  prm.d_Ns_per_m)
    wv = 2 * math.pi * prm.omega_v_Hz
    c = prm.cd / math.sqrt(prm.rho_kg_per_m3) * prm.w_m2_per_m

    def orifice(dp: float) -> float:
        return dp / (dp * dp + prm.p_cr_Pa**2) ** 0.25

    def friction(v: float, f_u: float) -> float:
        if f.model == "viscous_only":
            return 0.0
        if v >= f.v_th_m_per_s:
            k0, k1 = f.pos_fast if v > f.v_pos_knee_m_per_s else f.pos_slow
            return k0 + k1 * v
        if v <= -f.v_th_m_per_s:
            k0, k1 = f.neg_fast if v < -f.v_neg_knee_m_per_s else f.neg_slow
            return k0 + k1 * v
        hold = f_u - damp * v + m * v / f.stick_tau_s if f.model == "karnopp_hold" else f_u
        return min(max(hold, -f.static_neg_N), f.static_pos_N)

    def rhs(t: float, y: np.ndarray, u: float) -> list[float]:
        x, v, p1, p2, xv, vv = y
        if xv >= 0:
            q1, q2 = c * xv * orifice(ps - p1), c * xv * orifice(p2 - pr)
        else:
            q1, q2 = c * xv * orifice(p1 - pr), c * xv * orifice(ps - p2)
        fs_N = prm.ks_N_per_m * max(x - prm.contact_m, 0.0)
        f_u = a * (p1 - p2) - fs_N
        return [
            v,
            (f_u - damp * v - friction(v, f_u)) / m,
            prm.beta_Pa / (a * x + prm.v1_line_m3) * (q1 - a * v),
            prm.beta_Pa / (a * (stroke - x) + prm.v2_line_m3) * (-q2 + a * v),
            vv,
            wv * wv * (prm.kv_m_per_V * u - xv) - 2 * prm.zeta_v * wv * vv,
        ]

    return rhs


def _radau(prm: PlantParams, law: Law, s0: np.ndarray, T_s: float, rtol: float = 1e-9
           ) -> np.ndarray:
    """The state at every tick, by Radau IIA (order 5, adaptive), u = law(t, y) held per tick.

    One solve per tick, as u is held in the loop. Each tick's first step is the largest of the
    tick before: scipy's own initial-step guess costs more than the solve on these short spans.
    """
    from scipy.integrate import Radau

    rhs = _reference_rhs(prm)
    atol = np.array([1e-12, 1e-10, 1e-3, 1e-3, 1e-14, 1e-10])
    out = [s0.copy()]
    y = s0.copy()
    first: float | None = None
    for k in range(round(T_s / TICK_S)):
        u = law(k * TICK_S, y)
        solver = Radau(lambda t, yy, u=u: rhs(t, yy, u), k * TICK_S, y, (k + 1) * TICK_S,
                       rtol=rtol, atol=atol, first_step=first)
        largest = 0.0
        while solver.status == "running":
            message = solver.step()
            assert solver.status != "failed", message
            largest = max(largest, solver.step_size)
        first = largest
        y = solver.y.copy()
        out.append(y)
    return np.array(out)


def _compare_with_radau(u_of: Callable[[float], float], x0: float) -> float:
    s0 = at(DEFAULT, x=x0)
    kernel = simulate(DEFAULT, u_of, 1.0, s0)
    ref = _radau(DEFAULT, lambda t, y: u_of(t), s0, 1.0)
    # The reference has no guards, so the run must not have needed them.
    assert kernel[:, pl.S_X].min() > 0 and kernel[:, pl.S_X].max() < DEFAULT.stroke_m
    for i in (pl.S_P1, pl.S_P2):
        assert DEFAULT.pr_Pa < kernel[:, i].min() and kernel[:, i].max() < DEFAULT.ps_Pa
    assert kernel[:, pl.S_X].max() > DEFAULT.contact_m + 0.02
    err_x = np.abs(kernel[:, pl.S_X] - ref[:, pl.S_X]).max()
    err_f = DEFAULT.ks_N_per_m * np.abs(
        np.maximum(kernel[:, pl.S_X] - DEFAULT.contact_m, 0)
        - np.maximum(ref[:, pl.S_X] - DEFAULT.contact_m, 0)
    ).max()
    assert err_x < 1e-6  # measured: 0.2 um (bang-bang), < 0.05 um (sine)
    assert err_f < 0.05
    return float(err_x)


def test_kernel_matches_stiff_reference_sine_into_spring() -> None:
    _compare_with_radau(_aggressive_sine, 0.33)


@pytest.mark.slow
def test_kernel_matches_stiff_reference_bang_bang() -> None:
    _compare_with_radau(_square(10.0, 5.0), 0.30)


# --- closed loop: the Fig. 7 stroke into the spring, against the stiff reference -------------
#
# The slave loop of slave/core.py (u = sat(K (x_m* - x_s)) from the state at each tick, held over
# the tick) around the kernel, and the same loop around Radau. Creeping along behind x_m* the
# piston stick-slips (u below ~1.6 V), and where a stuck piston breaks away again depends on
# where it stuck: an error in a band crossing is carried through the rest of the run. Before the
# crossings were located inside the substep, these runs were 0.13 mm (fast) and 0.53 mm (slow)
# off the reference.

CONTROL = ControlParams()  # the project's tuned gains: K = 1600 V/m, u_max = 10 V


def _fig7_contact(T_s: float, hold_s: float) -> Callable[[float], float]:
    """x_m*(t): the scripted Fig. 7 task reduced to one contact cycle of T_s after hold_s."""
    script = ScriptParams(cycle_min_s=T_s, cycle_max_s=T_s, pattern=("contact",),
                          start_hold_s=hold_s)
    task = ScriptedTask(script, DEFAULT.contact_m, DEFAULT.ks_N_per_m, np.random.default_rng(0))
    return lambda t: task.intention(t)[0]


def _slave_law(xm_of: Callable[[float], float]) -> Law:
    def law(t: float, s: np.ndarray) -> float:
        u = CONTROL.K_V_per_m * (xm_of(t) - s[pl.S_X])
        return min(max(u, -CONTROL.u_max_V), CONTROL.u_max_V)

    return law


def _closed_loop_error(params: PlantParams, T_s: float, hold_s: float, settle_s: float,
                       saturates: bool, rtol: float = 1e-6) -> tuple[float, np.ndarray]:
    """Max |x_kernel - x_Radau| over the run, and the kernel's trajectory.

    rtol = 1e-6 is enough for the reference: it moves x by 0.13 um against rtol 1e-7, and
    test_closed_loop_reference_is_converged checks it against 1e-8.
    """
    law = _slave_law(_fig7_contact(T_s, hold_s))
    T = hold_s + T_s + settle_s
    kernel = _run(params, law, T, None, 1e-4, TICK_S)
    ref = _radau(params, law, pl.initial_state(params), T, rtol)
    x = kernel[:, pl.S_X]
    # What the case is about: contact at the task's 2100 N, stick-slip, the saturated valve if
    # asked. And the reference has no guards, so the run must not have needed them.
    u = np.array([law(k * TICK_S, s) for k, s in enumerate(kernel[:-1])])
    assert (np.abs(u) == CONTROL.u_max_V).any() == saturates
    fs_N = params.ks_N_per_m * np.maximum(x - params.contact_m, 0.0)
    assert fs_N.max() == pytest.approx(2100.0, abs=60.0)
    stuck = np.abs(kernel[:, pl.S_V]) < params.friction.v_th_m_per_s
    assert stuck.mean() > 0.25 and (np.diff(stuck.astype(int)) == 1).sum() >= 20
    assert x.min() > 0 and x.max() < params.stroke_m
    for i in (pl.S_P1, pl.S_P2):
        assert params.pr_Pa < kernel[:, i].min() and kernel[:, i].max() < params.ps_Pa
    return float(np.abs(x - ref[:, pl.S_X]).max()), kernel


FRICTION_MODELS = [pytest.param(DEFAULT, id="karnopp_hold"), pytest.param(PAPER, id="paper_clamp")]


@pytest.mark.parametrize("params", FRICTION_MODELS)
def test_closed_loop_fig7_contact_matches_stiff_reference(params: PlantParams) -> None:
    """From 5 cm off home (10 V slam), then a 1 s stroke to 2100 N and back, 0.3 s settling."""
    err, _ = _closed_loop_error(dataclasses.replace(params, x0_m=0.25), 1.0, 0.2, 0.3, True)
    assert err <= 5e-5


@pytest.mark.slow
@pytest.mark.parametrize("params", FRICTION_MODELS)
def test_closed_loop_fig7_slow_contact_matches_stiff_reference(params: PlantParams) -> None:
    """From rest at home, a slow 3 s stroke (the task draws 1-4 s): the most stick-slip."""
    err, _ = _closed_loop_error(dataclasses.replace(params, x0_m=0.30), 3.0, 0.1, 0.4, False)
    assert err <= 5e-5


@pytest.mark.slow
def test_closed_loop_reference_is_converged() -> None:
    """The reference's own error at the tests' rtol, against a tighter one: far below 0.05 mm."""
    prm = dataclasses.replace(DEFAULT, x0_m=0.25)
    law = _slave_law(_fig7_contact(1.0, 0.2))
    loose = _radau(prm, law, pl.initial_state(prm), 1.5, rtol=1e-6)
    tight = _radau(prm, law, pl.initial_state(prm), 1.5, rtol=1e-8)
    assert np.abs(loose[:, pl.S_X] - tight[:, pl.S_X]).max() < 1e-6


def test_closed_loop_friction_models_differ() -> None:
    """The stick band's hold term is not a detail at this scale: ~2 mm and ~80 N apart."""
    law = _slave_law(_fig7_contact(1.0, 0.2))
    hold, clamp = (_run(dataclasses.replace(p, x0_m=0.25), law, 1.5, None, 1e-4, TICK_S)
                   for p in (DEFAULT, PAPER))
    assert np.abs(hold[:, pl.S_X] - clamp[:, pl.S_X]).max() > 1e-3


# --- the Python face ---------------------------------------------------------------------------


def test_param_indices_follow_to_array() -> None:
    """Each P_* constant points at its field: change one field, only that entry moves."""
    fields = {
        "ps_Pa": "P_PS", "pr_Pa": "P_PR", "ms_kg": "P_MS", "d_Ns_per_m": "P_D",
        "stroke_m": "P_L", "area_m2": "P_A", "v1_line_m3": "P_V1", "v2_line_m3": "P_V2",
        "w_m2_per_m": "P_W", "kv_m_per_V": "P_KV", "omega_v_Hz": "P_WV", "zeta_v": "P_ZV",
        "beta_Pa": "P_BETA", "cd": "P_CD", "rho_kg_per_m3": "P_RHO", "ks_N_per_m": "P_KS",
        "contact_m": "P_CONTACT", "p_cr_Pa": "P_PCR",
    }
    friction = {
        "v_th_m_per_s": "P_VTH", "static_pos_N": "P_FS_POS", "static_neg_N": "P_FS_NEG",
        "v_pos_knee_m_per_s": "P_VKNEE_POS", "v_neg_knee_m_per_s": "P_VKNEE_NEG",
        "stick_tau_s": "P_STICK_TAU",
    }
    pairs = {"pos_fast": ("P_PF_A", "P_PF_B"), "pos_slow": ("P_PSL_A", "P_PSL_B"),
             "neg_slow": ("P_NSL_A", "P_NSL_B"), "neg_fast": ("P_NF_A", "P_NF_B")}
    base = DEFAULT.to_array()
    assert base.shape == (pl.N_PARAMS,)
    names = [*fields.values(), *friction.values(), "P_KARNOPP", "P_HOLD",
             *sum(pairs.values(), ())]
    assert sorted(getattr(pl, n) for n in names) == list(range(pl.N_PARAMS))

    def moved(params: PlantParams) -> list[int]:
        return list(np.flatnonzero(params.to_array() != base))

    for name, const in fields.items():
        changed = dataclasses.replace(DEFAULT, **{name: getattr(DEFAULT, name) * 0.5 + 1.0})
        assert moved(changed) == [getattr(pl, const)], name
    fr = DEFAULT.friction
    for name, const in friction.items():
        changed_f = dataclasses.replace(fr, **{name: getattr(fr, name) * 0.5})
        assert moved(dataclasses.replace(DEFAULT, friction=changed_f)) == [getattr(pl, const)]
    for name, (ca, cb) in pairs.items():
        k0, k1 = getattr(fr, name)
        changed_f = dataclasses.replace(fr, **{name: (k0 * 0.5, k1 * 0.5)})  # type: ignore[arg-type]
        assert moved(dataclasses.replace(DEFAULT, friction=changed_f)) == [getattr(pl, ca),
                                                                           getattr(pl, cb)]
    assert moved(VISCOUS) == [pl.P_KARNOPP, pl.P_HOLD]
    assert moved(PAPER) == [pl.P_HOLD]
    assert base[pl.P_WV] == pytest.approx(2 * math.pi * 175.0)


def test_initial_state() -> None:
    s = pl.initial_state(DEFAULT)
    assert s.dtype == np.float64 and s.shape == (pl.N_STATE,)
    mid = (DEFAULT.ps_Pa + DEFAULT.pr_Pa) / 2
    np.testing.assert_array_equal(s, [DEFAULT.x0_m, 0.0, mid, mid, 0.0, 0.0])


def test_plant_object_wraps_the_kernels() -> None:
    plant = pl.Plant(DEFAULT)
    assert plant.params is DEFAULT
    assert not plant.p.flags.writeable
    np.testing.assert_array_equal(plant.p, DEFAULT.to_array())
    a, b = plant.new_state(), plant.new_state()
    assert a is not b
    for _ in range(5):
        plant.step(a, 4.0, 1e-3)
        pl.step(b, 4.0, 10, 1e-4, DEFAULT.to_array())
    np.testing.assert_array_equal(a, b)
    plant.step(a, 4.0, 2e-4)  # a different tick: 2 substeps
    pl.step(b, 4.0, 2, 1e-4, DEFAULT.to_array())
    np.testing.assert_array_equal(a, b)
    a[pl.S_X] = DEFAULT.contact_m + 0.01
    assert plant.force_N(a) == pytest.approx(450.0)


@pytest.mark.parametrize("dt_s", [1.5e-4, 5e-5, 0.0, 1.00001e-3])
def test_plant_step_rejects_a_tick_that_is_not_whole_substeps(dt_s: float) -> None:
    plant = pl.Plant(DEFAULT)
    with pytest.raises(ValueError, match="whole number of substeps"):
        plant.step(plant.new_state(), 0.0, dt_s)


def test_stick_tau_must_not_be_shorter_than_the_substep() -> None:
    bad = dataclasses.replace(DEFAULT, friction=FrictionParams(stick_tau_s=5e-5))
    with pytest.raises(ConfigError, match="stick_tau_s"):
        pl.Plant(bad)
    # paper_clamp does not use it.
    pl.Plant(dataclasses.replace(DEFAULT, friction=FrictionParams("paper_clamp", stick_tau_s=5e-5)))


@pytest.mark.parametrize("model", ["karnopp_hold", "paper_clamp", "viscous_only"])
def test_friction_model_from_yaml(model: str) -> None:
    params = build(PlantParams, {"friction": {"model": model}}, "plant")
    assert params.friction.model == model
    assert params.to_array()[pl.P_HOLD] == (1.0 if model == "karnopp_hold" else 0.0)
    assert params.to_array()[pl.P_KARNOPP] == (0.0 if model == "viscous_only" else 1.0)


def test_unknown_friction_model_is_refused_in_one_line() -> None:
    with pytest.raises(ConfigError) as e:
        build(PlantParams, {"friction": {"model": "karnopp"}}, "plant")  # the old name
    assert str(e.value) == ("plant.friction.model = 'karnopp': expected one of karnopp_hold, "
                            "paper_clamp, viscous_only")
    with pytest.raises(ConfigError, match="plant.friction.model"):
        dataclasses.replace(DEFAULT, friction=FrictionParams("stribeck")).check("plant")  # type: ignore[arg-type]
