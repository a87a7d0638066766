"""The real-time netem's fate table (netem/fate_table.py) against the twin's channel, frame by frame.

The netem plans a direction at a time, in chunks, ahead of its sender, and settles what its
sender has passed; the twin's channel decides the same frames one offer at a time. Every frame the
netem saw must get the twin's outcome and delivery time (and power), bit for bit, also when some
frames never reached the netem -- which, offered frame by frame, would have shifted every later
draw of their direction.
"""

from __future__ import annotations

import numpy as np
import pytest

from netem.channel_sim import build_model, run_channel
from netem.fate_table import PLAN_AHEAD_S, PLAN_BULK_S, PLAN_SETUP_FRAMES, FateTable
from netem.link import Direction
from netem.trace import concat_columns, take_rows, time_order
from testbed.scenario import load_scenario

CASES = [
    ("S3", ["traffic.rate_hz=5000"]),  # phy, static radio, zero delay
    ("walk-away", []),  # phy with a distance schedule
    ("bernoulli20", ["channel.delay_s=0.002", "channel.jitter_s=0.001"]),  # a delay line with jitter
    ("burst", ["channel.schedule.burst.p_gb=[[0, 0.01], [1, 0.2]]"]),  # a chain per direction
    ("S3", ["traffic.directions=s2m"]),  # one direction planned
]
T_S = 6.0  # over twice what the table holds at once (below)


def _as_netem(name: str, over: list[str], skip: float, seed: int = 3, setup_frames: int = 0):
    """Offer every frame to a FateTable as the netem does (flushing every 0.1 s of traffic), each
    lost before the netem with probability ``skip``; the settled and final records, time-ordered.
    Planned a chunk at a time (``setup_frames`` 0: the way of a run too long to plan at set-up)."""
    scn = load_scenario(name, over, seed=seed)
    table = FateTable(build_model(scn.channel, seed, scn.traffic.rate_hz), scn.traffic, T_S, setup_frames)
    rng = np.random.default_rng(0)
    offered: dict[int, list[int]] = {int(d): [] for d in table.dirs}
    newest: dict = {d: None for d in table.dirs}
    per_flush = round(0.1 / scn.traffic.period_s)
    most_ahead = 0
    for first in range(0, round(T_S / scn.traffic.period_s), per_flush):
        for d, p in table.dirs.items():
            for k in range(first, first + per_flush):
                if k >= p.end:
                    table.plan_to(p, k)
                if k >= p.end:
                    break  # past the run's ticks
                if rng.random() < skip:
                    continue
                table.count_offered(d, k - p.base)
                offered[int(d)].append(k)
                newest[d] = k
            most_ahead = max(most_ahead, p.n)
        table.keep_ahead(newest)
    parts = [c for c in (table.take_settled(), table.take_all()) if c is not None]
    return scn, table, time_order(concat_columns(parts)), offered, most_ahead


@pytest.mark.parametrize("name, over", CASES, ids=[f"{n}-{'-'.join(o)}" for n, o in CASES])
def test_planned_fates_are_the_twins_for_every_frame_that_reached_the_netem(name, over):
    scn, table, got, offered, most_ahead = _as_netem(name, over, skip=0.01)
    _assert_the_twins(scn, table, got, offered)
    # settled chunks leave memory: held are the newest frame's chunk, the plan ahead of it and one
    # flush of traffic, not the whole run
    held_s = PLAN_AHEAD_S + 2 * PLAN_BULK_S + 0.1
    assert most_ahead <= held_s / scn.traffic.period_s + 1 and held_s < T_S / 2


def test_a_run_short_enough_is_planned_whole_at_set_up_and_nothing_while_it_runs():
    scn, table, got, offered, most_ahead = _as_netem("S3", ["traffic.rate_hz=5000"], skip=0.01,
                                                     setup_frames=PLAN_SETUP_FRAMES)
    assert all(p.done for p in table.dirs.values())  # planned at once; held whole until the end:
    assert most_ahead == round(T_S / scn.traffic.period_s)
    _assert_the_twins(scn, table, got, offered)


def _assert_the_twins(scn, table: FateTable, got: dict, offered: dict) -> None:
    twin = run_channel(scn.channel, scn.traffic, 3, T_S).fates.to_arrays()
    assert set(offered) == {int(d) for d in table.dirs}
    for d, seqs in offered.items():
        mine = got["direction"] == d
        assert got["seq"][mine].tolist() == seqs  # one record per frame offered, none for the others
        rows = np.flatnonzero(twin["direction"] == d)
        rows = rows[np.isin(twin["seq"][rows], seqs)]
        np.testing.assert_array_equal(got["outcome"][mine], twin["outcome"][rows])
        np.testing.assert_array_equal(got["t_deliver_s"][mine], twin["t_deliver_s"][rows])  # NaN == NaN here
        np.testing.assert_array_equal(got["t_enqueue_s"][mine], twin["t_enqueue_s"][rows])
        st = table.stats[Direction(d)]
        assert st.offered == len(seqs)
        assert st.lost_total == int((got["outcome"][mine] != 0).sum()) > 0
    if len(twin["rx_dBm"]):  # phy: each kept record's power is its own frame's
        keep = np.isin(twin["seq"] * 2 + twin["direction"], got["seq"] * 2 + got["direction"])
        np.testing.assert_array_equal(got["rx_dBm"], take_rows(twin, np.flatnonzero(keep))["rx_dBm"])


def test_a_sender_that_jumps_ahead_is_planned_on_the_spot_and_the_run_ends_at_its_last_tick():
    scn = load_scenario("S3", seed=1)
    table = FateTable(build_model(scn.channel, 1, scn.traffic.rate_hz), scn.traffic, 5.0, setup_frames=0)
    p = next(iter(table.dirs.values()))
    table.plan_to(p, 4321)  # 4.3 s in: beyond what was planned ahead
    assert p.end > 4321 and p.t_offer[4321 - p.base] == 4.321
    table.plan_to(p, 10**6)
    assert p.done and p.end == 5000  # the run's ticks, no more
