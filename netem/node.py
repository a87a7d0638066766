"""The netem process: two UDP ports, one facing each side, and a channel model between them.

A datagram from the configured master address on the master-facing port is offered to the model
as a master->slave frame (and vice versa); anything from another address is counted and dropped,
so the relay never forwards strangers. Nor does it forward what the receiver would refuse: each
datagram is decoded in full and checked as the receivers check it (its length the run's
``traffic.payload_B``, the size the model charges airtime for; values within the run's limits,
a sequence number newer than the last and within the forward window: docs/realtime.md, "What a
receiver accepts"), so only the sender's real stream reaches the model and its random draws are
the twin's whatever else arrives; each refusal is counted (``bad_<kind>_<direction>``).
Causal time (docs/realtime.md): each frame is offered to
the model at its sender's *intended* tick instant (the datagram's t_tick_s), not when it was read,
so the model's decisions and emulated delivery times are exactly the twin's whatever the host did;
delivered frames go out at their emulated delivery times on the hot loop's timer (at once when that
is already past: the sender ran late), stamped with that time (t_due_s) so the receiver applies them
at the tick the twin would. Each release records offered (intended), emulated, read and actual time.
The model decides fates exactly as in the twin: per-direction generators drawn in sequence order
(docs/realtime.md says when the two can differ). For the per-packet models the netem does not even
offer frame by frame: it plans their fates ahead with the model's own `plan`, as the twin does, and
relays each datagram by a table read (netem/fate_table.py), so frame k has the twin's fate whatever
reached the netem; that relay, checks included, is one compiled loop (common/rt/kernels.py,
netem/relay.py) and the reader below serves only the models offered frame by frame.
"""

from __future__ import annotations

import socket
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from common.histogram import FOLD_AT, LogHistogram, Samples
from common.records import BlockRecorder
from common.rt.loop import KernelRxStamps, open_udp
from common.rt.node import Node, NodeRun
from common.traffic import DRAIN_S
from common.wire import (
    LIMITS,
    MESSAGE_B,
    MSG_MASTER_STATE,
    MSG_SILENT_TICK,
    MSG_SLAVE_STATE,
    SEQ_JUMP,
    SEQ_STALE,
    SeqWindow,
    WireError,
    WireLimits,
    decode,
    encode_notice,
    peek_header,
    rx_buffer_B,
    with_due,
)
from netem.channel_sim import build_model, causal
from netem.config import ChannelConfig
from netem.fate_table import PLAN_CHUNK_S, FateTable
from netem.fates import DELIVERED, OUTCOMES
from netem.hosts import NetemHosts
from netem.link import Direction, Frame
from netem.relay import CompiledRelay
from netem.trace import concat_columns, time_order, write_trace_columns

RELEASE_COLUMNS = ("direction", "seq", "offered_s", "emulated_s", "read_s", "actual_s")
# With an external role (realtime.external, docs/wire.md) the netem is the only witness of what that
# role did: one row per datagram from it offered to the channel, with its payload, so the summary
# and the reference can treat its data like a role's own trace (testbed/external.py). Its payload
# columns are the scheme's fields, then the role's report fields (docs/wire.md).
INPUT_HEAD = ("seq", "tick_s", "sent_s", "received_s")


def input_columns(limits: WireLimits | None, label: str) -> tuple[str, ...]:
    """netem_in_<label>.csv's columns: the head, then the run's fields and report of ``label``
    (pf's fields when the run gives no limits: a netem started on its own)."""
    lim = limits or WireLimits.from_maxima(1.0, 1.0, 1.0)
    named = lim.m2s + lim.report_m2s if label == "m2s" else lim.s2m + lim.report_s2m
    return INPUT_HEAD + tuple(n for n, _v in named)

EXTERNAL_SENDS = {"master": "m2s", "slave": "s2m"}
FATE_CHUNK = 20_000  # fate records kept in memory before a chunk goes to disk (~5 ms to write)
ARRIVAL_HORIZON_S = 10.0  # an arrival stamp older than this belongs to a frame the channel dropped
EXACT = "%.17g"  # a float64 in decimal that reads back as the very same float64
FUTURE_TICK_S = 1.0  # a sender's intended tick this far ahead of the netem's clock is not a real sender's


