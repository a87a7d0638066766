"""The master's and the slave's compiled receive and send (common/rt/kernels.py) from the shell's
side: the arrays they work in, set up from the run, the calls a tick makes, and what the arrays
say in the shell's terms between ticks (counters by name, trace rows)."""

from __future__ import annotations

import math
import socket
import struct
from collections.abc import Mapping

import numpy as np

from common.rt import kernels as rk
from common.wire import MAX_FIELDS, MSG_FATE_NOTICE, SeqWindow

RING = 1024  # drained packets and notified held frames to start with; doubled whenever one fills
ROWS = 1 << 14  # rx, send and wait rows kept between two flushes (0.1 s at 5 kHz is 500 ticks)
COUNTERS = {rk.C_RECEIVED: "received", rk.C_FOREIGN: "foreign", rk.C_TYPE: "bad_type", rk.C_SEQ: "bad_seq",
            rk.C_REPLAY: "stale", rk.C_NOTICES: "notices", rk.C_SEND_ERR: "send_errors", rk.C_SHORT: "bad_short",
            rk.C_OVERSIZED: "bad_oversized", rk.C_MAGIC: "bad_magic", rk.C_VERSION: "bad_version",
            rk.C_TIME: "bad_time", rk.C_NONFINITE: "bad_nonfinite", rk.C_RANGE: "bad_range",
            rk.P_BAD_SEQ_NOTICE: "bad_seq_notice", rk.P_WAITS: "waits", rk.P_OVERRUNS: "wait_overruns",
            rk.P_SENT: "sent", rk.P_SILENT: "silent"}


def payload_table(ft: np.ndarray, limits: Mapping[int, tuple[float, ...]]) -> None:
    """Each message type's field count and per-field limits into a kernel's ``ft`` (PF_NF, PF_LIM)."""
    for mtype, lims in limits.items():
        if len(lims) > MAX_FIELDS:
            raise ValueError(f"message type {mtype}: {len(lims)} fields, the wire carries at most {MAX_FIELDS}")
        ft[rk.PF_NF + mtype - 1] = len(lims)
        o = rk.PF_LIM + MAX_FIELDS * (mtype - 1)
        ft[o:o + len(lims)] = lims


