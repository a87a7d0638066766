"""What the real-time shells share: the event loop, a precise timer, the run clock, UDP sockets.

Why a ``SelectSelector`` loop: asyncio's default epoll selector rounds every wait up to whole
milliseconds (``EpollSelector.select`` does ``ceil(timeout * 1e3)``), so a 200 us period is
impossible on it; ``select(2)`` takes a microsecond ``timeval``, so the same loop on
``SelectSelector`` wakes within tens of microseconds (measured: docs/realtime.md). With a handful
of sockets, select's O(n) scan costs nothing. uvloop keeps a millisecond clock, so it cannot
serve sub-millisecond deadlines at all. Timer slack is set to 1 ns so the kernel does not defer
wake-ups by its default 50 us. The last ``spin_s`` before a deadline is busy-waited.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import selectors
import socket
import struct
import time
from collections.abc import Callable

from common.clock import RunClock

PR_SET_TIMERSLACK = 29


def set_timer_slack_ns(ns: int = 1) -> bool:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_TIMERSLACK, ns, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def new_event_loop() -> asyncio.AbstractEventLoop:
    set_timer_slack_ns(1)
    return asyncio.SelectorEventLoop(selectors.SelectSelector())


class PreciseTimer:
    """``call_at(t_s, fn)`` on run time: the loop's timer wakes ``spin_s`` early, then we spin."""

    def __init__(self, loop: asyncio.AbstractEventLoop, clock: RunClock, spin_s: float) -> None:
        self.loop = loop
        self.clock = clock
        self.spin_s = spin_s

    def call_at(self, t_s: float, fn: Callable[[], None]) -> asyncio.TimerHandle:
        target_ns = self.clock.t0_ns + int(t_s * 1e9)

        def fire() -> None:
            while time.monotonic_ns() < target_ns:
                pass
            fn()

        return self.loop.call_at(self.clock.loop_time(t_s) - self.spin_s, fire)


def open_udp(host: str, port: int, rcvbuf_B: int) -> socket.socket:
    """A bound, non-blocking UDP socket with a deliberately sized receive buffer.

    The default (~208 KiB) overflowed during host stalls in a 5 kHz prototype; as root,
    SO_RCVBUFFORCE lifts the net.core.rmem_max cap, otherwise we take what SO_RCVBUF grants.
    """
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
    force = getattr(socket, "SO_RCVBUFFORCE", 33)
    try:
        sock.setsockopt(socket.SOL_SOCKET, force, rcvbuf_B)
    except OSError:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_B)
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


SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux value; SCM_TIMESTAMPNS is the same
_TIMESPEC = struct.Struct("@qq")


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
        self._offset_ns = time.time_ns() - time.monotonic_ns()
        self._cmsg = socket.CMSG_SPACE(_TIMESPEC.size)

    def recv_all(self) -> list[tuple[bytes, tuple, int]]:
        out: list[tuple[bytes, tuple, int]] = []
        recvmsg = self.sock.recvmsg
        while True:
            try:
                data, anc, _flags, addr = recvmsg(self.bufsize, self._cmsg)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:  # e.g. ICMP port unreachable reported on a later call: skip it
                continue
            t_ns = 0
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= _TIMESPEC.size:
                    sec, nsec = _TIMESPEC.unpack_from(payload)
                    t_ns = sec * 1_000_000_000 + nsec - self._offset_ns
            out.append((data, addr, t_ns or time.monotonic_ns()))
