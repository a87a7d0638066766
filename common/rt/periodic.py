"""The master's and the slave's shell: one core ticking on absolute deadlines, one peer (the netem),
and the causal receive that applies each packet at the tick the twin would (common/rt/node.py is
the shell every process shares; docs/realtime.md, "Causal time")."""

from __future__ import annotations

import math
import select
import time
from collections import deque
from typing import Any

from common.histogram import Samples
from common.records import CsvRecorder
from common.rt.loop import (
    KernelRxStamps,
    open_udp,
)
from common.rt.node import Node
from common.traffic import DRAIN_S, SIMULTANEOUS_S
from common.wire import LIMITS, MSG_FATE_NOTICE, SEQ_JUMP, SEQ_STALE, SeqWindow, WireError, decode, rx_buffer_B

TIMING_COLUMNS = ("seq", "intended_s", "actual_s")
WAIT_SLICE_S = 0.01  # a wait for packet fates looks at the stop flag this often
# One row per packet taken from the socket: the sender's intended tick, its actual send, the intended
# arrival (the netem's emulated delivery), the kernel's arrival stamp, the intended tick that applied
# it (NaN: none did, it came after the last tick) and whether that tick was later than the one the
# twin applied it at (host_late: the packet was not there when that tick drained the socket).
RX_COLUMNS = ("seq", "tick_s", "sent_s", "due_s", "received_s", "applied_s", "host_late")
# One row per wait for packet fates (conservative sync): the tick waited for, when the wait began
# (run time), how long it took, whether the budget ran out, the peer's seq the tick needed and the
# newest seq the receiver held evidence of when the wait ended.
WAIT_COLUMNS = ("tick_s", "started_s", "waited_s", "overrun", "needed_seq", "evidence_seq")
SENDS = {"master": "m2s", "slave": "s2m"}  # the direction each periodic role sends in


