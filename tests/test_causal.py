"""Causal time in the testbed: a receiver applies each packet at the tick the twin would, however
late its ticks run (common/rt/periodic.py PeriodicNode.apply_due)."""

from __future__ import annotations

import math
from collections import deque

from common.messages import FateNotice, MasterState, SlaveState
from common.rt.periodic import PeriodicNode
from common.traffic import TrafficParams
from common.wire import SeqWindow


def _receiver(peer_ticks_first: bool) -> PeriodicNode:
    """A PeriodicNode with only what apply_due touches (no sockets, no files)."""
    n = object.__new__(PeriodicNode)
    n.peer_ticks_first = peer_ticks_first
    n.counters = {}
    n._pending = deque()
    n._prev_tick_s = -math.inf
    n._host_late = 0
    n._causal = True  # an orchestrated run: one epoch for all
    n.traffic = TrafficParams()  # 1 kHz, slave half a period after the master
    n._peer_t0_s = 0.0 if peer_ticks_first else n.traffic.slave_t0_s
    n._evidence = -1
    n._seq = SeqWindow(n.traffic.period_s)
    n._held = deque()
    n._suspended_at = None
    n.clock = type("C", (), {"of_ns": staticmethod(lambda ns: ns * 1e-9)})()
    n.rx = []
    n.got = []
    n.deliver = lambda msg, now_s: n.got.append((msg.seq, now_s)) or True  # type: ignore[method-assign]
    return n


def test_a_catch_up_tick_takes_only_what_was_due_by_its_intended_instant():
    # The slave (ticks at k + 0.5 ms) was descheduled; when it runs again its socket holds master
    # packets up to 52 ms ahead. Its first catch-up tick (intended 1.5 ms) must take only seq <= 1.
    n = _receiver(peer_ticks_first=True)
    for k in range(53):
        n._pending.append((k * 1e-3, MasterState(k, k * 1e-3, 0.3, 0.0), 0.0525, 0.0))
    n.apply_due(0.0015)
    assert [s for s, _ in n.got] == [0, 1]
    assert n.got[1][1] == 1e-3  # the core sees the intended arrival, as in the twin
    n.apply_due(0.0025)
    assert [s for s, _ in n.got] == [0, 1, 2] and len(n._pending) == 50
    assert n._host_late == 0  # every packet was there when its tick drained


def test_a_zero_delay_packet_sent_at_the_receivers_own_instant_follows_the_twins_order():
    # Twin order at one instant: deliveries, master tick, zero-delay m2s, slave tick. So the slave
    # takes a master packet from its own instant; the master does not take a slave packet from its.
    slave = _receiver(peer_ticks_first=True)
    slave._pending.append((1e-3, MasterState(0, 1e-3, 0.3, 0.0), 0.0, 0.0))
    slave.apply_due(1e-3)
    assert len(slave.got) == 1
    master = _receiver(peer_ticks_first=False)
    master._pending.append((1e-3, SlaveState(0, 1e-3, 0.3, 1.0), 0.0, 0.0))
    master.apply_due(1e-3)
    assert master.got == []
    master.apply_due(2e-3)
    assert master.got == [(0, 1e-3)]
    # a delayed packet due exactly at the master's instant (sent earlier) is taken at that instant
    master._pending.append((3e-3, SlaveState(1, 1.5e-3, 0.3, 1.0), 0.0, 0.0))
    master.apply_due(3e-3)
    assert master.got[-1] == (1, 3e-3)


def test_a_packet_that_arrives_after_its_tick_is_counted_host_late():
    n = _receiver(peer_ticks_first=True)
    n.apply_due(0.5e-3)  # nothing there yet: the sender ran late
    n._pending.append((0.0, MasterState(0, 0.0, 0.3, 0.0), 0.004, 0.004))
    n.apply_due(1.5e-3)
    assert n._host_late == 1 and n.rx[-1][-1] == 1


