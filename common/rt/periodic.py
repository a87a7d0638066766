"""The master's and the slave's shell: one core ticking on absolute deadlines, one peer (the netem),
and the causal receive that applies each packet at the tick the twin would (common/rt/node.py is
the shell every process shares; docs/realtime.md, "Causal time")."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from common.histogram import FOLD_AT, Samples
from common.records import BlockRecorder
from common.rt import kernels as rk
from common.rt.kernels import P_TM_ROWS
from common.rt.loop import KernelRxStamps, open_udp
from common.rt.node import Node
from common.rt.tick import TickKernel
from common.traffic import DRAIN_S
from common.wire import LIMITS, MSG_MASTER_STATE, MSG_SLAVE_STATE, rx_buffer_B

TIMING_COLUMNS = ("seq", "intended_s", "actual_s")
FORMAT_EVERY = BlockRecorder.BATCH  # ticks whose rows are taken together (``PeriodicNode._format_rows``)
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
SEND_TYPES = {"master": MSG_MASTER_STATE, "slave": MSG_SLAVE_STATE}  # and the message it sends


class PeriodicNode(Node):
    """A master or a slave: one core ticking on absolute deadlines, one peer (the netem).

    The core is handed the *intended* instant of each tick, so it samples and integrates exactly as
    in the twin; the actual send time is recorded beside it. A tick that finds itself a whole
    period late (a host stall) runs at once and the next ones catch up: the schedule never drifts,
    it slips and recovers (``late_ticks`` counts it).

    Causal receive: datagrams drained from the socket wait in a queue until the first tick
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

    The receive (drain, checks, sequence window, queue, wait) and the send are one compiled call
    each per tick (common/rt/tick.py): in Python they took ~90 of a master tick's ~115 us of CPU at
    5 kHz (docs/realtime.md, "Timing targets"). The core is the twin's, compiled (its ``take``
    and ``step``). A role that ticks on its own -- the slave, and the master unless a device
    drives it -- runs whole ticks in one compiled call (``serve_ticks``: slave/serve.py,
    master/serve.py), the hot loop's waiter, which returns when housekeeping is due; a device's
    master ticks here in Python (``tick``), through the same compiled receive, core and send.
    Subclasses set ``core``, ``peer_addr``, ``own_port``, ``expect_type``, ``deliver``, ``payload``
    and ``message``; the core hands over its trace rows with ``take_rows``.
    """

    core: Any
    peer_addr: tuple[str, int]
    own_port: int
    expect_type: int
    trace_columns: tuple[str, ...]
    peer_ticks_first = False  # the peer's tick at the same instant comes before ours (twin order)

    def deliver(self, msg: Any, now_s: float) -> bool:
        """Hand a decoded message to the core; False when the core refused it as stale."""
        raise NotImplementedError

    def message(self, seq: int, t_s: float, *pay: float) -> Any:
        """A state of the peer's, from its seq, tick and payload fields."""
        raise NotImplementedError

    serve_ticks: Any = None  # (until_s) -> a return code: the compiled ticks, where the role has them

    async def setup(self) -> None:
        self._sends = self.traffic.sends(SENDS[self.role])
        self.spin_s = self.rt.tick_spin_us * 1e-6  # the schedule only has to keep its rate
        self._send_err = Samples()
        # Not waited on by the hot loop: a packet only matters at a tick, so the tick drains the
        # socket itself. That halves the process's wake-ups (each costs ~30 us of CPU on these
        # VMs); the kernel's receive timestamp keeps the arrival time.
        self.sock = open_udp(self.rt.host, self.own_port, self.rt.rcvbuf_B)
        self.ports.append(self.sock.getsockname()[1])
        # Every state datagram is the run's payload_B long, sent and accepted (common/wire.py): the
        # size the channel model charges airtime for is the size on the socket.
        self.size_B = self.traffic.payload_B
        stamps = KernelRxStamps(self.sock, rx_buffer_B(self.size_B))
        self.trace = self.recorder(f"{self.role}.csv", self.trace_columns)
        self.timing = self.recorder(f"{self.role}_timing.csv", TIMING_COLUMNS)
        self.rx = self.recorder(f"{self.role}_rx.csv", RX_COLUMNS)
        # Intended times are seconds since the run's epoch, which only an orchestrated run shares
        # (a process started on its own takes an epoch of its own): without it, packets are applied
        # at the next tick, as they come, and nothing waits.
        causal = self.orchestrated
        # conservative sync; a master driven by a device never waits
        budget = self.run_spec.wait_budget_s if causal and getattr(self, "device", None) is None else 0.0
        # The receive (drain, checks, the peer's sequence window, the causal queue, the wait for
        # fates) and the send are compiled (common/rt/tick.py, common/rt/kernels.py); the core,
        # the twin's, stays as it is and takes what they hand it.
        limits = LIMITS if self.run_spec.limits is None else self.run_spec.limits.table()
        self.kern = TickKernel(
            self.sock, self.peer_addr, size_B=self.size_B, rx_B=rx_buffer_B(self.size_B), expect=self.expect_type,
            sends=SEND_TYPES[self.role],
            limits=limits, period_s=self.traffic.period_s,
            # the master ticks at k * P, the slave at slave_t0 + k * P (common/traffic.py)
            peer_t0_s=0.0 if self.peer_ticks_first else self.traffic.slave_t0_s, peer_first=self.peer_ticks_first,
            causal=causal, budget_s=budget, offset_ns=stamps.offset_ns, spin_s=self.spin_s,
            sends_on=bool(self._sends))
        self._sends_st = self.kern.st  # where the tick reads how many rows wait to be formatted
        self._no_pay = np.zeros(self.kern.n_tx)  # a silent tick's fields
        self._waited = Samples()
        self.waits = self.recorder(f"{self.role}_waits.csv", WAIT_COLUMNS)
        if self.serve_ticks is not None:
            self.waiter = self._serve

    def hot_made(self, hot: Any) -> None:
        self.kern.start(self.clock.t0_ns, hot.wake_fd)

    def next_deadline_s(self) -> float | None:
        if self.waiter is not None:  # the compiled ticks keep their own deadlines
            return None
        nd = self.core.next_deadline_s()
        return nd if nd < self.duration_s else None

    def _serve(self, until_s: float, wake_fd: int) -> None:
        """The hot loop's waiter: the compiled ticks until ``until_s``, room made as they need it."""
        kern = self.kern
        while True:
            r = self.serve_ticks(until_s)
            if r == rk.R_ROOM:
                kern.grow()
            elif r == rk.R_ROWS:
                self._format_rows()
            else:
                break
        now = self.clock.now_s()
        if now >= self.core.next_deadline_s():
            self.stay_up_behind(now)

    def on_deadline(self) -> None:
        self.tick()

    def on_datagram(self, data: bytes, addr: tuple, now: float) -> None:
        """One datagram as if drained at run time ``now`` (the tick drains the socket itself)."""
        self.kern.offer(data, addr[:2] == self.peer_addr, now)

    def apply_due(self, t: float) -> None:
        """Hand the core every queued packet the twin's tick at ``t`` would have had, in order."""
        self._deliver(*self.kern.apply(t))

    def _deliver(self, lo: int, hi: int) -> None:
        """Hand the core rx rows ``[lo, hi)``: the packets the tick's intended instant is due."""
        if hi <= lo:
            return
        rows = self.kern.rrx
        deliver, message = self.deliver, self.message
        p0, p1 = rk.RX_P, rk.RX_P + self.kern.n_rx
        for i in range(lo, hi):
            r = rows[i].tolist()
            if not deliver(message(int(r[0]), r[1], *r[p0:p1]), r[3]):  # the twin's cores see the delivery instant too
                self.kern.refuse(i)  # replayed, duplicated or overtaken: refused by sequence number

    def tick(self) -> None:
        t = self.core.next_deadline_s()
        self._deliver(*self.kern.receive(t))
        msg = self.core.tick(t)
        if not self._sends:  # traffic.directions: this station ticks but stays silent
            return
        if msg is None:  # the send policy kept the state home: the netem is told, outside the link
            self.kern.send(int(self.core.ci[self.core.SEQ_SLOT]) - 1, t, self._no_pay, silent=True)
        else:
            self.kern.send(msg.seq, t, np.asarray(msg.pay, dtype=np.float64))
        if self._sends_st[P_TM_ROWS] >= FORMAT_EVERY:
            self._format_rows()
        now = self.clock.now_s()
        if now >= self.core.next_deadline_s():
            self.kern.count_late_tick()  # the hot loop runs the next one at once
            self.stay_up_behind(now)

    def stay_up_behind(self, now: float) -> None:
        """Behind the clock near the end: stay up until the last tick, for at most the grace
        (realtime.late_grace_s) past the duration (with the conservative wait a slow host makes the
        run slow, not wrong; the summary says how much later it completed)."""
        hot = self.hot
        if hot is not None and self.core.next_deadline_s() < self.duration_s and hot.end_s - now < DRAIN_S:
            hot.end_s = min(now + DRAIN_S + 0.05, self.duration_s + DRAIN_S + self.rt.grace_s(self.duration_s))

    def _format_rows(self) -> None:
        """The rows of the ticks since the last call, into the traces (packed, not yet written):
        ``FORMAT_EVERY`` ticks' at a time from a Python ``tick`` (~1.4 us a tick at 64, against
        ~4 us at 16: the calls' fixed cost), or when a record is full."""
        for _ in self._format_steps():
            pass

    def _format_steps(self) -> Iterator[None]:
        """`_format_rows` in steps (a flush's: each of its numpy calls costs a few us after a
        wake-up, ~0.2 ms together for 0.1 s of rows at 5 kHz)."""
        rx, tm, waits = self.kern.take_rows()
        yield
        yield from self.core_rows_steps(self.core.take_rows())
        yield
        self.rx.append_rows(rx[rx[:, rk.RX_KEPT] == 1.0, :7])
        self.timing.append_rows(tm)
        self.waits.append_rows(waits)
        yield
        self._send_err.extend(tm[:, 2] - tm[:, 1])
        self._waited.extend(waits[:, 2])

    def core_rows_steps(self, rows: np.ndarray) -> Iterator[None]:
        """The core's rows since the last call (its trace's columns first), in steps."""
        self.trace.append_rows(rows[:, :len(self.trace_columns)])
        yield from ()

    def _collect(self) -> None:
        """The rows and counts of the ticks since the last call, into the traces and counters."""
        self._format_rows()
        self._sync_counters()

    def _sync_counters(self) -> None:
        c, k = self.counters, self.kern.counters()
        c.update(k)
        if self.kern.refused:  # the core's refusals beside the node's
            c["stale"] = k.get("stale", 0) + self.kern.refused

    def host_status(self) -> dict[str, Any]:
        self._sync_counters()
        c = self.counters
        # How late the ticks' sends were, so far (the dashboard's timing health before the end):
        # the p99 as of the last fold, the max of every tick so far (a status line folds nothing a
        # flush would not: it runs on the hot thread).
        p99, worst = self._send_err.live()
        # how far the schedule is behind the clock now: a host that cannot carry the rate says so
        # live, not only in the summary (the next tick's intended instant against the run time;
        # nothing once every tick ran: the drain after the traffic is not a delay)
        nd = self.core.next_deadline_s()
        behind = self.clock.now_s() - nd if nd < self.duration_s else 0.0
        return {"host": {"ticks": c.get("sent", 0), "late_ticks": self.kern.late_ticks,
                         "received": c.get("received", 0), "host_late": self.kern.host_late,
                         "waits": c.get("waits", 0), "behind_s": max(0.0, behind),
                         "send_error_p99_us": None if p99 is None else p99 * 1e6,
                         "send_error_max_us": None if worst is None else worst * 1e6}}

    def end_s(self) -> float:
        # Stay up after the last tick until the netem has released what was in flight (it stops
        # DRAIN_S after the traffic), then take those datagrams too: none is lost at the end.
        return self.duration_s + DRAIN_S + 0.05

    def finish(self) -> dict[str, Any]:
        self.kern.drain()
        self._collect()
        nan = math.nan
        for r in self.kern.pending().tolist():  # after the last tick: never applied
            self.rx.append((r[1], r[2], r[rk.Q_SENT], r[0], r[rk.Q_ARRIVED], nan, 0))
        for r in (self.trace, self.timing, self.rx, self.waits):
            r.close()
        self.sock.close()
        c = self.counters
        waits = {"budget_s": self.kern.budget_s, "waits": c.get("waits", 0), "overruns": c.get("wait_overruns", 0),
                 "total_s": self.kern.wait_total_s, "waited_us": self._waited.summary_us()}
        return {"late_ticks": self.kern.late_ticks, "host_late_packets": self.kern.host_late, "waits": waits,
                "send_error_us": self._send_err.summary_us(),
                "watchdog_trips": self.core.watchdog_trips,
                "intended_rate_hz": self.traffic.rate_hz}

    def flush_steps(self) -> Iterator[None]:
        yield from self._format_steps()
        yield
        self._sync_counters()
        for r in (self.trace, self.timing, self.rx, self.waits):
            yield
            r.flush()
        for samples in (self._send_err, self._waited):
            yield
            samples.fold(FOLD_AT)