class NetemNode(Node):
    role = "netem"

    def __init__(self, run: NodeRun, channel: ChannelConfig, hosts: NetemHosts | None = None) -> None:
        super().__init__(run)
        self.channel = channel
        self.model = build_model(channel, run.seed, run.traffic.rate_hz)
        rt = self.rt
        self.hosts = hosts or NetemHosts(rt.host, rt.host, rt.host)
        # addr[d]: where frames travelling in direction d come from; _dest[d]: where they go
        self.addr = {Direction.M2S: (self.hosts.master, rt.master_port),
                     Direction.S2M: (self.hosts.slave, rt.slave_port)}
        self._dest = (self.addr[Direction.S2M], self.addr[Direction.M2S])
        self._release_err = Samples()
        self._residence = Samples()
        self._kernel_residence = Samples()
        # (t_tick, t_due, read, actual, arrived) of each frame the Python path released since the
        # last flush: its timing samples are computed with the compiled relay's (_release_timing)
        self._sent: list[tuple[float, float, float, float, float]] = []
        self._delay = {d: LogHistogram() for d in Direction}  # the model's delays, folded at each flush
        self._fate_parts: list[Path] = []
        # Per direction, the (seq, kernel arrival, read time) of frames offered and not yet released, oldest
        # first. No model here reorders a direction, so a release also settles every older frame
        # still listed: the channel dropped it. Memory stays bounded by what is in flight (and a
        # long blackout by ARRIVAL_HORIZON_S); where nothing matches (the seq wrapped) the
        # read time stands in for the arrival.
        # what each direction's receiver will accept (common/wire.py): refused here already
        self._seq = (SeqWindow(run.traffic.period_s), SeqWindow(run.traffic.period_s))
        self._unreleased: tuple[deque[tuple[int, float, float]], deque[tuple[int, float, float]]] = (deque(), deque())
        # Offered at the sender's intended tick only with the run's common epoch (orchestrated): a
        # sender started on its own counts from an epoch of its own.
        self.causal = causal(channel) and run.orchestrated
        # Fate notices (conservative sync, docs/realtime.md): on when the receivers may wait for them.
        self.notify = self.causal and run.wait_budget_s > 0
        # Relaying by lookup (netem/fate_table.py) where every frame's fate can be decided ahead:
        # a causal per-packet model and senders of our own (an external one keeps its own instants).
        own = getattr(self.rt, "external", "none") == "none"
        # A deadband sender offers only some ticks: the model draws per frame offered, as the
        # twin's does, so no table of every tick's fate (netem/fate_table.py) can be drawn ahead.
        self.table = (FateTable(self.model, run.traffic, run.duration_s)
                      if self.causal and own and hasattr(self.model, "plan") and not run.silent_ticks else None)
        self.stats = self.model.stats if self.table is None else self.table.stats
        self.relay: CompiledRelay | None = None  # the table's relay, compiled (common/rt/kernels.py)
        self._shown: dict[str, Any] = {}  # status(): the last delay p50 and drawn power, held when none is new
        self._plan_turn = 0  # the direction _plan_ahead plans next (one a call, in turn)

    def end_s(self) -> float:
        return self.duration_s + DRAIN_S

    async def setup(self) -> None:
        # The hot loop waits on both sockets and reads one datagram per readiness (select says so
        # again at once if more are queued), so a release due meanwhile is never held back by a
        # batch; the kernel's receive stamp gives each datagram's true arrival, so residence
        # includes time spent in the socket.
        self.out: list = [None, None]  # out[d]: the socket a frame travelling in direction d leaves by
        self.inputs: dict[str, BlockRecorder] = {}
        # A sender's datagram is exactly the run's payload_B (common/wire.py): a longer one must
        # arrive longer, not cut to that length by the receive buffer.
        rx_B = rx_buffer_B(self.traffic.payload_B)
        ext = EXTERNAL_SENDS.get(getattr(self.rt, "external", "none"))
        if ext is not None:
            # every digit: what the outside process sent, as it sent it (docs/wire.md section 9)
            self.inputs[ext] = self.recorder(f"netem_in_{ext}{self.tag}.csv",
                                              input_columns(self.run_spec.limits, ext), fmt=EXACT)
        inputs, expects = {}, {Direction.M2S: MSG_MASTER_STATE, Direction.S2M: MSG_SLAVE_STATE}
        for d, port in ((Direction.M2S, self.rt.netem_master_port), (Direction.S2M, self.rt.netem_slave_port)):
            fds = self.run_spec.sockets  # inherited from the orchestrator: (master side, slave side)
            sock = open_udp(self.hosts.bind, port, self.rt.rcvbuf_B, fds[d] if fds else None)
            self.ports.append(sock.getsockname()[1])
            self.out[1 - d] = sock
            inputs[d] = sock
            stamps = KernelRxStamps(sock, rx_B)
            if self.table is None:
                self.readers.append((sock, self._reader(d, expects[d], stamps)))
        if self.table is not None:  # planned fates: the relay is one compiled loop (netem/relay.py)
            self.relay = CompiledRelay(
                self.table, size_B=self.traffic.payload_B, rx_B=rx_B, period_s=self.traffic.period_s,
                inputs=inputs, outputs={d: self.out[d] for d in Direction}, sources=self.addr,
                dests={d: self._dest[d] for d in Direction}, expect=expects,
                limits=LIMITS if self.run_spec.limits is None else self.run_spec.limits.table(),
                notify=self.notify, spin_s=self.spin_s, end_cap_s=self._end_cap_s(), drain_s=DRAIN_S,
                future_s=FUTURE_TICK_S, offset_ns=stamps.offset_ns, window=self._seq[0].window)
            self.waiter = self._serve
        self.releases = self.recorder(f"netem_releases{self.tag}.csv", RELEASE_COLUMNS)

    def _end_cap_s(self) -> float:
        """The latest a netem relaying for senders behind the clock stays up."""
        return self.duration_s + DRAIN_S + self.rt.grace_s(self.duration_s)

    def hot_made(self, hot: Any) -> None:
        if self.relay is not None and not all(p.done for p in self.relay.table.dirs.values()):
            # A run too long to plan at set-up (netem/fate_table.py): the plan kept ahead of the
            # senders a chunk at a time, one direction at a time, apart from the flush. This thread
            # is SCHED_FIFO on the vCPU the master and the slave share and holds the frames due
            # while it plans (~0.5 ms a direction's chunk at 5 kHz after a wake-up; both at once,
            # or half a second at a time, made the ticks after it late). Not much more often:
            # each return from the compiled relay to Python costs the run.
            hot.every(PLAN_CHUNK_S / 2, self._plan_ahead)

    def _plan_ahead(self) -> None:
        relay = self.relay
        dirs = list(relay.table.dirs)  # type: ignore[union-attr]  # not empty: hot_made checked
        d = dirs[self._plan_turn % len(dirs)]
        self._plan_turn += 1
        relay.table.keep_ahead({d: relay.newest()[d]}, max_chunks=1)  # type: ignore[union-attr]

    def _serve(self, until_s: float, wake_fd: int) -> None:
        hot = self.hot
        end = self.relay.serve(until_s, wake_fd, self.clock.t0_ns, hot.end_s)  # type: ignore[union-attr]
        hot.end_s = end  # type: ignore[union-attr]

    def _reader(self, direction: Direction, expect: int, stamps: KernelRxStamps):
        """The callback for one socket: one datagram in, checked, offered, and whatever is due out.

        Flat on purpose: this runs 10 000 times a second at 5 kHz, each time just after a wake-up
        when every Python call costs ~3x what it does in a tight loop (docs/realtime.md)."""
        src = self.addr[direction]
        label = direction.label
        payload_B = self.traffic.payload_B
        unreleased = self._unreleased[direction].append
        counters = self.counters
        k_received, k_foreign, k_type, k_future, k_seq, k_replay, k_notice = (
            f"{k}_{label}" for k in ("received", "foreign", "bad_type", "bad_future", "bad_seq", "bad_replay",
                                     "notices"))
        recv_one, of_ns, now_s = stamps.recv_one, self.clock.of_ns, self.clock.now_s
        model, causal = self.model, self.causal
        record_in = self.inputs[label].append if label in self.inputs else None
        # an outside sender's datagrams are read with its report fields too (docs/wire.md)
        limits = LIMITS if self.run_spec.limits is None else self.run_spec.limits.table(report=record_in is not None)
        window = self._seq[direction]
        end_cap = self._end_cap_s()
        fates = getattr(model, "fates", None) if self.notify else None
        delivered = OUTCOMES.index(DELIVERED)
        out, notice_dest = self.out, self._dest[direction]  # out[direction] is bound after this reader
        ns = time.monotonic_ns

        def notice(seq: int, t_tick: float, t_del: float, dropped: bool) -> None:
            """Tell the receiver the fate of a frame not released just now, so it knows the frame is
            not late; in the same socket's order as the releases: a receiver holding evidence of seq
            k has had everything released before it."""
            try:
                out[direction].sendto(encode_notice(seq, t_tick, t_del, dropped, ns()), notice_dest)
            except OSError:
                self.count(f"send_errors_{label}")
            counters[k_notice] = counters.get(k_notice, 0) + 1

        def admit(seq: int, t_tick: float, now: float, taken: str) -> bool:
            """A sender's tick (a state, or a silent tick) taken into its direction, counted as
            ``taken``; False (counted as why) for a tick from the future, a seq out of the window, or
            one seen already. Senders behind the clock keep the netem relaying."""
            if t_tick > now + FUTURE_TICK_S:  # would hold the direction's FIFO back for ever
                counters[k_future] = counters.get(k_future, 0) + 1
                return False
            verdict = window.check(seq, now)
            if verdict == SEQ_JUMP:
                counters[k_seq] = counters.get(k_seq, 0) + 1
                return False
            if verdict == SEQ_STALE:  # a sender never repeats a seq: a replay or a duplicate
                counters[k_replay] = counters.get(k_replay, 0) + 1
                return False
            counters[taken] = counters.get(taken, 0) + 1
            hot = self.hot
            if hot is not None and hot.end_s - now < DRAIN_S:
                hot.end_s = min(now + DRAIN_S, end_cap)
            return True

        silent_ticks = self.run_spec.silent_ticks
        k_silent = f"silent_{label}"

        def silent(seq: int, t_tick: float, now: float) -> None:
            """A tick the sender's deadband kept home (common/wire.py SILENT_TICK): nothing is offered
            to the channel, as in the twin, and the receiver is told that nothing of it is coming,
            after whatever is due (the notices' order is the releases')."""
            if admit(seq, t_tick, now, k_silent) and self.notify:
                self.pump(now)
                notice(seq, t_tick, t_tick, True)

        def read() -> None:
            got = recv_one()
            if got is None:
                return
            data, addr, t_ns = got
            now = now_s()  # model time must not run backwards across the two sockets
            if addr[:2] != src:
                counters[k_foreign] = counters.get(k_foreign, 0) + 1
                return
            try:
                # the header first: a message of another type is refused as such, whatever it carries
                head = peek_header(data, payload_B)
                if head[0] == MSG_SILENT_TICK and silent_ticks:
                    silent(head[1], head[3], now)
                    return
                if head[0] != expect:
                    counters[k_type] = counters.get(k_type, 0) + 1
                    return
                _, msg, t_sent_ns, _ = decode(data, limits, payload_B)
            except WireError as e:
                self.count(f"bad_{e.kind}_{label}")
                return
            seq, t_tick = msg.seq, msg.t_s
            if not admit(seq, t_tick, now, k_received):
                return
            if record_in is not None:  # an external sender: its payload is its only trace
                record_in((seq, t_tick, of_ns(t_sent_ns), of_ns(t_ns), *msg.pay))  # type: ignore[union-attr]
            unreleased((seq, of_ns(t_ns), now))
            t_off = t_tick if causal else now
            model.offer(Frame(direction, seq, t_off, payload_B, data), t_off)
            t_pump = now_s()
            self.pump(t_pump)  # a zero-delay frame leaves before the next datagram is read
            if fates is not None and fates.seq and fates.seq[-1] == seq and fates.direction[-1] == direction:
                dropped = fates.outcome[-1] != delivered  # its fate is the model's newest record
                t_del = fates.t_deliver_s[-1]
                if dropped or t_del > t_pump:
                    notice(seq, t_tick, t_del, dropped)

        return read

    def _inboxes(self) -> tuple[tuple[Direction, socket.socket], ...]:
        """Per direction, the socket its frames arrive on (frames of d leave by out[d], the other)."""
        return (Direction.M2S, self.out[Direction.S2M]), (Direction.S2M, self.out[Direction.M2S])

    def started(self) -> None:
        """What queued in the sockets before START arrived while no netem ran (a restart: the
        orchestrator's sockets stayed bound through it): the link was down, so it is lost, counted
        (``discarded_while_down_<direction>``), and not relayed late."""
        for d, sock in self._inboxes():
            n = 0
            while True:
                try:
                    sock.recv(2048)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    continue
                n += 1
            if n:
                self.count(f"discarded_while_down_{d.label}", n)

    def next_deadline_s(self) -> float | None:
        return self.model.next_deadline_s() if self.relay is None else None  # the relay holds its own

    def on_deadline(self) -> None:
        self.pump()

    def pump(self, now: float | None = None) -> None:
        """Send every frame the model has delivered by now."""
        now_s = self.clock.now_s
        due = self.model.advance(now_s() if now is None else now)
        if not due:
            return
        unreleased, send = self._unreleased, self._send
        for dv in due:
            f = dv.frame
            d = f.direction
            q, arrived, read = unreleased[d], f.t_offer_s, f.t_offer_s
            while q and q[0][0] < f.seq:
                q.popleft()  # dropped by the channel
            if q and q[0][0] == f.seq:
                _, arrived, read = q.popleft()
            send(d, f.seq, f.t_offer_s, dv.t_s, f.payload, arrived, read)  # type: ignore[arg-type]

    def _send(self, d: Direction, seq: int, t_tick: float, t_due: float, data: bytes, arrived: float,
              read: float) -> None:
        """Send a delivered frame stamped with its emulated delivery ``t_due``, and record the release."""
        try:
            self.out[d].sendto(with_due(data, t_due), self._dest[d])
        except OSError:  # far side not up (ICMP) or buffer full: counted, the run goes on
            self.count(f"send_errors_{d.label}")
        actual = self.clock.now_s()
        self.releases.append((d, seq, t_tick, t_due, read, actual))
        self._sent.append((t_tick, t_due, read, actual, arrived))

    def status(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for _ in self.status_steps(out):
            pass
        return out

    def status_steps(self, out: dict[str, Any]) -> Iterator[None]:
        # flush() moves the delays and fates out of the model: what was last seen is held, so the
        # last lines of a run (after the last flush) do not report "no delay" or "no power".
        shown = self._shown
        if self.relay is None:
            self._collect()
        else:  # the counts only: the release records (delays, timing) are taken at the flushes,
            self.relay.sync_stats()  # a few hundred us of a SCHED_FIFO thread less per line
        yield
        for d, st in self.stats.items():
            recent = st.delay_s[-100:]  # sorted on the SCHED_FIFO thread: the last 100 are enough
            if recent:
                shown[d.label] = sorted(recent)[len(recent) // 2] * 1e6
            lost = st.lost_total
            out[d.label] = {"offered": st.offered, "delivered": st.delivered, "lost": lost,
                            "in_flight": max(0, st.offered - st.delivered - lost), "delay_p50_us": shown.get(d.label)}
        yield
        # The channel's state now: distance and mean received power (Eq. 3, following any schedule)
        # for the models with a radio, the last drawn power (with shadowing), the relay's lateness.
        radio = getattr(self.model, "radio", None)
        if radio is not None:
            r = radio.at(self.clock.now_s())
            out["radio"] = {"d_m": r.d_m, "mean_dBm": r.mean_dBm}
        fates = getattr(self.model, "fates", None)
        if self.table is not None:
            if self.table.last_rx_dBm is not None:
                shown["rx_dBm"] = self.table.last_rx_dBm
        elif fates is not None and fates.rx_dBm:
            shown["rx_dBm"] = fates.rx_dBm[-1]
        if "rx_dBm" in shown:
            out.setdefault("radio", {})["rx_dBm"] = shown["rx_dBm"]
        yield
        p99, worst = self._release_err.live()
        out["release_error_us"] = {"p99": None if p99 is None else p99 * 1e6,
                                   "max": None if worst is None else worst * 1e6}

    def _collect(self) -> None:
        """What was released since the last call, in the node's terms: the compiled relay's
        release records (into netem_releases.csv), counters and the model's statistics, and
        either path's timing samples."""
        for _ in self._collect_steps():
            pass

    def _collect_steps(self) -> Iterator[None]:
        """`_collect` in steps (a flush's)."""
        if self.relay is not None:
            rows = self.relay.take_rows()
            if len(rows):
                for d in self.relay.table.stats:
                    yield
                    self.relay.note_delays(rows, d)
                yield
                self.releases.append_rows(rows[:, :6])
                yield
                self._release_timing(rows[:, 2:])
            yield
            self.relay.sync_stats()
            yield
            self.counters.update(self.relay.counters())
        if self._sent:
            self._release_timing(np.array(self._sent))
            self._sent.clear()

    def _release_timing(self, rows: np.ndarray) -> None:
        """The timing samples of released frames (columns t_tick, t_due, read, actual, arrived)."""
        t_tick, t_due, read, actual, arrived = rows.T
        # The relay's own lateness: against the earliest it could have sent the frame, its
        # emulated delivery or its arrival (a late sender's frame is due before it arrives).
        self._release_err.extend(actual - np.maximum(t_due, read))
        zero = t_due <= t_tick  # zero delay: how long the relay held the datagram
        self._residence.extend((actual - read)[zero])  # read by the process -> sent
        self._kernel_residence.extend((actual - arrived)[zero])  # in the kernel's queue too

    def flush_steps(self) -> Iterator[None]:
        """Keep memory bounded on long runs: fold timing samples into histograms, move the model's
        delay lists into histograms, stream the fate log to disk in chunks, forget arrival stamps
        of frames the channel dropped."""
        yield from self._collect_steps()
        yield
        self.releases.flush()
        for r in self.inputs.values():
            yield
            r.flush()
        for s in (self._release_err, self._residence, self._kernel_residence):
            yield
            s.fold(FOLD_AT)
        for d, st in self.stats.items():
            if len(st.delay_s) >= FOLD_AT:
                yield
                self._delay[d].add_many(st.delay_s)
                st.delay_s.clear()
        yield
        fates = getattr(self.model, "fates", None)
        if self.relay is not None:
            self.relay.table.keep_ahead(self.relay.newest(), max_chunks=0)  # planned by _plan_ahead
            cols = self.relay.table.take_settled(FATE_CHUNK)
            if cols is not None:
                self._write_fate_part(cols)
        elif fates is not None and len(fates) >= FATE_CHUNK:
            self._write_fate_part(fates.take_arrays())
        horizon = self.clock.now_s() - ARRIVAL_HORIZON_S  # a long blackout releases nothing
        for q in self._unreleased:
            while q and q[0][1] < horizon:
                q.popleft()

    def _write_fate_part(self, cols: dict[str, np.ndarray]) -> None:
        part = self.run_dir / f"fates{self.tag}.part{len(self._fate_parts):04d}.npz"
        np.savez(part, **cols)  # type: ignore[arg-type]  # numpy's stub takes the first keyword for allow_pickle
        self._fate_parts.append(part)

    def _count_unread(self) -> None:
        """Count what the senders sent that was still in the sockets when the netem stopped (a
        sender behind the clock): lost outside the channel, and said so (``unread_at_stop_<dir>``)."""
        for d, sock in self._inboxes():
            n = 0
            while True:
                try:
                    _, addr = sock.recvfrom(65536, socket.MSG_DONTWAIT)
                except OSError:  # empty (EAGAIN), or an ICMP error queued on the socket
                    break
                n += addr[:2] == self.addr[d]
            if n:
                self.counters[f"unread_at_stop_{d.label}"] = n

    def finish(self) -> dict[str, Any]:
        self.releases.close()  # the shell has flushed everything just before
        for r in self.inputs.values():
            r.close()
        self._count_unread()
        closed_s = self.clock.now_s()  # from here, what a sender sends goes to a closed port
        for sock in self.out:
            sock.close()
        fates = getattr(self.model, "fates", None)
        if fates is not None:
            last = fates.take_arrays() if self.table is None else self.table.take_all()
            if last is not None:
                self._write_fate_part(last)
            chunks = []
            for part in self._fate_parts:
                with np.load(part) as z:
                    chunks.append({k: z[k] for k in z.files})
            cols = concat_columns(chunks)
            write_trace_columns(self.run_dir / f"fates{self.tag}.npz", cols if self.table is None else time_order(cols),
                                {"scenario": self.run_spec.name, "seed": self.seed, "model": self.channel.model,
                                 "clock": "wall"})
            for part in self._fate_parts:
                part.unlink()
        dirs = {}
        for d, st in self.stats.items():
            self._delay[d].add_many(st.delay_s)  # what the flushes left (they fold thousands at a time)
            st.delay_s.clear()
            dirs[d.label] = {"offered": st.offered, "delivered": st.delivered, "lost": dict(st.lost),
                             "loss": st.loss_ratio, "delay_us": self._delay[d].summary_us()}
        # Every datagram taken from a sender and relayed had exactly this length (any other is
        # refused: bad_short / bad_oversized), the traffic's payload_B; fate notices are 48 bytes.
        return {"datagram_B": self.traffic.payload_B, "notice_B": MESSAGE_B, "directions": dirs, "closed_s": closed_s,
                "release_error_us": self._release_err.summary_us(),
                "residence_us": self._residence.summary_us(),
                "kernel_residence_us": self._kernel_residence.summary_us()}

