"""What the real-time shells share: the hot loop, the run clock, UDP sockets, scheduling.

Each process is an asyncio shell (handshake, signals, status lines) around one *hot loop*: a
thread that owns the cores, the sockets and the traces for the whole run, and waits on its sockets
and its next deadline itself, because no asyncio loop can: the stdlib's epoll selector rounds
every wait up to whole milliseconds and uvloop keeps a millisecond clock
(../docs/realtime.md). ``select(2)`` takes a microsecond ``timeval``; with timer slack at 1 ns
the kernel does not defer the wake-up by its default 50 us, and the last ``spin_s`` before a
deadline is busy-waited.

Why a thread of its own and not callbacks on the asyncio loop: on these VMs a wake-up is the cost
(~30 us of CPU each, whatever waits), and one round of asyncio's loop adds ~13 us of Python to
every wake-up, a datagram callback ~10 us more; at 5 kHz each way that alone is a fifth of a core
(measured: docs/realtime.md). The hot loop also writes the traces and the status lines, so during
the run the shell's thread only waits for the end and the two share nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import select
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator

from common.clock import RunClock
from common.errors import ConfigError

PR_SET_TIMERSLACK = 29


def set_timer_slack_ns(ns: int = 1) -> bool:
    """The calling thread's timer slack (Linux keeps it per thread)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_TIMERSLACK, ns, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


SLEEP_CAP_S = 0.02  # longest uninterruptible wait of a hot loop without sockets, or in a compiled waiter
_DONE = object()  # what next() gives for a housekeeping generator that has no step left
STUCK_DEADLINE_CALLS = 1000  # one deadline served this many times over is a bug, not a burst


