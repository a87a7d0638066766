"""Master side: the scripted task, replay, the hand model (Eq. 2) and the master force (Eq. 16)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.control import ControlParams
from common.errors import InputFileError
from common.messages import SlaveState
from master.core import MasterCore, hand_step
from master.device import DeviceParams, MasterParams
from master.operator import ReplayedTrajectory, ScriptedTask, ScriptParams, read_trajectory_csv


def task(seed: int = 1, **kw) -> ScriptedTask:
    return ScriptedTask(ScriptParams(**kw), contact_m=0.35, ks_N_per_m=45e3, rng=np.random.default_rng(seed))


def test_script_cycles_durations_and_turning_points():
    t = task()
    cycles = t.cycles(60.0)
    durations = [d for _, d, _ in cycles]
    assert all(1.0 <= d <= 4.0 for d in durations)
    assert [k for _, _, k in cycles[:4]] == ["free", "contact", "free", "contact"]
    # Turning points: half-way through each cycle; a contact cycle aims at 2100 N on 45 kN/m.
    s, d, _ = cycles[1]
    x_peak, v_peak = t.intention(s + d / 2)
    assert x_peak == pytest.approx(0.35 + 2100 / 45e3, abs=1e-12)
    assert v_peak == pytest.approx(0.0, abs=1e-9)
    s, d, _ = cycles[0]
    assert t.intention(s + d / 2)[0] == pytest.approx(0.34)
    assert t.intention(0.1) == (0.30, 0.0)  # holding at home before the first cycle
    assert t.intention(s + d)[0] == pytest.approx(0.30)


def test_script_velocity_is_the_derivative_of_position():
    t = task(seed=5)
    for tq in np.linspace(0.6, 20.0, 57):
        h = 1e-6
        num = (t.intention(tq + h)[0] - t.intention(tq - h)[0]) / (2 * h)
        assert t.intention(tq)[1] == pytest.approx(num, abs=1e-5)


def test_script_is_deterministic_per_seed_and_differs_across_seeds():
    a, b, c = task(3), task(3), task(4)
    ts = np.linspace(0, 30, 301)
    xa = [a.intention(x)[0] for x in ts]
    assert xa == [b.intention(x)[0] for x in ts]
    assert xa != [c.intention(x)[0] for x in ts]


def test_replay_interpolates_holds_and_loops(tmp_path):
    f = tmp_path / "traj.csv"
    f.write_text("t_s,xm_m\n0,0.30\n1,0.32\n2,0.30\n")
    r = ReplayedTrajectory.from_csv(f)
    assert r.intention(0.5) == pytest.approx((0.31, 0.02))
    assert r.intention(1.5) == pytest.approx((0.31, -0.02))
    assert r.intention(5.0) == (0.30, 0.0)
    looped = ReplayedTrajectory.from_csv(f, loop=True)
    assert looped.intention(2.5)[0] == pytest.approx(0.31)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("t,x\n0,1\n", "no column 't_s'"),
        ("t_s,xm_m\n0,0.3\n0,0.31\n", ":3: t_s=0.0 does not increase"),
        ("t_s,xm_m\n0,0.3\n1,abc\n", ":3: t_s='1', xm_m='abc': not numbers"),
        ("t_s,xm_m\n0,0.3\n1,nan\n", "non-finite"),
        ("t_s,xm_m\n0,0.3\n", "at least two rows"),
    ],
)
def test_replay_file_errors_are_one_line(tmp_path, text, needle):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(InputFileError) as ei:
        read_trajectory_csv(f)
    assert needle in str(ei.value) and "\n" not in str(ei.value)


class Hold:
    """An operator who holds still at x."""

    def __init__(self, x: float) -> None:
        self.x = x

    def intention(self, t_s: float) -> tuple[float, float]:
        return self.x, 0.0


def test_master_force_is_eq16_with_clamp_and_zero_before_data():
    c = ControlParams(H=1e-3, G_N_per_m=1.5, f_max_N=3.3)
    m = MasterCore(c, MasterParams(), Hold(0.36), 1e-3)
    m.tick(0.0)
    assert m.fm_N == 0.0  # nothing heard from the slave yet
    m.on_slave_state(SlaveState(0, 0.0, 0.355, 450.0), 0.0)
    m.tick(1e-3)
    assert m.fm_N == pytest.approx(1e-3 * 450.0 + 1.5 * (0.36 - 0.355))
    m.on_slave_state(SlaveState(1, 1e-3, 0.40, 9000.0), 1e-3)
    m.tick(2e-3)
    assert m.fm_N == 3.3  # clamped to what an Omni renders
    # An older packet arriving late (reordered) must not move the held slave data backwards.
    m.on_slave_state(SlaveState(0, 0.0, 0.355, 450.0), 2e-3)
    assert m.fs_rx_N == 9000.0


def test_master_ticks_on_an_absolute_schedule_and_numbers_its_messages():
    m = MasterCore(ControlParams(), MasterParams(), Hold(0.3), 1e-3)
    msgs = [m.tick(m.next_deadline_s()) for _ in range(1000)]
    assert [x.seq for x in msgs] == list(range(1000))
    assert msgs[-1].t_s == 999 * 1e-3  # t0 + k * period, no accumulated drift
    assert m.next_deadline_s() == 1.0


def test_hand_settles_on_intention_and_yields_to_force_by_f_over_kh():
    p = DeviceParams(m_kg=0.3, c_Ns_per_m=6.0, kh_N_per_m=300.0, fb_N=0.0)
    x = v = 0.0
    for _ in range(5000):
        x, v = _hand(p, x, v, 1e-3, 0.01, 0.0)
    assert x == pytest.approx(0.01, abs=1e-9)
    for _ in range(5000):
        x, v = _hand(p, x, v, 1e-3, 0.01, 2.0)  # a steady 2 N rendered against the operator
    assert x == pytest.approx(0.01 - 2.0 / 300.0, abs=1e-9)


def test_backdrive_friction_opposes_motion_up_to_its_magnitude():
    p = DeviceParams(m_kg=0.3, c_Ns_per_m=0.0, kh_N_per_m=0.0, fb_N=0.26, fb_v_m_per_s=1e-3)
    _, v = _hand(p, 0.0, 0.1, 1e-4, 0.0, 0.0)
    assert (v - 0.1) / 1e-4 == pytest.approx(-0.26 * math.tanh(100) / 0.3, rel=1e-9)


def _hand(p: DeviceParams, x: float, v: float, dt: float, x_int: float, fm: float) -> tuple[float, float]:
    """One step of the compiled Eq. 2 device (master/core.py), intention at rest."""
    return hand_step(x, v, dt, x_int, 0.0, fm, p.m_kg, p.c_Ns_per_m, p.kh_N_per_m, p.fb_N, p.fb_v_m_per_s)


def test_impedance_master_maps_device_and_slave_frames():
    mp = MasterParams(hand="impedance", scale=2.0, offset_m=0.30)
    assert mp.to_slave(0.025) == pytest.approx(0.35)
    assert mp.to_device(mp.to_slave(0.0123)) == pytest.approx(0.0123)
    m = MasterCore(ControlParams(), mp, Hold(0.34), 1e-3)
    for _ in range(5000):
        m.tick(m.next_deadline_s())
    assert m.xm_m == pytest.approx(0.34, abs=1e-6)  # slave frame, settled on the intention


def test_the_intention_table_asks_the_source_at_each_tick_in_tick_order(monkeypatch):
    """master/node.py `IntentionTable`: what the compiled ticks read is what the twin's ticks ask
    the source, at the same instants (t0 + k * period, the cores' own floats), in the same order
    -- whole at set-up, or a chunk at a time for a long run."""
    from master.node import IntentionTable

    P, T = 2e-4, 3.0
    times = 0.0 + np.arange(round(T / P)) * P
    expected = [task(seed=7).intention(t) for t in times.tolist()]
    whole = IntentionTable(task(seed=7), 0.0, P, T)
    assert (whole.k0, len(whole.x)) == (0, len(times))
    assert list(zip(whole.x.tolist(), whole.v.tolist(), strict=True)) == expected
    monkeypatch.setattr(IntentionTable, "SETUP_TICKS", 1000)
    monkeypatch.setattr(IntentionTable, "AHEAD_S", 0.1)
    chunked = IntentionTable(task(seed=7), 0.0, P, T)
    got: list[tuple[float, float]] = []
    k = 0
    while k < chunked.n:
        i = k - chunked.k0  # what was read before k0 is dropped
        n = min(317, len(chunked.x) - i)
        assert i >= 0 and n >= 1
        got += list(zip(chunked.x[i:i + n].tolist(), chunked.v[i:i + n].tolist(), strict=True))
        k += n
        chunked.fill(k, k + chunked.ahead)
    assert got == expected
    assert len(chunked.x) <= 2 * chunked.ahead  # bounded, however long the run


@pytest.mark.parametrize("seed", [1, 2, 7])
def test_the_scripts_intentions_in_one_call_are_the_per_instant_ones_to_the_bit(seed):
    """master/strokes.py computes the raised cosine compiled for the twin and the real-time master's
    table: every float must be what ``intention`` gives at that instant (the pins rest on it), and
    the cycles drawn must be the same draws."""
    from common.traffic import tick_times

    t = tick_times(0.0, 1e-3, 25.0)
    one, many = task(seed), task(seed)
    x, v = many.intentions(t)
    ref = np.array([one.intention(tk) for tk in t.tolist()])
    np.testing.assert_array_equal(x, ref[:, 0])
    np.testing.assert_array_equal(v, ref[:, 1])
    assert many.cycles(25.0) == one.cycles(25.0) and len(one.cycles(25.0)) > 3
    assert np.ptp(x) > 0.01  # strokes, not the hold alone
    # and asked again in pieces, after the whole (the table's refills), nothing moves
    x2, _ = many.intentions(t[12_000:12_500])
    np.testing.assert_array_equal(x2, ref[12_000:12_500, 0])
