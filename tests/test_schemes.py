"""The control schemes (common/schemes/), in virtual time: each shows what its source proves.

The twin runs the same compiled cores as the real-time testbed, so these hold there too (the
wall-clock checks of every scheme are in tests/test_schemes_realtime.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.control import ControlParams
from common.errors import ConfigError
from common.messages import MasterState, SlaveState
from common.schemes import REGISTRY
from common.schemes import context as sc
from common.schemes.setup import configure, fields
from master.core import MasterCore
from master.device import MasterParams
from slave.core import SlaveCore
from slave.plant import Plant, PlantParams
from testbed.energy import stored_energy
from testbed.scenario import load_scenario
from testbed.twin import run_trial

TOL_J = 1e-9  # float rounding of sums of ~1e4 products of order 1 J


def trial(sets: list[str], seed: int = 1, T: float = 10.0):
    return run_trial(load_scenario("S3", [f"duration_s={T:g}", *sets]), seed=seed)


def stored(res) -> np.ndarray:
    m, s = res.master, res.slave
    P = res.scenario.traffic.period_s
    return stored_energy(m["t_s"], m["fport_N"] * m["vport_m_per_s"], s["t_s"], s["fport_N"] * s["vport_m_per_s"], P)[1]


# --- wave variables: passive for any constant delay, and with zero-fill or passive fill under loss ---

WAVE = ["control.scheme=wave"]


def test_wave_channel_is_passive_over_a_constant_delay():
    res = trial(WAVE + ["channel.model=delay", "channel.delay_s=0.05"])
    e = stored(res)
    assert e.min() >= -TOL_J  # at every sample of either port
    assert e.max() > 0.1  # the waves in flight hold energy: the check is not vacuous
    assert res.energy is not None and res.energy.passive


@pytest.mark.parametrize("fill", ["zero", "passive"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_wave_channel_stays_passive_under_loss_with_zero_or_passive_fill(fill, seed):
    res = trial(WAVE + [f"control.loss_handling={fill}", "channel.model=bernoulli", "channel.loss=0.3",
                        "channel.delay_s=0.05"], seed=seed)
    assert stored(res).min() >= -TOL_J
    obs = res.energy.observer_min_J  # what each side let out against what arrived
    assert obs is not None and min(obs.values()) >= -TOL_J


def test_holding_waves_creates_energy():
    """The known failure: a held wave is energy no packet brought. Each receiver lets out more wave
    energy than arrived (every seed); without the received waves' filter the channel as a whole
    then gives out more than it took in (most seeds)."""
    created, negative = [], 0
    for seed in (1, 2, 3, 4, 5):
        res = trial(WAVE + ["control.loss_handling=hold", "control.wave.filter_Hz=0", "channel.model=bernoulli",
                            "channel.loss=0.3"], seed=seed)
        created.append(min(res.energy.observer_min_J.values()))
        negative += stored(res).min() < -1e-3
    assert max(created) < -1.0  # joules, on every seed
    assert negative >= 3


def test_wave_transforms_are_the_power_balance():
    """One tick of each side by hand: the ports' powers are (u^2 - w^2)/2 at the master and the
    slave, from the waves each side used (b = 2e4, no filter)."""
    c = ControlParams(scheme="wave", wave=ControlParams().wave.__class__(b_Ns_per_m=2e4, filter_Hz=0.0))
    m = MasterCore(c, MasterParams(), _Hold(0.3, 0.05), 1e-3)
    m.on_slave_state(SlaveState(0, 0.0, -3.0, 0.3), 0.0)
    msg = m.tick(1e-3)
    b, w = 2e4, -3.0
    f_sl = b * 0.05 - math.sqrt(2 * b) * w
    u = math.sqrt(2 * b) * 0.05 - w
    assert msg.pay == pytest.approx((u, 0.3))
    assert m.fm_N == pytest.approx(min(3.3, 1e-3 * f_sl))
    row = m.trace[-1]
    assert row[8] * row[9] == pytest.approx((u * u - w * w) / 2)


# --- TDPA: the observer never below zero after its controller ---

TDPA_CASES = [["channel.model=bernoulli", f"channel.loss={p}"] for p in (0.0, 0.25, 0.5)]
TDPA_CASES += [["channel.model=burst", "channel.burst.p_gb=0.01", "channel.burst.p_bg=0.1"]]  # mean burst 10
TDPA_CASES += [["channel.model=delay", f"channel.delay_s={d}"] for d in (0.01, 0.05, 0.1)]


@pytest.mark.parametrize("over", ["pf", "pp"])
@pytest.mark.parametrize("case", TDPA_CASES, ids=lambda c: ",".join(x.split("=")[1] for x in c))
def test_tdpa_observers_stay_non_negative(over, case):
    res = trial(["control.scheme=tdpa", f"control.tdpa.over={over}", "traffic.payload_B=56", *case], T=5)
    obs = res.energy.observer_min_J
    assert obs is not None and min(obs.values()) >= -TOL_J, obs


def test_without_its_controller_the_observer_goes_negative():
    worst = min(min(trial(["control.scheme=tdpa", "control.tdpa.controller=false", *case], T=5)
                    .energy.observer_min_J.values()) for case in TDPA_CASES[:2])
    assert worst < -0.1  # joules: the pf loop alone gives out energy it never got


# --- position-position ---

def test_pp_has_no_steady_state_error_in_free_motion():
    c = ControlParams(scheme="pp")
    s = SlaveCore(c, Plant(PlantParams()), 1e-3)
    x0 = s.state[0]
    target = x0 + 0.02
    xs = []
    for k in range(4000):  # 4 s at 1 kHz, the master still at the target
        s.on_master_state(MasterState(k, k * 1e-3, target, 0.0), k * 1e-3)
        s.tick(k * 1e-3)
        xs.append(s.state[0])
    settled = np.array(xs[1000:]) - target
    # The piston hunts around the target by the friction's stick-slip (Karnopp, docs/plant.md), the
    # valve an integrator: no offset on average, and the cycle well under a millimetre.
    assert abs(settled.mean()) < 5e-5 and np.abs(settled).max() < 1e-3


def test_pp_felt_force_is_the_coupling_stiffness():
    c = ControlParams(scheme="pp")
    m = MasterCore(c, MasterParams(), _Hold(0.3520, 0.0), 1e-3)
    m.on_slave_state(SlaveState(0, 0.0, 0.3500, 0.0), 0.0)
    m.tick(1e-3)
    assert m.fm_N == pytest.approx(c.H * c.pp.Kp_N_per_m * 0.002)  # 0.8 N for 2 mm


# --- the loss handlings, one tick at a time ---

def _slave(handling: str, **kw) -> SlaveCore:
    return SlaveCore(ControlParams(loss_handling=handling, **kw), Plant(PlantParams()), 1e-3)


def _seen_after(s: SlaveCore, samples: list[tuple[int, float]], ticks: int) -> list[float]:
    """Feed (seq, x_m) at ticks seq, then tick on with nothing more: x_m as the law saw it."""
    out = []
    k = 0
    for seq, x in samples:
        s.on_master_state(MasterState(seq, seq * 1e-3, x, 0.0), seq * 1e-3)
        s.tick(k * 1e-3)
        k += 1
    for _ in range(ticks):
        s.tick(k * 1e-3)
        out.append(float(s.cf[sc.Y_SEEN]))
        k += 1
    return out


def test_hold_keeps_the_last_sample():
    assert _seen_after(_slave("hold"), [(0, 0.30), (1, 0.31)], 3) == [0.31] * 3


def test_extrapolate_continues_the_line_then_holds_at_the_cap():
    got = _seen_after(_slave("extrapolate", loss=ControlParams().loss.__class__(extrapolate_cap_ticks=2)),
                      [(0, 0.30), (1, 0.31)], 4)
    assert got == pytest.approx([0.32, 0.33, 0.33, 0.33])


def test_zero_fill_zeroes_efforts_and_holds_positions():
    s = SlaveCore(ControlParams(scheme="wave", loss_handling="zero"), Plant(PlantParams()), 1e-3)
    s.on_master_state(MasterState(0, 0.0, 2.5, 0.31), 0.0)
    s.tick(0.0)
    s.tick(1e-3)  # nothing new: the wave is zero, the position held
    assert s.cf[sc.Y_SEEN] == 0.0 and s.cf[sc.Y_SEEN + 1] == 0.31


def test_kalman_predicts_a_ramp_through_a_gap():
    """A constant-velocity predictor that has seen a ramp continues it; the steady state error on a
    ramp is zero for this model."""
    samples = [(k, 0.30 + 1e-4 * k) for k in range(200)]
    got = _seen_after(_slave("kalman"), samples, 5)
    assert got == pytest.approx([0.30 + 1e-4 * (199 + i) for i in range(1, 6)], abs=2e-7)


# --- the registry and the settings ---

def test_every_scheme_fits_the_wire_and_declares_its_loss_handlings():
    for name, s in REGISTRY.items():
        c = ControlParams(scheme=name)
        for d in ("m2s", "s2m"):
            assert 2 <= len(fields(c, d)) <= sc.NPAY
        assert set(s.loss_handlings) <= set(sc.LOSS_HANDLINGS)
        ci, cf = np.zeros(200, np.int64), np.zeros(400)
        configure(ci, cf, c, "slave", 1e-3, 0.3)  # every parameter block fits


@pytest.mark.parametrize("sets, key", [
    (["control.scheme=pf", "control.loss_handling=passive"], "control.loss_handling"),
    (["control.scheme=pf", "control.wave.b_Ns_per_m=10"], "control.wave.b_Ns_per_m"),
    (["control.scheme=wave", "control.G_N_per_m=2"], "control.G_N_per_m"),
    (["control.loss_handling=hold", "control.loss.extrapolate_cap_ticks=3"], "control.loss.extrapolate_cap_ticks"),
])
def test_a_setting_the_scheme_does_not_read_is_one_line(sets, key):
    with pytest.raises(ConfigError) as e:
        load_scenario("S3", sets)
    assert str(e.value).startswith(key)


class _Hold:
    def __init__(self, x: float, v: float) -> None:
        self.x, self.v = x, v

    def intention(self, t_s: float) -> tuple[float, float]:
        return self.x, self.v


# --- the deadband codec ---

def test_deadband_saves_four_in_five_datagrams_on_the_fig7_task_at_a_stated_cost():
    """k = 0.1, the default floors: at least 80 % fewer datagrams each way; the cost is MMO_F just
    past its lower threshold (docs/schemes.md), every other index below its lower threshold."""
    for seed in (1, 2, 3):
        res = trial(["channel.model=ideal", "control.send=deadband"], seed=seed, T=20)
        send = res.summary()["send"]
        assert send["m2s"]["saved"] >= 0.8 and send["s2m"]["saved"] >= 0.8
        assert res.stats[_m2s()].offered == send["m2s"]["sent"]  # the channel saw only what was sent
        th = res.scenario.indices.thresholds
        idx = res.indices.as_dict()
        assert all(idx[n] < th.for_index(n)[0] for n in idx if n != "mmo_F")
        assert idx["mmo_F"] < 15.0


def test_deadband_sends_a_heartbeat_within_the_watchdog():
    s = SlaveCore(ControlParams(send="deadband"), Plant(PlantParams()), 1e-3)
    sent = [k for k in range(300) if s.tick(k * 1e-3) is not None]  # at rest: nothing moves
    assert sent[0] == 0 and max(b - a for a, b in zip(sent, sent[1:], strict=False)) == 50  # 50 ms


def test_a_deadband_setting_without_the_deadband_is_one_line():
    with pytest.raises(ConfigError) as e:
        load_scenario("S3", ["control.deadband.k=0.2"])
    assert str(e.value).startswith("control.deadband")


def _m2s():
    from netem.link import Direction

    return Direction.M2S


# --- Lawrence's four channels ---

def test_4ch_transparent_set_tracks_the_environments_force_within_its_discretisation():
    """No delay, no loss, C2 = C3 = 1, C5 = C6 = 0. At each master tick the felt force is the
    environment force of the slave's tick half a period before plus the position coupling, to the
    last bit (unclamped); so against F_e at the master's own instant it is off by at most the
    coupling's share, Kc max|x_m - x_s,rx|, plus what F_e moves in half a period."""
    res = trial(["control.scheme=4ch", "channel.model=ideal", "traffic.payload_B=56"], T=10)
    m, s, c = res.master, res.slave, res.scenario.control
    P = res.scenario.traffic.period_s
    t = m["t_s"][1:]
    fs_rx = np.interp(t - P / 2, s["t_s"], s["fs_N"])  # exact: the slave ticks at t - P/2
    e = m["xm_m"][1:] - m["xs_rx_m"][1:]
    felt = m["fm_N"][1:] / c.H
    free = np.abs(m["fm_N"][1:]) < c.f_max_N
    assert np.allclose(felt[free], (fs_rx + c.fourch.Kc_N_per_m * e)[free], rtol=1e-12, atol=1e-9)
    fs_now = np.interp(t, s["t_s"], s["fs_N"])
    bound = c.fourch.Kc_N_per_m * np.abs(e).max() + np.abs(np.diff(s["fs_N"])).max() / 2
    assert np.abs(felt - fs_now)[free].max() <= bound + 1e-9
    assert res.indices.mmo_x < res.scenario.indices.thresholds.mmo_x_mm[0]  # the slave follows within 1 mm
    assert res.region == "acceptable"


def test_the_produced_energy_is_judged_where_its_thresholds_are_set():
    """pf's channel produces energy even at zero loss (docs/schemes.md): with a threshold below
    what it produces the trial is marginal for that alone, binding on produced_J; without one (the
    default) the region is the six indices' (the pins)."""
    plain = trial(["channel.model=ideal"], T=10)
    assert plain.region == "acceptable" and plain.energy.produced_J > 1.0
    per_window = plain.energy.produced_J  # 10 s: one window
    judged_ = trial(["channel.model=ideal", f"indices.thresholds.produced_J=[{per_window / 2},{per_window * 2}]"], T=10)
    assert judged_.region == "marginal"
    assert judged_.summary()["binding"] == {"lower": ["produced_J"], "upper": []}
    assert judged_.indices == plain.indices
