"""The shell every real-time process shares: start-up handshake, run clock, status lines, clean
stop on SIGINT/SIGTERM or at the end of the run, around one hot loop (common/rtloop.py) that owns
the sockets, the core and the traces from START to the end. Roles subclass it (master/node.py,
slave/node.py, netem/node.py) and stay thin: receive -> core -> send -> wait for the deadline.

Handshake with ``teleop run`` (over the child's stdin/stdout, one line each):
    child  -> "READY"               sockets bound, numba warm
    parent -> "START <t0_ns>"       the common epoch on CLOCK_MONOTONIC (a little in the future)
    child  -> "STAT {json}"         every realtime.status_s, for the dashboard
    child  -> "DONE {json}"         outputs written and closed
    parent -> "STOP" (or closes stdin) before START: stop without running (``DONE`` with
                                    ``"started": false``); SIGINT/SIGTERM in start-up end the
                                    process at once, after START they stop it with its files written
A process started on its own (no ``--orchestrated``) takes ``now + start_delay_s`` as its epoch.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import json
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.clock import RunClock
from common.records import BlockRecorder, json_default
from common.rt.loop import (
    HotLoop,
    check_priority,
    sched_policy,
    udp_socket_drops,
)
from common.rt.params import RealtimeParams
from common.traffic import TrafficParams
from common.wire import WireLimits


@dataclass(frozen=True)
class NodeRun:
    """What every process of one run shares: the run's name, seed and length, the traffic, the
    real-time settings, and where the records go. The composition layer builds it from a scenario."""

    name: str
    seed: int
    duration_s: float
    traffic: TrafficParams
    rt: RealtimeParams
    run_dir: Path
    orchestrated: bool = False
    # A process restarted within a run (the netem after a crash) writes its own files:
    # <role>.<segment>.json etc., so the first one's records survive.
    segment: int = 0
    # Conservative sync (docs/realtime.md): how long a receiver may wait for the fate of a packet
    # its tick needs; 0 for none. The composition layer sets it from realtime.wait_budget_ms where
    # the channel can send fate notices (netem.channel_sim.causal), and the netem sends them then.
    wait_budget_s: float = 0.0
    # What a receiver (and the netem) accepts on the wire: magnitudes derived from the run's plant
    # and device (common/wire.py, WireLimits); None: the generic sanity limits only.
    limits: WireLimits | None = None
    # The senders' send policy keeps some ticks home (control.send: deadband): each such tick is a
    # SILENT_TICK to the netem (common/wire.py), which offers nothing for it and tells the receiver.
    silent_ticks: bool = False
    # File descriptors of sockets already bound for this process (the netem's two, inherited from
    # the orchestrator so that its ports are never free while it restarts); empty: bind its own.
    sockets: tuple[int, ...] = ()


class Node:
    role = "node"

    def __init__(self, run: NodeRun) -> None:
        self.run_spec = run
        self.rt = run.rt
        self.traffic = run.traffic
        self.seed = run.seed
        self.run_dir = run.run_dir
        self.orchestrated = run.orchestrated
        self.segment = run.segment
        self.tag = "" if run.segment == 0 else f".{run.segment}"
        self.duration_s = run.duration_s
        self.counters: dict[str, int] = {}
        self.ports: list[int] = []
        self.readers: list[tuple[Any, Any]] = []  # (socket, callback) the hot loop waits on
        self.waiter: Any = None  # or one that waits on its sockets itself (common.rt.loop.HotLoop.waiter)
        self.loop = asyncio.new_event_loop()  # the shell's: nothing on it is time-critical
        self.clock = RunClock(time.monotonic_ns())
        self.spin_s = self.rt.spin_us * 1e-6
        self.hot: HotLoop | None = None
        self.sched = "normal"
        self._stop = asyncio.Event()
        self._cpu0 = 0.0
        self._wall0 = 0.0
        self._recorders: list[BlockRecorder] = []  # this process's traces, made CSV when it ends
        self._rss: tuple[float, int | None] = (-float("inf"), None)  # (when read, resident kB): _report
        self._wakeup: tuple[socket.socket, socket.socket] | None = None  # _catch_stops: (read end, write end)

    # --- for subclasses -------------------------------------------------------------------------
    def recorder(self, name: str, columns: tuple[str, ...],
                 labels: dict[str, tuple[str, ...]] | None = None, fmt: str = "%.9g") -> BlockRecorder:
        """A numeric trace of this process, ``name`` in the run directory: binary blocks during the
        run, the CSV once the process is done (common/records.py; ``labels``: its text columns;
        ``fmt``: its digits, ``"%.17g"`` for a trace that must read back as the float64 it was)."""
        r = BlockRecorder(self.run_dir / name, columns, fmt=fmt, labels=labels)
        self._recorders.append(r)
        return r

    async def setup(self) -> None:
        """Bind sockets, warm numba, open recorders (before READY)."""

    def hot_made(self, hot: HotLoop) -> None:
        """The hot loop exists (the run's epoch is set), not yet running."""

    def started(self) -> None:
        """START has come (the epoch is set), the hot loop is not running yet."""

    def next_deadline_s(self) -> float | None:
        """When the hot loop should next call ``on_deadline`` (run seconds); None: not before a datagram."""
        return None

    def on_deadline(self) -> None:
        """The deadline has come (called on the hot thread)."""

    def status(self) -> dict[str, Any]:
        """For the dashboard (called on the hot thread, every realtime.status_s)."""
        return {}

    def status_steps(self, out: dict[str, Any]) -> Iterator[None]:
        """`status` into ``out``, in steps (a role whose status takes long splits it)."""
        out.update(self.status())
        yield

    def host_status(self) -> dict[str, Any]:
        """How the host is keeping up, for the dashboard (every role's status line carries it)."""
        return {}

    def flush(self) -> None:
        """Write buffered trace rows, fold timing samples, all at once (`flush_steps`)."""
        for _ in self.flush_steps():
            pass

    def flush_steps(self) -> Iterator[None]:
        """`flush` in steps of a few tens of microseconds (on the hot thread during the run, one
        step at a time between ticks and datagrams: common.rt.loop.HotLoop.every; the recorders
        and cores are only ever touched by that one thread)."""
        yield from ()

    def finish(self) -> dict[str, Any]:
        """Close recorders; return the process's final statistics (written to <role>.json)."""
        return {}

    def end_s(self) -> float:
        return self.duration_s

    # --- shared machinery -----------------------------------------------------------------------
    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def stop(self) -> None:
        self._stop.set()

    def run(self) -> int:
        try:
            return self.loop.run_until_complete(self._main())
        except _StoppedBeforeStart:
            return 0  # nothing ran, nothing to write: the orchestrator's summary says why
        finally:
            self._ignore_stops()
            self.loop.close()

    def _catch_stops(self) -> None:
        """From here on SIGINT/SIGTERM stop the run (its files written): the signal's number reaches
        the shell's loop as a byte on a socket (``signal.set_wakeup_fd``) that the loop waits on.

        What ``loop.add_signal_handler`` does, but with the socket ours, so that ``_ignore_stops``
        can take it down in the one safe order: asyncio's ``loop.close()`` closes its socket first
        and unsets the wakeup fd after, and a signal in between (the orchestrator's SIGTERM to a
        child that said DONE, right behind the terminal's SIGINT to the whole group) made Python
        write to a closed socket: "Exception ignored when trying to write to the signal wakeup fd
        ... Bad file descriptor" (or Broken pipe) in the role's log, in 4 runs in 5."""
        r, w = socket.socketpair()
        r.setblocking(False)
        w.setblocking(False)  # a signal handler must never block on a full socket
        self._wakeup = (r, w)

        def woken() -> None:
            with contextlib.suppress(BlockingIOError, InterruptedError):
                if any(n in _STOP_SIGNUMS for n in r.recv(64)):
                    self.stop()

        self.loop.add_reader(r.fileno(), woken)
        # The fd before the handlers: a signal in between still finds the start-up handler (it ends
        # the process at once, as in start-up) instead of being lost.
        signal.set_wakeup_fd(w.fileno(), warn_on_full_buffer=False)
        for sig in STOP_SIGNALS:
            signal.signal(sig, _noted)

    def _ignore_stops(self) -> None:
        """The process is ending (its files written and DONE said, or stopped in start-up): a stop
        that still comes has nothing left to stop. Ignored in the kernel first (no handler runs,
        so nothing writes to the wakeup socket), the wakeup fd unset next, the socket closed last."""
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
        signal.set_wakeup_fd(-1)
        if self._wakeup is not None:
            self.loop.remove_reader(self._wakeup[0].fileno())
            for sk in self._wakeup:
                sk.close()
            self._wakeup = None

    async def _main(self) -> int:
        # Until the handshake a stop ends the process at once: setup is synchronous (numba's cache
        # load takes a second or more), so a flag set by the loop's handler would only be seen
        # after it, and then the process would wait for a START that never comes.
        for sig in STOP_SIGNALS:
            signal.signal(sig, _raise_stopped)
        check_priority(self.rt.priority)
        await self.setup()
        # Everything built so far (numba, numpy, the scenario) lives for the whole run: out of the
        # collector's sight it cannot make a full collection take milliseconds mid-run.
        gc.collect()
        gc.freeze()
        drops0 = udp_socket_drops(self.ports)
        self._catch_stops()  # from here on a stop lets the files be written
        epoch = await self._handshake()
        if epoch is None:  # stopped before START (a signal, STOP, or the orchestrator gone)
            self._say("DONE", {"role": self.role, "started": False})
            return 0
        self.clock.set_epoch(epoch)
        self.started()
        hot = self.hot = HotLoop(self.clock, self.spin_s, self.end_s(), self.next_deadline_s, self.on_deadline,
                                 sched_policy(self.role, self.rt.priority))
        for sock, fn in self.readers:
            hot.add_reader(sock, fn)
        hot.waiter = self.waiter
        self.hot_made(hot)
        # The three flush at different instants: on one vCPU their flushes would otherwise stack up
        # (each ~0.3 ms at 1 kHz) and make the ticks after them late.
        phase = FLUSH_PHASE[self.role]
        hot.every(self.rt.flush_s, self.flush_steps, phase_s=phase * self.rt.flush_s)
        # A step, then room for two periods of ticks and relays: steps back to back took ~60 % of
        # the vCPU for a few ms, and the ticks of that stretch were late anyway (docs/realtime.md).
        hot.step_gap_s = min(STEP_GAP_PERIODS * self.traffic.period_s, self.rt.flush_s / 32)
        # The status lines come from the hot thread too: it reads what it owns without locks, and
        # this ordinary-priority thread never holds the GIL while the hot thread wants it (on a
        # busy vCPU it could be preempted holding it). During the run this thread only waits.
        hot.every(self.rt.status_s, self._report, phase_s=(phase + 1 / 6) * self.rt.flush_s)
        self._wall0, self._cpu0 = time.monotonic(), time.process_time()
        hot.start(on_exit=self._hot_exited)
        await self._stop.wait()
        hot.stop()
        hot.join()  # re-raises what the hot loop died of
        hot_end_s = self.clock.now_s()  # the last instant its sockets were served
        self.flush()
        drops = udp_socket_drops(self.ports)
        wall = time.monotonic() - self._wall0
        cpu = (time.process_time() - self._cpu0) / wall if wall > 0 else None
        final = self.finish()  # first: it may still take datagrams, which the counters must include
        stats = {
            "role": self.role, "ran_s": self.clock.now_s(), "hot_end_s": hot_end_s, "counters": dict(self.counters),
            "cpu_fraction": cpu, "socket_drops": sum(drops.values()) - sum(drops0.values()),
            "scheduling": hot.sched_result, **final,
        }
        record = json.dumps(stats, indent=2, default=json_default)
        (self.run_dir / f"{self.role}{self.tag}.json").write_text(record + "\n")
        for r in self._recorders:  # formatted now, after the run, not on its real-time thread
            r.to_csv()
        self._say("DONE", {"role": self.role})
        return 0

    def _hot_exited(self) -> None:  # on the hot thread, as its last act
        self.loop.call_soon_threadsafe(self._stop.set)

    async def _handshake(self) -> int | None:
        """The run's epoch, or None for a stop before it: a signal, a ``STOP`` line, or the end of
        stdin (the orchestrator closed it, or died)."""
        if self._stop.is_set():
            return None
        if not self.orchestrated:
            return time.monotonic_ns() + int(self.rt.start_delay_s * 1e9)
        self._say("READY", {"role": self.role, "ports": self.ports})
        got: asyncio.Future[str] = self.loop.create_future()
        loop = self.loop

        def take(line: str) -> None:
            if not got.done():
                got.set_result(line)

        def read() -> None:  # a daemon thread: a process stopped meanwhile does not wait for it
            line = sys.stdin.readline()
            with contextlib.suppress(RuntimeError):  # the loop is closed: the process is ending
                loop.call_soon_threadsafe(take, line)

        threading.Thread(target=read, name="handshake", daemon=True).start()
        stopped: asyncio.Future[Any] = asyncio.ensure_future(self._stop.wait())
        await asyncio.wait([got, stopped], return_when=asyncio.FIRST_COMPLETED)
        stopped.cancel()
        if not got.done():
            return None
        line = got.result()
        word, _, arg = line.strip().partition(" ")
        if word in ("", "STOP"):
            return None
        if word != "START":
            raise SystemExit(f"{self.role}: expected START from the orchestrator, got {line.strip()!r}")
        return int(arg)

    def _report(self) -> Iterator[None]:
        """A status line, in steps (``flush_steps``): the role's figures, the host's, the line."""
        now = self.clock.now_s()
        if now - self._rss[0] >= RSS_EVERY_S:  # /proc costs ~0.2 ms of the hot thread, after a wake-up
            self._rss = (now, rss_kB())
        data: dict[str, Any] = {"role": self.role, "t_s": now, "rss_kB": self._rss[1]}
        yield from self.status_steps(data)
        data.update(self.host_status())
        yield
        line = f"STAT {json.dumps(data, default=json_default)}\n"
        yield
        sys.stdout.write(line)
        sys.stdout.flush()

    def _say(self, word: str, data: dict[str, Any]) -> None:
        sys.stdout.write(f"{word} {json.dumps(data, default=json_default)}\n")
        sys.stdout.flush()


class _StoppedBeforeStart(SystemExit):
    """A stop during start-up. A SystemExit: no ``except Exception`` in a setup may swallow it, and
    neither may asyncio, which lets only SystemExit and KeyboardInterrupt out of the callbacks it
    runs -- raised as a plain BaseException while the shell's loop was between two steps of the
    start-up (a Ctrl-C to the process group often lands there), it was logged and dropped with the
    task it stopped, and the process waited for ever until the orchestrator's SIGKILL."""


def _raise_stopped(signum: int, frame: Any) -> None:
    raise _StoppedBeforeStart(signal.Signals(signum).name)


def _noted(signum: int, frame: Any) -> None:
    """Nothing: the wakeup byte carries the signal to the shell's loop (Node._catch_stops)."""


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_STOP_SIGNUMS = frozenset(int(s) for s in STOP_SIGNALS)


def rss_kB() -> int | None:
    """This process's resident memory (/proc/self/statm), for the soak test's growth check."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * (os.sysconf("SC_PAGE_SIZE") // 1024)
    except (OSError, ValueError, IndexError):
        return None


STEP_GAP_PERIODS = 2  # control periods between two housekeeping steps (common.rt.loop.HotLoop.every)
RSS_EVERY_S = 2.0  # resident memory is read this often for the status lines (the soak test's growth check)
FLUSH_PHASE = {"master": 0.0, "slave": 1 / 3, "netem": 2 / 3, "node": 0.0}  # of realtime.flush_s