def test_a_receiver_knows_when_it_holds_the_fate_of_every_packet_its_tick_needs():
    # The master's tick at 3 ms needs the slave's tick at 2.5 ms (seq 2); the slave's tick at
    # 3.5 ms needs the master's at 3 ms (seq 3).
    master, slave = _receiver(False), _receiver(True)
    assert master.needed_seq(3e-3) == 2 and slave.needed_seq(3.5e-3) == 3
    assert master.needed_seq(0.0) == -1 and master.fates_known(0.0)
    assert not master.fates_known(3e-3)
    master._on_notice(FateNotice(2, 2.5e-3, 2.5e-3, True), 2.6e-3)  # the channel dropped it: nothing to wait for
    assert master.fates_known(3e-3)
    # a frame held by the channel (delay) until 3.9 ms: not needed at 3 ms, needed at 4 ms
    master._on_notice(FateNotice(3, 3.5e-3, 3.9e-3, False), 3.6e-3)
    assert master.fates_known(3e-3) and not master.fates_known(4e-3)


def test_the_status_says_how_far_the_schedule_is_behind_the_clock():
    """host_status ``behind_s``: the run time against the next tick's intended instant; nothing
    once every tick ran (the drain after the traffic is not a delay)."""
    from common.histogram import Samples

    n = _receiver(peer_ticks_first=True)
    n.duration_s, n._late_ticks, n._send_err = 10.0, 0, Samples()
    now = {"s": 7.5}
    n.clock = type("C", (), {"now_s": staticmethod(lambda: now["s"])})()
    n.core = type("Core", (), {"next": 4.25, "next_deadline_s": lambda self: self.next})()
    assert n.host_status()["host"]["behind_s"] == 3.25
    n.core.next = 7.6  # ahead of the clock: waiting for its deadline
    assert n.host_status()["host"]["behind_s"] == 0.0
    n.core.next, now["s"] = 10.0, 10.2  # every tick ran, the netem is draining
    assert n.host_status()["host"]["behind_s"] == 0.0


def test_a_node_behind_the_clock_stays_up_for_its_last_ticks_within_the_grace():
    """realtime.late_grace_s bounds how much longer than its duration a late run goes on."""
    from common.rt.params import RealtimeParams
    from common.traffic import DRAIN_S

    n = _receiver(peer_ticks_first=True)
    n.duration_s = 10.0
    n.core = type("Core", (), {"next": 9.0, "next_deadline_s": lambda self: self.next})()
    n.hot = type("Hot", (), {"end_s": 10.0 + DRAIN_S + 0.05})()
    n.rt = RealtimeParams(late_grace_s=5.0)
    n.stay_up_behind(8.0)  # far from the end: nothing to do yet
    assert n.hot.end_s == 10.0 + DRAIN_S + 0.05
    n.stay_up_behind(12.0)  # past the duration, ticks still owed
    assert n.hot.end_s == 12.0 + DRAIN_S + 0.05
    n.stay_up_behind(14.99)
    assert n.hot.end_s == 10.0 + DRAIN_S + 5.0  # the grace is the cap
    n.core.next = 10.0  # every tick ran: the end stays where it is
    n.stay_up_behind(20.0)
    assert n.hot.end_s == 10.0 + DRAIN_S + 5.0
    n.rt, n.hot.end_s, n.core.next = RealtimeParams(late_grace_s=0.0), 10.0 + DRAIN_S + 0.05, 9.0
    n.stay_up_behind(10.1)  # no grace: stop on time
    assert n.hot.end_s == 10.0 + DRAIN_S
    n.rt, n.hot.end_s = RealtimeParams(), 10.0 + DRAIN_S + 0.05
    n.stay_up_behind(45.0)  # the default: twice the duration, at least 30 s
    assert n.hot.end_s == 10.0 + DRAIN_S + 30.0
    assert RealtimeParams().grace_s(3600.0) == 7200.0