class HotLoop:
    """One thread that waits on sockets and on its owner's next deadline, and calls back.

    Sans-I/O at the edges (aioquic's shape): the owner says when it next wants to be woken
    (``next_deadline()``, run seconds, None for "only when a datagram comes"), and is called at
    that instant (``on_deadline()``) or when a registered socket is readable. ``every(period_s,
    fn)`` adds housekeeping (trace flushes) on the same thread, so the recorders and the cores
    are only ever touched by one thread. A housekeeping function may return a generator: its
    steps then run one at a time, ``step_gap_s`` apart, the deadlines and the sockets served in
    between (on the vCPU the three processes share, a 0.3-0.6 ms flush in one piece made the
    other processes' ticks late: docs/realtime.md, "Housekeeping on the real-time threads").
    The loop ends at ``end_s`` (which its callbacks may move later: a node that still owes work
    when the time is up) or on ``stop()`` (which any thread may call: it writes a byte to a
    socketpair the loop also waits on).
    """

    def __init__(self, clock: RunClock, spin_s: float, end_s: float,
                 next_deadline: Callable[[], float | None], on_deadline: Callable[[], None],
                 sched: Callable[[], str] | None = None) -> None:
        self.clock = clock
        self.spin_s = spin_s
        self.end_s = end_s
        self.next_deadline = next_deadline
        self.on_deadline = on_deadline
        self.sched = sched
        self._readers: dict[int, Callable[[], None]] = {}
        # An owner that waits on its sockets itself (the netem's compiled relay): called with the
        # run time to return by and the stop socket's fd, which it must wait on too.
        self.waiter: Callable[[float, int], None] | None = None
        self._periodic: list[list] = []  # [next_s, period_s, fn, its steps under way or None]
        self.step_gap_s = 0.0  # between two housekeeping steps (the owner sets it: half its period)
        self._next_step_s = 0.0
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._stopping = False
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.sched_result = "normal"  # what ``sched`` obtained for the thread

    def add_reader(self, sock: socket.socket, fn: Callable[[], None]) -> None:
        self._readers[sock.fileno()] = fn

    def every(self, period_s: float, fn: Callable[[], Iterator[None] | None], phase_s: float = 0.0) -> None:
        """Call ``fn`` at phase_s + k * period_s (k >= 1), after any deadline due at the same time
        (a generator's steps: one now, the rest ``step_gap_s`` apart; a period that comes while
        they are still under way starts nothing)."""
        self._periodic.append([phase_s + period_s, period_s, fn, None])

    def start(self, on_exit: Callable[[], None]) -> None:
        def main() -> None:
            try:
                self.run()
            except BaseException as e:  # handed to the shell, which re-raises it after the join
                self.error = e
            finally:
                on_exit()

        self._thread = threading.Thread(target=main, name="hot", daemon=True)
        self._thread.start()

    @property
    def wake_fd(self) -> int:
        """The stop socket's fd: what an owner that waits on its own sockets waits on too."""
        return self._wake_r.fileno()

    @property
    def stopping(self) -> bool:
        """stop() was called: a callback that waits (conservative sync) should return."""
        return self._stopping

    def stop(self) -> None:
        self._stopping = True
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    def join(self) -> None:
        if self._thread is not None:
            self._thread.join()
        if self.error is not None:
            raise self.error

    def run(self) -> None:
        """The loop itself (normally on the thread ``start`` makes; tests may call it directly)."""
        try:
            self._run()
            for p in self._periodic:  # housekeeping under way is finished: nothing is left half done
                if p[3] is not None:
                    for _ in p[3]:
                        pass
                    p[3] = None
        finally:
            self._wake_r.close()
            self._wake_w.close()  # a late stop() then fails quietly: nothing is waiting

    def _step(self, p: list, now: float) -> None:
        """One step of ``p``'s housekeeping (starting it if it has none under way)."""
        steps = p[3]
        if steps is None:
            got = p[2]()
            if not isinstance(got, Iterator):
                return  # a plain function: done
            steps = p[3] = got
        if next(steps, _DONE) is _DONE:
            p[3] = None
        self._next_step_s = now + self.step_gap_s

    def _run(self) -> None:
        set_timer_slack_ns(1)
        if self.sched is not None:
            self.sched_result = self.sched()
        clock, spin_s = self.clock, self.spin_s
        readers = self._readers
        wake = self._wake_r.fileno()
        fds = [*readers, wake]
        periodic = self._periodic
        monotonic_ns = time.monotonic_ns
        sel = select.select
        sleep = time.sleep
        # With no socket to wait on (the master, the slave) a plain sleep is the cheaper wait
        # (~4 us less CPU per wake-up than select, measured); it is cut to SLEEP_CAP_S so that a
        # stop() is still seen promptly.
        sockets = bool(readers)
        last_nd, repeats = None, 0

        def overdue_at() -> float:  # when the earliest housekeeping is a whole period overdue
            return min((p[0] + p[1] for p in periodic), default=float("inf"))

        # Kept, not recomputed at every deadline: it only moves when housekeeping runs (below).
        overdue_s = overdue_at()
        while not self._stopping:
            now = clock.now_s()
            end_s = self.end_s  # read each pass: a callback may have moved it
            if now >= end_s:
                return
            nd = self.next_deadline()
            # Deadlines first: housekeeping can wait -- but not for ever. A loop behind its schedule
            # (a host that cannot carry the rate) always has a deadline due, and would then never
            # flush its traces (memory grows) nor report (the dashboard freezes) until it caught up:
            # a callback a whole period overdue runs before the next deadline.
            if nd is not None and now >= nd - spin_s and now < overdue_s:
                # A core whose deadline does not move after it was served would spin this thread
                # forever, under SCHED_FIFO starving its vCPU: fail loudly instead.
                repeats = repeats + 1 if nd == last_nd else 0
                if repeats > STUCK_DEADLINE_CALLS:
                    raise RuntimeError(f"hot loop: the deadline at {nd:.6f} s stays due after "
                                       f"{STUCK_DEADLINE_CALLS} calls (a core that does not advance)")
                last_nd = nd
                target_ns = clock.t0_ns + int(nd * 1e9)
                while monotonic_ns() < target_ns:
                    pass
                self.on_deadline()
                continue
            housekept = False
            if now >= self._next_step_s:
                for p in periodic:
                    if p[3] is not None:  # under way: its next step
                        self._step(p, now)
                        housekept = True
                        break
                    if now >= p[0]:
                        p[0] = max(p[0] + p[1], now)
                        self._step(p, now)
                        housekept = True
                        break
            if housekept:
                overdue_s = overdue_at()
                continue  # it may have taken a while: look at the clock and the deadline again
            t_wake = end_s if nd is None else min(nd - spin_s, end_s)
            for p in periodic:
                t_wake = min(t_wake, max(p[0], self._next_step_s) if p[3] is None else self._next_step_s)
            if self.waiter is not None:
                # A compiled waiter holds the GIL while it waits: the shell's thread runs its signal
                # handler (the stop) only when the waiter returns, so it returns this often.
                self.waiter(min(t_wake, now + SLEEP_CAP_S), wake)
                continue
            if not sockets:
                sleep(min(max(t_wake - now, 0.0), SLEEP_CAP_S))
                continue
            ready, _, _ = sel(fds, (), (), max(t_wake - now, 0.0))
            for fd in ready:
                if fd == wake:
                    with contextlib.suppress(OSError):
                        self._wake_r.recv(64)
                else:
                    readers[fd]()