def words8(n_B: int) -> int:
    """A byte width of at least ``n_B`` that 8-byte views of a buffer can cover."""
    return -(-n_B // 8) * 8


def ring_order(head: int, count: int, cap: int) -> np.ndarray:
    """The slots of a ring's ``count`` entries from ``head``, oldest first (a ring of ``cap``)."""
    return (head + np.arange(count)) % cap


def sockaddr(host: str, port: int) -> bytes:
    """The C ``sockaddr_in`` / ``sockaddr_in6`` of a numeric address, as the kernel writes it."""
    if ":" in host:
        return (struct.pack("<H", socket.AF_INET6) + struct.pack(">H", port) + bytes(4)
                + socket.inet_pton(socket.AF_INET6, host) + bytes(4))
    return struct.pack("<H", socket.AF_INET) + struct.pack(">H", port) + socket.inet_aton(host) + bytes(8)


class TickKernel:
    """One periodic role's receive and send: its socket ``sock`` (to and from the netem at
    ``peer``), the message type it takes (``expect``) and sends (``sends``), the limits of every
    type's payload (``limits``: common.wire.WireLimits.table), the peer's ticks (``peer_t0_s`` +
    k ``period_s``; ``peer_first``: the peer's tick at one instant comes before ours, the twin's
    order), ``causal`` (intended times shared: an orchestrated run) and the wait budget."""

    def __init__(self, sock: socket.socket, peer: tuple[str, int], *, size_B: int, rx_B: int, expect: int,
                 sends: int, limits: Mapping[int, tuple[float, ...]], period_s: float, peer_t0_s: float,
                 peer_first: bool, causal: bool, budget_s: float, offset_ns: int, spin_s: float = 0.0,
                 sends_on: bool = True) -> None:
        st = self.st = np.zeros(rk.ST_LEN, np.int64)
        ft = self.ft = np.zeros(rk.FT_LEN)
        self.io = np.zeros(rk.IO_LEN, np.int64)
        self.rx = np.zeros((1, words8(rx_B)), np.uint8)
        self.tx = np.zeros((1, words8(size_B)), np.uint8)
        # the buffers' 8-byte views, made once: four per tick cost ~2.8 us (0.7 us each, tight loop)
        self._rx_words = (self.rx.view(np.int64), self.rx.view(np.float64))
        self._tx_args = (self.tx, self.tx.view(np.int64), self.tx.view(np.float64))
        self.addr = np.zeros((1, rk.A_PARTS, rk.A_B), np.uint8)
        self.q = np.zeros((RING, rk.Q_COLS))
        self.hq = np.zeros((RING, rk.HQ_COLS))
        self.rrx = np.zeros((ROWS, rk.RX_COLS))
        self.rtm = np.zeros((ROWS, rk.TM_COLS))
        self.rw = np.zeros((ROWS, rk.W_COLS))
        self._taken: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # rows taken to make room
        st[rk.FD_IN] = st[rk.FD_OUT] = sock.fileno()
        st[rk.EXPECT], st[rk.P_MSG_TYPE], st[rk.G_SIZE], st[rk.G_OFFSET_NS] = expect, sends, size_B, offset_ns
        st[rk.W_NEWEST], st[rk.W_CAND], st[rk.W_WINDOW] = -1, -1, SeqWindow(period_s).window
        st[rk.P_EVIDENCE], st[rk.P_CAUSAL], st[rk.P_PEER_FIRST] = -1, int(causal), int(peer_first)
        st[rk.P_BUDGET_NS], st[rk.G_WAKE_FD] = int(budget_s * 1e9), -1
        st[rk.G_FAMILY] = 6 if ":" in peer[0] else 4
        st[rk.G_SPIN_NS], st[rk.P_SENDS] = int(spin_s * 1e9), int(sends_on)  # the compiled serve's
        ft[rk.F_PERIOD], ft[rk.PF_PEER_T0], ft[rk.PF_PREV_TICK] = period_s, peer_t0_s, -math.inf
        payload_table(ft, {**limits, MSG_FATE_NOTICE: (1.0, 0.0)})
        self.n_tx = len(limits[sends])  # the fields this role sends
        self.n_rx = len(limits[expect])  # and those its peer sends
        addr = sockaddr(*peer)
        for part in (rk.A_SRC, rk.A_DEST):
            self.addr[0, part, :len(addr)] = np.frombuffer(addr, np.uint8)
        # Where the JIT runs, it compiles here, in the role's set-up, not in its first tick: on a
        # copy of the state with no socket (every call returns at once, nothing changes).
        idle_st, idle_ft = st.copy(), ft.copy()
        idle_st[rk.FD_IN] = idle_st[rk.FD_OUT] = -1
        idle_st[rk.P_BUDGET_NS] = 0  # nothing to wait for
        rx_args = (idle_st, idle_ft, *self._rx_args()[2:])
        rk.tick_rx(*rx_args, 0.0)
        rk.drain(*rx_args[:-2])
        rk.tick_tx(idle_st, self.io, *self._tx_args, self.addr, self.rtm[:0], 0, 0.0, np.zeros(self.n_tx), False)

    def serve_args(self) -> tuple:
        """The receive's and the send's arrays, in the order a compiled serve takes them
        (slave/serve.py): made again at each call, since making room replaces rings."""
        return (*self._rx_args(), *self._tx_args, self.rtm)

    def start(self, t0_ns: int, wake_fd: int) -> None:
        """The run's epoch, and the hot loop's stop socket (a wait for fates ends on it)."""
        self.st[rk.G_T0_NS], self.st[rk.G_WAKE_FD] = t0_ns, wake_fd

    def _rx_args(self) -> tuple:
        return (self.st, self.ft, self.io, self.rx, *self._rx_words, self.addr, self.q, self.hq, self.rrx, self.rw)

    def grow(self) -> None:
        """Double whichever ring is full, what it holds kept in order."""
        st = self.st
        for name, head, count in (("q", rk.Q_HEAD, rk.Q_COUNT), ("hq", rk.HQ_HEAD, rk.HQ_COUNT)):
            ring = getattr(self, name)
            if st[count] >= len(ring):
                grown = np.zeros((2 * len(ring), ring.shape[1]))
                grown[:st[count]] = ring[ring_order(st[head], st[count], len(ring))]
                setattr(self, name, grown)
                st[head] = 0

    def _make_room(self) -> None:
        """Take the rows written so far (every one of an earlier tick) to make room."""
        self._taken.append(self._take_rows())

    def receive(self, t: float) -> tuple[int, int]:
        """The tick at intended instant ``t``: drain, wait for its fates, and the rx rows
        ``[lo, hi)`` of ``rrx`` the core is to take, in order."""
        while True:
            r = rk.tick_rx(*self._rx_args(), t)
            if r == rk.R_UNTIL:
                return int(self.st[rk.P_RX_FIRST]), int(self.st[rk.P_RX_ROWS])
            if r == rk.R_ROOM:
                self.grow()
            else:
                self._make_room()

    def apply(self, t: float) -> tuple[int, int]:
        """Only the last step of ``receive``: move what is due at ``t`` to the rx rows."""
        while rk.apply_due(self.st, self.ft, self.q, self.rrx, t) != rk.R_UNTIL:
            self._make_room()
        return int(self.st[rk.P_RX_FIRST]), int(self.st[rk.P_RX_ROWS])

    def send(self, seq: int, t: float, pay: np.ndarray, silent: bool = False) -> float:
        """Send the tick's state (its payload fields ``pay``), or with ``silent`` its silent tick
        (the send policy kept the state home); its send time (run seconds)."""
        while True:
            actual = rk.tick_tx(self.st, self.io, *self._tx_args, self.addr, self.rtm, seq, t, pay, silent)
            if actual == actual:
                return actual
            self._make_room()

    def drain(self) -> None:
        while rk.drain(*self._rx_args()[:-2]) != rk.R_UNTIL:
            self.grow()

    def offer(self, data: bytes, from_peer: bool, now: float, t_send_s: float = 0.0) -> None:
        """One datagram as if it had arrived at run time ``now`` (a test, or a datagram taken
        elsewhere), through the same checks."""
        if self.st[rk.Q_COUNT] >= len(self.q) or self.st[rk.HQ_COUNT] >= len(self.hq):
            self.grow()
        n = min(len(data), self.rx.shape[1])
        self.rx[0, :n] = np.frombuffer(data[:n], np.uint8)
        rk.on_datagram(self.st, self.ft, self.rx, *self._rx_words, self.q, self.hq, n, now, t_send_s, from_peer)

    def needed_seq(self, t: float) -> int:
        return int(rk.needed_seq(self.st, self.ft, t))

    def fates_known(self, t: float) -> bool:
        return bool(rk.fates_known(self.st, self.ft, self.hq, t))

    def pending(self) -> np.ndarray:
        """The packets drained and not applied, oldest first (``Q_COLS`` columns)."""
        return self.q[ring_order(self.st[rk.Q_HEAD], self.st[rk.Q_COUNT], len(self.q))]

    def _take_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        st = self.st
        out = (self.rrx[:st[rk.P_RX_ROWS]].copy(), self.rtm[:st[rk.P_TM_ROWS]].copy(),
               self.rw[:st[rk.P_W_ROWS]].copy())
        st[rk.P_RX_ROWS] = st[rk.P_RX_FIRST] = st[rk.P_TM_ROWS] = st[rk.P_W_ROWS] = 0
        return out

    def take_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every row since the last call: rx (``RX_COLS``), send (``TM_COLS``), wait (``W_COLS``)."""
        parts = [*self._taken, self._take_rows()]
        self._taken = []
        if len(parts) == 1:
            return parts[0]
        return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))  # type: ignore[return-value]

    def counters(self) -> dict[str, int]:
        """The kernel's counts under the shell's names, those not zero."""
        return {name: int(self.st[k]) for k, name in COUNTERS.items() if self.st[k]}

    @property
    def late_ticks(self) -> int:
        return int(self.st[rk.P_LATE_TICKS])

    def count_late_tick(self) -> None:
        self.st[rk.P_LATE_TICKS] += 1

    @property
    def refused(self) -> int:
        """Packets the receive let through and the core refused as stale."""
        return int(self.st[rk.P_REFUSED])

    @property
    def host_late(self) -> int:
        return int(self.st[rk.P_HOST_LATE])

    def refuse(self, i: int) -> None:
        """The core refused rx row ``i`` as stale: counted, and not applied after all (nor host-late)."""
        rk.refuse(self.st, self.rrx[i])

    @property
    def budget_s(self) -> float:
        return self.st[rk.P_BUDGET_NS] * 1e-9

    @property
    def wait_total_s(self) -> float:
        return float(self.ft[rk.PF_WAIT_TOTAL])

    @property
    def newest(self) -> int:
        return int(self.st[rk.W_NEWEST])