class PeriodicNode(Node):
    """A master or a slave: one core ticking on absolute deadlines, one peer (the netem).

    The core is handed the *intended* instant of each tick, so it samples and integrates exactly as
    in the twin; the actual send time is recorded beside it. A tick that finds itself a whole
    period late (a host stall) runs at once and the next ones catch up: the schedule never drifts,
    it slips and recovers (``late_ticks`` counts it).

    Causal receive: datagrams drained from the socket wait in ``_pending`` until the first tick
    whose intended instant is at or after their intended arrival (``t_due_s``, the netem's emulated
    delivery): a catch-up tick running 50 ms late takes exactly what the twin's tick had, and
    leaves the later packets for the ticks they belong to. The twin's order at one instant is:
    deliveries, the master's tick, zero-delay master->slave deliveries, the slave's tick
    (testbed/twin.py); so a slave takes a master packet sent at its own tick's instant
    (``peer_ticks_first``) and a master does not take a slave packet sent at its instant.

    Conservative sync (``NodeRun.wait_budget_s`` > 0): a packet that is not there when its tick
    runs (its sender ran late) would be applied a tick late. The netem sends a fate notice for
    every frame it drops or holds, so a receiver knows when it holds the fate of every packet its
    tick needs: evidence (a packet or a notice) of the peer's newest tick before this one, and every
    held packet due by now. Until then it waits on its socket, at most the budget; an overrun
    suspends waiting until new evidence comes (a peer or a netem that stopped must not cost a budget
    per tick). Every wait is recorded in <role>_waits.csv. A master driven by a device never waits:
    the human on it must not wait on the testbed.
    Subclasses set ``core``, ``peer_addr``, ``own_port``, ``expect_type``, ``encode``, ``deliver``.
    """

    core: Any
    peer_addr: tuple[str, int]
    own_port: int
    expect_type: int
    trace_columns: tuple[str, ...]
    peer_ticks_first = False  # the peer's tick at the same instant comes before ours (twin order)

    def encode(self, msg: Any, t_ns: int) -> bytes:
        raise NotImplementedError

    def deliver(self, msg: Any, now_s: float) -> bool:
        """Hand a decoded message to the core; False when the core refused it as stale."""
        raise NotImplementedError

    async def setup(self) -> None:
        self._sends = self.traffic.sends(SENDS[self.role])
        self.spin_s = self.rt.tick_spin_us * 1e-6  # the schedule only has to keep its rate
        self._late_ticks = 0
        self._send_err = Samples()
        # Not waited on by the hot loop: a packet only matters at a tick, so the tick drains the
        # socket itself. That halves the process's wake-ups (each costs ~30 us of CPU on these
        # VMs); the kernel's receive timestamp keeps the arrival time.
        self.sock = open_udp(self.rt.host, self.own_port, self.rt.rcvbuf_B)
        self.ports.append(self.sock.getsockname()[1])
        # Every state datagram is the run's payload_B long, sent and accepted (common/wire.py): the
        # size the channel model charges airtime for is the size on the socket.
        self.size_B = self.traffic.payload_B
        self.rx_stamps = KernelRxStamps(self.sock, rx_buffer_B(self.size_B))
        d = self.run_dir
        self.trace = CsvRecorder(d / f"{self.role}.csv", self.trace_columns)
        self.timing = CsvRecorder(d / f"{self.role}_timing.csv", TIMING_COLUMNS)
        self.rx = CsvRecorder(d / f"{self.role}_rx.csv", RX_COLUMNS)
        # (t_due, message, kernel arrival, actual send) of packets drained and not yet applied
        self._pending: deque[tuple[float, Any, float, float]] = deque()
        self._prev_tick_s = -math.inf  # the last tick's intended instant (for host_late)
        self._host_late = 0
        # Intended times are seconds since the run's epoch, which only an orchestrated run shares
        # (a process started on its own takes an epoch of its own): without it, packets are applied
        # at the next tick, as they come, and nothing waits.
        self._causal = self.orchestrated
        # conservative sync
        self._budget_s = (self.run_spec.wait_budget_s
                          if self._causal and getattr(self, "device", None) is None else 0.0)
        self._evidence = -1  # newest peer seq with evidence (its packet, or its fate notice)
        # the peer's newest seq whose packet arrived (``newest``), and the forward window around it
        self._seq = SeqWindow(self.traffic.period_s)
        self._limits = LIMITS if self.run_spec.limits is None else self.run_spec.limits.table()
        self._held: deque[tuple[int, float, float]] = deque()  # (seq, due, tick) notified held, not arrived
        # the master ticks at k * P, the slave at slave_t0 + k * P (common/traffic.py)
        self._peer_t0_s = 0.0 if self.peer_ticks_first else self.traffic.slave_t0_s
        self._suspended_at: int | None = None  # evidence at a budget overrun: no waits until it grows
        self._waited = Samples()
        self._wait_total_s = 0.0
        self.waits = CsvRecorder(d / f"{self.role}_waits.csv", WAIT_COLUMNS)
        if self.core.trace is not None:
            self.core.trace = self.trace  # the core appends its rows straight to the recorder

    def next_deadline_s(self) -> float | None:
        nd = self.core.next_deadline_s()
        return nd if nd < self.duration_s else None

    def on_deadline(self) -> None:
        self.tick()

    def drain(self) -> None:
        """Queue every datagram waiting in the socket, with its kernel arrival time."""
        recv_one, of_ns = self.rx_stamps.recv_one, self.clock.of_ns
        while (got := recv_one()) is not None:
            self.on_datagram(got[0], got[1], of_ns(got[2]))

    def on_datagram(self, data: bytes, addr: tuple, now: float) -> None:
        if addr[:2] != self.peer_addr:
            self.count("foreign")
            return
        try:
            mtype, msg, t_send_ns, t_due = decode(data, self._limits, self.size_B)
        except WireError as e:
            self.count(f"bad_{e.kind}")
            return
        if mtype == MSG_FATE_NOTICE:
            self._on_notice(msg, now)
            return
        if mtype != self.expect_type:
            self.count("bad_type")
            return
        seq = msg.seq
        # Before anything is taken from it: a bogus seq would otherwise lock out the real stream,
        # or pose as evidence of fates not yet known (docs/realtime.md, "What a receiver accepts").
        verdict = self._seq.check(seq, now)
        if verdict == SEQ_JUMP:
            self.count("bad_seq")
            return
        if verdict == SEQ_STALE:  # the channel never reorders nor duplicates: a replay
            self.count("stale")
            return
        c = self.counters
        c["received"] = c.get("received", 0) + 1
        self._pending.append((t_due, msg, now, self.clock.of_ns(t_send_ns)))
        held = self._held
        while held and held[0][0] <= seq:  # FIFO: the held ones before it have arrived too
            held.popleft()
        if seq > self._evidence:
            self._new_evidence(seq)

    def _on_notice(self, n: Any, now: float) -> None:
        w = self._seq
        if n.seq - w.newest > w.allowance(now):  # as far ahead as no packet may be: not the netem's
            self.count("bad_seq_notice")
            return
        self.count("notices")
        if not n.dropped and n.seq > w.newest:
            self._held.append((n.seq, n.t_due_s, n.t_s))
        if n.seq > self._evidence:
            self._new_evidence(n.seq)

    def _new_evidence(self, seq: int) -> None:
        self._evidence = seq
        if self._suspended_at is not None and seq > self._suspended_at:
            self._suspended_at = None  # the peer and the netem are back: wait again when needed

    def needed_seq(self, t: float) -> int:
        """The peer's newest tick whose packet the twin's tick at ``t`` could have (-1: none)."""
        eps = SIMULTANEOUS_S
        P = self.traffic.period_s
        k = math.floor((t - self._peer_t0_s) / P + 1e-6)
        tk = self._peer_t0_s + k * P
        if tk > t + eps or (not self.peer_ticks_first and tk >= t - eps):
            k -= 1
        return k

    def fates_known(self, t: float) -> bool:
        """Whether every packet the twin's tick at ``t`` would have applied is here or known lost."""
        if self._evidence < self.needed_seq(t):
            return False
        h = self._held
        if h:
            _, due, tick = h[0]
            eps = SIMULTANEOUS_S
            if due <= t + eps and (self.peer_ticks_first or tick < t - eps):
                return False  # held by the channel, due by now: the netem is releasing it
        return True

    def wait_for_fates(self, t: float) -> None:
        """Conservative sync: wait (at most the budget) until the tick at ``t`` knows its packets."""
        if self._budget_s <= 0 or self._suspended_at is not None or self.fates_known(t):
            return
        ns = time.monotonic_ns
        t0 = ns()
        deadline = t0 + int(self._budget_s * 1e9)
        sock, sel, hot = self.sock, select.select, self.hot
        overrun = True
        while (rem := deadline - ns()) > 0:
            sel([sock], (), (), min(rem * 1e-9, WAIT_SLICE_S))  # sliced: a stop is seen promptly
            self.drain()
            if self.fates_known(t):
                overrun = False
                break
            if hot is not None and hot.stopping:
                break
        waited = (ns() - t0) * 1e-9
        self._waited.append(waited)
        self._wait_total_s += waited
        self.count("waits")
        if overrun:
            self.count("wait_overruns")
            self._suspended_at = self._evidence
        self.waits.append((t, self.clock.of_ns(t0), waited, 1 if overrun else 0, self.needed_seq(t), self._evidence))

    def apply_due(self, t: float) -> None:
        """Hand the core every queued packet the twin's tick at ``t`` would have had, in order.

        A direction is never reordered (the channel's FIFO), so due times and tick times grow
        along the queue and the first packet not yet due ends the scan."""
        q = self._pending
        eps = SIMULTANEOUS_S
        lim, first = (t + eps, self.peer_ticks_first) if self._causal else (math.inf, True)
        prev = self._prev_tick_s
        deliver, rx = self.deliver, self.rx.append
        while q:
            t_due, msg, received, sent = q[0]
            if t_due > lim or (not first and msg.t_s >= t - eps):
                break
            q.popleft()
            # Due by the previous tick already: it was not in the socket when that tick drained it.
            late = self._causal and t_due <= prev + eps and (first or msg.t_s < prev - eps)
            if not deliver(msg, t_due):  # the twin's cores see the delivery instant too
                self.count("stale")  # replayed, duplicated or overtaken: refused by sequence number
                continue
            if late:
                self._host_late += 1
            rx((msg.seq, msg.t_s, sent, t_due, received, t, 1 if late else 0))
        self._prev_tick_s = t

    def tick(self) -> None:
        self.drain()
        t = self.core.next_deadline_s()
        self.wait_for_fates(t)
        self.apply_due(t)
        msg = self.core.tick(t)
        if not self._sends:  # traffic.directions: this station ticks but stays silent
            return
        t_ns = time.monotonic_ns()
        try:
            self.sock.sendto(self.encode(msg, t_ns), self.peer_addr)
        except OSError:  # the peer's port unreachable (ICMP) or a full buffer: counted, not fatal
            self.count("send_errors")
        actual = self.clock.of_ns(t_ns)
        c = self.counters
        c["sent"] = c.get("sent", 0) + 1
        self.timing.append((msg.seq, t, actual))
        self._send_err.append(actual - t)
        now = self.clock.now_s()
        if now >= self.core.next_deadline_s():
            self._late_ticks += 1  # the hot loop runs the next one at once
            self.stay_up_behind(now)

    def stay_up_behind(self, now: float) -> None:
        """Behind the clock near the end: stay up until the last tick, for at most the grace
        (realtime.late_grace_s) past the duration (with the conservative wait a slow host makes the
        run slow, not wrong; the summary says how much later it completed)."""
        hot = self.hot
        if hot is not None and self.core.next_deadline_s() < self.duration_s and hot.end_s - now < DRAIN_S:
            hot.end_s = min(now + DRAIN_S + 0.05, self.duration_s + DRAIN_S + self.rt.grace_s(self.duration_s))

    def host_status(self) -> dict[str, Any]:
        c = self.counters
        # How late the ticks' sends were, so far (the dashboard's timing health before the end):
        # the histogram is folded here as at a flush, a few hundred samples at most.
        err = self._send_err
        err.fold()
        p99, worst = err.hist.percentile(99), err.hist.max
        # how far the schedule is behind the clock now: a host that cannot carry the rate says so
        # live, not only in the summary (the next tick's intended instant against the run time;
        # nothing once every tick ran: the drain after the traffic is not a delay)
        nd = self.core.next_deadline_s()
        behind = self.clock.now_s() - nd if nd < self.duration_s else 0.0
        return {"host": {"ticks": c.get("sent", 0), "late_ticks": self._late_ticks, "received": c.get("received", 0),
                         "host_late": self._host_late, "waits": c.get("waits", 0), "behind_s": max(0.0, behind),
                         "send_error_p99_us": None if p99 is None else p99 * 1e6,
                         "send_error_max_us": worst * 1e6 if err.hist.n else None}}

    def end_s(self) -> float:
        # Stay up after the last tick until the netem has released what was in flight (it stops
        # DRAIN_S after the traffic), then take those datagrams too: none is lost at the end.
        return self.duration_s + DRAIN_S + 0.05

    def finish(self) -> dict[str, Any]:
        self.drain()
        nan = math.nan
        for t_due, msg, received, sent in self._pending:  # after the last tick: received, never applied
            self.rx.append((msg.seq, msg.t_s, sent, t_due, received, nan, 0))
        self._pending.clear()
        for r in (self.trace, self.timing, self.rx, self.waits):
            r.close()
        self.sock.close()
        c = self.counters
        waits = {"budget_s": self._budget_s, "waits": c.get("waits", 0), "overruns": c.get("wait_overruns", 0),
                 "total_s": self._wait_total_s, "waited_us": self._waited.summary_us()}
        return {"late_ticks": self._late_ticks, "host_late_packets": self._host_late, "waits": waits,
                "send_error_us": self._send_err.summary_us(),
                "watchdog_trips": self.core.watchdog_trips,
                "intended_rate_hz": self.traffic.rate_hz}

    def flush(self) -> None:
        for r in (self.trace, self.timing, self.rx, self.waits):
            r.flush()
        self._send_err.fold()
        self._waited.fold()