KERNEL_TICK_LCM_NS = 20_000_000  # a multiple of every CONFIG_HZ tick (100, 250, 300, 1000 Hz)


def quiet_tick_epoch_ns(not_before_ns: int, period_s: float, slave_phase: float) -> int:
    """The first run epoch after ``not_before_ns`` that puts the kernel's scheduler tick in the quiet
    part of every control period.

    Linux fires its periodic tick (CONFIG_HZ; 250 Hz here) on multiples of the tick period on
    CLOCK_MONOTONIC, and on these VMs each tick takes 15-80 us of the CPU it lands on. A master tick
    at t0 + k*P and a slave tick at t0 + (k + slave_phase)*P keep the same phase to the kernel's tick
    whenever P divides it (1 kHz, 5 kHz), so a random epoch either never meets it or meets it on
    every tick-th packet: at 1 kHz relay residence p99 ranged 67-117 us from run to run, mostly 39-54 us
    with the kernel's tick placed mid-way through the larger gap between the two sends (measured).
    """
    P_ns = max(int(round(period_s * 1e9)), 1)
    busy = 0.2  # of a period after each send: wake-up, tick, relay
    s = slave_phase % 1.0
    gaps = [(busy, s), (s + busy, 1.0)] if s >= busy else [(s + busy, 1.0)]
    lo, hi = max(gaps, key=lambda g: round(g[1] - g[0], 9))  # on a tie, the gap after the master
    quiet = (lo + hi) / 2 if hi > lo else 0.5
    base = -(-not_before_ns // KERNEL_TICK_LCM_NS) * KERNEL_TICK_LCM_NS  # a kernel tick instant
    return base + int((1.0 - quiet) * P_ns) % P_ns  # the tick then falls ``quiet`` into a period


NETEM_FIFO_PRIORITY = 3
NICE_FALLBACK = 10  # the master's and slave's hot threads, without the right to real-time scheduling


def sched_policy(role: str, priority: str) -> Callable[[], str]:
    """What the hot thread calls on itself before its first wait, returning what it got.

    On one vCPU the netem must run the moment a datagram wakes it, not after the sender's tick
    finishes (one-way latency p50 75 -> 29 us at 5 kHz, measured), so its hot thread asks for
    SCHED_FIFO (root, CAP_SYS_NICE or an RLIMIT_RTPRIO grant). Only the netem's: with the master's
    and slave's under SCHED_FIFO too, the three used 95 % of their vCPU at 5 kHz, which is the
    kernel's real-time budget (sched_rt_runtime_us), and the kernel then stopped all three for the
    remaining 50 ms of every second (measured: tick send error p99 35 ms). Where SCHED_FIFO is
    refused, ``auto`` lowers the master's and slave's hot threads with nice instead, which anyone
    may do; ``fifo`` refuses to run; ``normal`` leaves the scheduler alone. Both calls act on the
    calling thread only (Linux schedules threads), so the shell's thread stays an ordinary one.
    """

    def apply() -> str:
        if priority == "normal" or not hasattr(os, "sched_setscheduler"):
            return "normal"
        if role == "netem":
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(NETEM_FIFO_PRIORITY))
                return f"fifo:{NETEM_FIFO_PRIORITY}"
            except OSError as e:
                if priority == "fifo":
                    raise ConfigError("realtime.priority", priority, f"SCHED_FIFO refused ({e.strerror}); use "
                                                                     "auto or normal, or grant rtprio") from None
                return "normal"
        if fifo_permitted():
            return "normal"  # the netem has SCHED_FIFO: it is already ahead of us
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), NICE_FALLBACK)
        return f"nice:{NICE_FALLBACK}"

    return apply


