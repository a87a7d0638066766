"""The twin's fast path (issue 12) changes nothing: fates planned ahead equal fates offered one by one.

``run_cores`` decides the per-packet models' fates for a whole stretch at once (the channel's
``plan``) and steps the cores without calling the channel per packet; ``planned=False`` drives the
same channel through offer / advance. Every trace value, every statistic, every fate must be the
same -- to the last bit, not approximately -- for each model that plans, with delays, jitter and
schedules, one way and two, across the segments a long trial is cut into.
"""

from __future__ import annotations

import numpy as np
import pytest

from master.core import MASTER_TRACE_COLUMNS
from netem.link import Direction
from testbed.scenario import load_scenario
from testbed.twin import build_cores, run_cores

SCENARIOS = [
    ("S3", []),  # phy, static radio, no delay: the alternating loop
    ("S3", ["traffic.slave_phase=0"]),
    ("S3", ["traffic.directions=s2m"]),
    ("S3", ["traffic.slave_phase=0", "channel.delay_s=1e-13"]),  # "zero" delay through the queued loop
    ("walk-away", ["duration_s=2"]),  # phy with a distance schedule
    ("bernoulli20", ["channel.delay_s=0.0025"]),  # a delay of 2.5 periods: the queued loop
    ("fig8-ramp", []),  # a loss schedule
    ("bernoulli20", ["channel.jitter_s=0.004", "channel.jitter_dist=exponential", "channel.delay_s=0.001"]),
    ("bernoulli20", ["channel.jitter_s=0.003", "channel.schedule.delay_s=[[0, 0.0], [2, 0.01]]",
                     "traffic.directions=m2s"]),
    # lands on the receiver's ticks with phase 0 (k ms + 5 ms vs (k + 5) ms: the 1 ps rule)
    ("defaults", ["channel.model=delay", "channel.delay_s=0.005", "traffic.slave_phase=0"]),
    ("defaults", ["channel.model=ideal"]),
    ("burst", []),  # Gilbert-Elliott: a chain stepped per frame (its plan once raised NotImplementedError)
    ("burst", ["channel.schedule.burst.p_gb=[[0, 0.01], [1, 0.2]]", "channel.delay_s=0.002"]),
]


def _run(scn, planned: bool, record_fates: bool = True):
    cores = build_cores(scn, 7, record=True, record_fates=record_fates)
    # segments, as a long trial runs: frames in flight cross them, and a cut between a master tick
    # and its slave tick (0.3702 s) makes the next segment start with the slave's (the queued loop)
    for t_end in (0.37, 0.3702, 1.0, 2.0):
        run_cores(cores, t_end, planned=planned)
    return cores


@pytest.mark.parametrize("name, over", SCENARIOS, ids=[f"{n}-{'-'.join(o)}" for n, o in SCENARIOS])
def test_planned_fates_equal_offered_fates(name, over):
    scn = load_scenario(name, over)
    fast, slow = _run(scn, True), _run(scn, False)
    np.testing.assert_array_equal(fast.master.trace, slow.master.trace)  # every row, every float
    np.testing.assert_array_equal(fast.slave.trace, slow.slave.trace)
    for d in Direction:
        a, b = fast.channel.stats[d], slow.channel.stats[d]
        assert (a.offered, a.delivered, a.lost) == (b.offered, b.delivered, b.lost), d
        assert a.delay_s == b.delay_s, d
        assert fast.channel.line.in_flight(d) == slow.channel.line.in_flight(d)  # type: ignore[attr-defined]
    fa, fb = fast.channel.fates.to_arrays(), slow.channel.fates.to_arrays()  # type: ignore[attr-defined]
    for k in fa:
        np.testing.assert_array_equal(fa[k], fb[k], err_msg=k)
    assert len(fa["seq"]) > 0


@pytest.mark.parametrize("name, over", SCENARIOS, ids=[f"{n}-{'-'.join(o)}" for n, o in SCENARIOS])
def test_planning_a_direction_at_a_time_decides_the_same_fates(name, over):
    # without a fate log (a study's trials) the twin plans each direction on its own, not the two
    # interleaved: every trace value and statistic is the interleaved plan's
    scn = load_scenario(name, over)
    each, merged = _run(scn, True, record_fates=False), _run(scn, True)
    np.testing.assert_array_equal(each.master.trace, merged.master.trace)
    np.testing.assert_array_equal(each.slave.trace, merged.slave.trace)
    for d in Direction:
        a, b = each.channel.stats[d], merged.channel.stats[d]
        assert (a.offered, a.delivered, a.lost, a.delay_s) == (b.offered, b.delivered, b.lost, b.delay_s), d
        assert each.channel.line.in_flight(d) == merged.channel.line.in_flight(d)  # type: ignore[attr-defined]
    assert sum(s.offered for s in each.channel.stats.values()) > 0


def test_a_trace_with_nan_compares_equal_only_nan_for_nan():
    # the master that never hears the slave records NaN for x_s* (nothing received yet):
    # assert_array_equal takes NaN for NaN at the same place, and a number there would differ
    scn = load_scenario("S3", ["traffic.directions=m2s"])  # the master never hears the slave
    fast, slow = _run(scn, True), _run(scn, False)
    a, b = fast.master.trace, slow.master.trace
    assert np.isnan(a[:, MASTER_TRACE_COLUMNS.index("xs_rx_m")]).all()
    np.testing.assert_array_equal(a, b)
    b = b.copy()
    b[-1, MASTER_TRACE_COLUMNS.index("xs_rx_m")] = 0.3
    with pytest.raises(AssertionError):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("sets", [[], ["control.scheme=wave", "control.loss_handling=passive"],
                                  ["control.scheme=tdpa"], ["control.scheme=4ch", "master.hand=impedance"],
                                  ["channel.model=bernoulli", "channel.loss=0.3", "control.loss_handling=kalman"]])
def test_the_compiled_alternating_loop_is_the_python_loop_to_the_last_bit(sets, monkeypatch):
    from testbed import twin

    scn = load_scenario("S3", ["duration_s=3", *sets])
    monkeypatch.setattr(twin, "COMPILED_LOOP", False)
    a = twin.run_trial(scn, seed=2)
    monkeypatch.setattr(twin, "COMPILED_LOOP", True)
    b = twin.run_trial(scn, seed=2)
    for side in ("master", "slave"):
        for k, v in getattr(a, side).items():
            assert np.array_equal(v, getattr(b, side)[k], equal_nan=True), (side, k)
    assert a.summary()["packets"] == b.summary()["packets"]
