"""Causal time in the testbed: a receiver applies each packet at the tick the twin would, however
late its ticks run (common/rt/periodic.py PeriodicNode.apply_due, common/rt/kernels.py)."""

from __future__ import annotations

import socket

import pytest

from common.messages import MasterState, SlaveState
from common.rt.periodic import PeriodicNode
from common.rt.tick import TickKernel
from common.traffic import TrafficParams
from common.wire import (
    LIMITS,
    MSG_MASTER_STATE,
    MSG_SLAVE_STATE,
    encode_master,
    encode_notice,
    encode_slave,
    rx_buffer_B,
    with_due,
)

B = 50  # the run's datagram length
_SOCKETS: list[socket.socket] = []


@pytest.fixture(autouse=True)
def _close_sockets():
    yield
    while _SOCKETS:
        _SOCKETS.pop().close()


def _receiver(peer_ticks_first: bool) -> PeriodicNode:
    """A PeriodicNode with only its compiled receive (no files, a socket nothing sends to); its
    core's deliveries are recorded in ``got``."""
    n = object.__new__(PeriodicNode)
    n.peer_ticks_first = peer_ticks_first
    n.counters = {}
    n.traffic = TrafficParams()  # 1 kHz, slave half a period after the master
    n._refused = 0
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    _SOCKETS.append(sock)
    n.peer_addr = ("127.0.0.1", 9)
    n.kern = TickKernel(sock, n.peer_addr, size_B=B, rx_B=rx_buffer_B(B),
                        expect=MSG_MASTER_STATE if peer_ticks_first else MSG_SLAVE_STATE,
                        sends=MSG_SLAVE_STATE if peer_ticks_first else MSG_MASTER_STATE, limits=LIMITS,
                        period_s=n.traffic.period_s, peer_t0_s=0.0 if peer_ticks_first else n.traffic.slave_t0_s,
                        peer_first=peer_ticks_first, causal=True, budget_s=0.0, offset_ns=0)  # an orchestrated run
    n.got = []
    n.deliver = lambda msg, now_s: n.got.append((msg.seq, now_s)) or True  # type: ignore[method-assign]
    n.message = MasterState if peer_ticks_first else SlaveState  # type: ignore[method-assign]
    return n


def _queue(n: PeriodicNode, seq: int, t_tick: float, t_due: float, received: float = 0.0, sent: float = 0.0) -> None:
    """A packet drained at ``received``, due at ``t_due``: as the tick's drain queues it."""
    msg = MasterState(seq, t_tick, 0.3, 0.0) if n.peer_ticks_first else SlaveState(seq, t_tick, 0.3, 1.0)
    enc = encode_master if n.peer_ticks_first else encode_slave
    n.kern.offer(with_due(enc(msg, 0, B), t_due), True, received, sent)


def test_a_catch_up_tick_takes_only_what_was_due_by_its_intended_instant():
    # The slave (ticks at k + 0.5 ms) was descheduled; when it runs again its socket holds master
    # packets up to 52 ms ahead. Its first catch-up tick (intended 1.5 ms) must take only seq <= 1.
    n = _receiver(peer_ticks_first=True)
    for k in range(53):
        _queue(n, k, k * 1e-3, k * 1e-3, received=0.0525)
    n.apply_due(0.0015)
    assert [s for s, _ in n.got] == [0, 1]
    assert n.got[1][1] == 1e-3  # the core sees the intended arrival, as in the twin
    n.apply_due(0.0025)
    assert [s for s, _ in n.got] == [0, 1, 2] and len(n.kern.pending()) == 50
    assert n.kern.host_late == 0  # every packet was there when its tick drained


def test_a_zero_delay_packet_sent_at_the_receivers_own_instant_follows_the_twins_order():
    # Twin order at one instant: deliveries, master tick, zero-delay m2s, slave tick. So the slave
    # takes a master packet from its own instant; the master does not take a slave packet from its.
    slave = _receiver(peer_ticks_first=True)
    _queue(slave, 0, 1e-3, 1e-3)
    slave.apply_due(1e-3)
    assert len(slave.got) == 1
    master = _receiver(peer_ticks_first=False)
    _queue(master, 0, 1e-3, 1e-3)
    master.apply_due(1e-3)
    assert master.got == []
    master.apply_due(2e-3)
    assert master.got == [(0, 1e-3)]
    # a delayed packet due exactly at the master's instant (sent earlier) is taken at that instant
    _queue(master, 1, 1.5e-3, 3e-3)
    master.apply_due(3e-3)
    assert master.got[-1] == (1, 3e-3)


def test_a_packet_that_arrives_after_its_tick_is_counted_host_late():
    n = _receiver(peer_ticks_first=True)
    n.apply_due(0.5e-3)  # nothing there yet: the sender ran late
    _queue(n, 0, 0.0, 0.0, received=0.004, sent=0.004)
    n.apply_due(1.5e-3)
    assert n.kern.host_late == 1 and n.kern.rrx[0, 6] == 1  # the rx row says so too


def test_a_receiver_knows_when_it_holds_the_fate_of_every_packet_its_tick_needs():
    # The master's tick at 3 ms needs the slave's tick at 2.5 ms (seq 2); the slave's tick at
    # 3.5 ms needs the master's at 3 ms (seq 3).
    master, slave = _receiver(False), _receiver(True)
    m, s = master.kern, slave.kern
    assert m.needed_seq(3e-3) == 2 and s.needed_seq(3.5e-3) == 3
    assert m.needed_seq(0.0) == -1 and m.fates_known(0.0)
    assert not m.fates_known(3e-3)
    m.offer(encode_notice(2, 2.5e-3, 2.5e-3, True, 0), True, 2.6e-3)  # the channel dropped it: nothing to wait for
    assert m.fates_known(3e-3)
    # a frame held by the channel (delay) until 3.9 ms: not needed at 3 ms, needed at 4 ms
    m.offer(encode_notice(3, 3.5e-3, 3.9e-3, False, 0), True, 3.6e-3)
    assert m.fates_known(3e-3) and not m.fates_known(4e-3)
    assert master.counters == {} and m.counters() == {"notices": 2}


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