def check_priority(priority: str) -> None:
    """Refuse ``realtime.priority: fifo`` up front (one line, before any process starts) where
    SCHED_FIFO will be refused."""
    if priority == "fifo" and not fifo_permitted():
        raise ConfigError("realtime.priority", priority, "SCHED_FIFO is not permitted here; use auto or normal, "
                                                         "or grant rtprio (CAP_SYS_NICE or RLIMIT_RTPRIO)")


def fifo_permitted() -> bool:
    """Whether this process may use SCHED_FIFO (tried on the calling thread, then undone)."""
    if not hasattr(os, "sched_setscheduler"):
        return False
    try:
        old = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, old[0], old[1])
    return True


SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux value; SCM_TIMESTAMPNS is the same
_TIMESPEC = struct.Struct("@qq")
STAMP_PROBE_S = 0.001  # a probe datagram waits this long before it is read
STAMP_PROBE_TIMEOUT_S = 0.5


def await_rx_stamps(timeout_s: float = STAMP_PROBE_TIMEOUT_S) -> bool:
    """Wait until the kernel stamps datagrams on arrival; True once it does.

    Linux switches receive timestamping on for the whole host lazily: the first socket that asks
    (after the last one closed) only schedules the switch on a work queue, and until it has run
    datagrams arrive unstamped and are stamped when read. So a probe datagram to itself, read
    ``STAMP_PROBE_S`` later, must carry a stamp at least half that much older than its reading
    before a socket is bound. The caller's socket has already asked, so the switch stays on when
    the probe closes. False where loopback or the option is unavailable, or on a timeout.
    """
    try:
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    except OSError:
        return False
    with probe:
        try:
            probe.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            probe.bind(("127.0.0.1", 0))
            probe.settimeout(timeout_s)
            deadline = time.monotonic() + timeout_s
            cmsg = socket.CMSG_SPACE(_TIMESPEC.size)
            while time.monotonic() < deadline:
                probe.sendto(b"p", probe.getsockname())
                time.sleep(STAMP_PROBE_S)
                _, anc, _, _ = probe.recvmsg(16, cmsg)
                read_ns = time.time_ns()
                for level, kind, payload in anc:
                    if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= _TIMESPEC.size:
                        sec, nsec = _TIMESPEC.unpack_from(payload)
                        if read_ns - (sec * 1_000_000_000 + nsec) >= STAMP_PROBE_S * 0.5e9:
                            return True
        except OSError:
            return False
    return False


def open_udp(host: str, port: int, rcvbuf_B: int, fd: int | None = None) -> socket.socket:
    """A bound, non-blocking UDP socket with a deliberately sized receive buffer, stamping every
    datagram on arrival (``KernelRxStamps`` reads the stamps).

    ``fd``: adopt that already bound socket instead (inherited from the orchestrator, which binds
    the netem's ports once for the whole run so that nobody can take them while a netem restarts);
    it must be a UDP socket bound to ``port``. Its options were set by whoever bound it.

    The default (~208 KiB) overflowed during host stalls in a 5 kHz prototype; as root,
    SO_RCVBUFFORCE lifts the net.core.rmem_max cap, otherwise we take what SO_RCVBUF grants.

    Receive timestamps are switched on *before* the bind: Linux stamps a datagram that arrived
    while the option was off when it is read, so one queued between a bind and a later setsockopt
    looked fresh however old it was (a device streaming before START: ~1 s-old states taken as new).
    """
    if fd is not None:
        sock = socket.socket(fileno=fd)
        bound = sock.getsockname()[1] if sock.type == socket.SOCK_DGRAM else None
        if bound is None or (port and bound != port):
            sock.detach()  # not ours to close
            raise ConfigError("fd", fd, f"expected a UDP socket bound to port {port}, got {bound}")
        sock.setblocking(False)
        return sock
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
    force = getattr(socket, "SO_RCVBUFFORCE", 33)
    try:
        sock.setsockopt(socket.SOL_SOCKET, force, rcvbuf_B)
    except OSError:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_B)
    stamped = False
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        stamped = True
    if stamped:
        await_rx_stamps()
    sock.bind((host, port))
    sock.setblocking(False)
    return sock


def udp_socket_drops(ports: list[int]) -> dict[int, int]:
    """Per-socket kernel drops (receive-buffer overflows) from /proc/net/udp, by local port."""
    out: dict[int, int] = {}
    for path in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(path) as fh:
                lines = fh.read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            if len(cols) < 13:
                continue
            port = int(cols[1].rsplit(":", 1)[1], 16)
            if port in ports:
                out[port] = out.get(port, 0) + int(cols[-1])
    return out


def rcvbuf_errors() -> int | None:
    """The host-wide UDP RcvbufErrors counter (/proc/net/snmp), or None where it is not readable."""
    try:
        with open("/proc/net/snmp") as fh:
            lines = [ln.split() for ln in fh if ln.startswith("Udp:")]
    except OSError:
        return None
    if len(lines) < 2 or "RcvbufErrors" not in lines[0]:
        return None
    return int(lines[1][lines[0].index("RcvbufErrors")])




class KernelRxStamps:
    """Non-blocking receive of everything queued on a socket, each datagram with the kernel's
    arrival time mapped onto CLOCK_MONOTONIC ns.

    SO_TIMESTAMPNS stamps with CLOCK_REALTIME, so the realtime-minus-monotonic offset is taken
    once at construction (a run is too short for NTP slew to matter). Where the option is refused
    the time of the recv call is used instead.
    """

    def __init__(self, sock: socket.socket, bufsize: int = 2048) -> None:
        self.sock = sock
        self.bufsize = bufsize
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self.stamped = True
        except OSError:
            self.stamped = False
        self.offset_ns = time.time_ns() - time.monotonic_ns()
        self._cmsg = socket.CMSG_SPACE(_TIMESPEC.size)

    def recv_one(self) -> tuple[bytes, tuple, int] | None:
        """The next queued datagram, or None when the socket is empty."""
        while True:
            try:
                data, anc, _flags, addr = self.sock.recvmsg(self.bufsize, self._cmsg)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError:  # e.g. ICMP port unreachable reported on a later call: skip it
                continue
            return data, addr, self._stamp(anc)

    def _stamp(self, anc: list) -> int:
        for level, kind, payload in anc:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= _TIMESPEC.size:
                sec, nsec = _TIMESPEC.unpack_from(payload)
                return sec * 1_000_000_000 + nsec - self.offset_ns
        return time.monotonic_ns()

    def recv_all(self) -> list[tuple[bytes, tuple, int]]:
        """Everything queued, oldest first."""
        out: list[tuple[bytes, tuple, int]] = []
        while (got := self.recv_one()) is not None:
            out.append(got)
        return out
