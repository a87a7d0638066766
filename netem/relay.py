"""The netem's compiled relay (common/rt/kernels.py) from the node's side: the arrays it works in,
set up from the run, the calls that keep it going, and what its arrays say in the node's terms
(counters by name, the model's per-direction statistics, release records)."""

from __future__ import annotations

import math
import socket
from collections.abc import Mapping

import numpy as np

from common.rt import kernels as rk
from common.rt.tick import payload_table, ring_order, sockaddr, words8
from netem.fate_table import FateTable
from netem.fates import OUTCOMES
from netem.link import Direction

ROWS = 1 << 14  # release records kept between two flushes (0.1 s at 5 kHz each way is 1 000)
HELD = 64  # held frames per direction to start with; doubled whenever a ring fills


class CompiledRelay:
    """The relay's state for one netem: per direction ``d`` (netem.link.Direction) the socket its
    frames arrive on (``inputs[d]``) and leave by (``outputs[d]``), the sender's address
    (``sources[d]``), the receiver's (``dests[d]``), the message type it sends and the largest
    magnitudes of its two payload fields (``limits[type]``: common.wire.WireLimits.table)."""

    hf: np.ndarray  # held frames: (direction, slot) -> delivery, tick, kernel arrival, read
    hs: np.ndarray  # their sequence numbers
    hd: np.ndarray  # their datagrams

    def __init__(self, table: FateTable, *, size_B: int, rx_B: int, period_s: float,
                 inputs: Mapping[Direction, socket.socket], outputs: Mapping[Direction, socket.socket],
                 sources: Mapping[Direction, tuple[str, int]], dests: Mapping[Direction, tuple[str, int]],
                 expect: Mapping[Direction, int], limits: Mapping[int, tuple[float, ...]],
                 notify: bool, spin_s: float, end_cap_s: float, drain_s: float, future_s: float,
                 offset_ns: int, window: int) -> None:
        self.table = table
        st = self.st = np.zeros(rk.ST_LEN, np.int64)
        ft = self.ft = np.zeros(rk.FT_LEN)
        self.io = np.zeros(rk.IO_LEN, np.int64)
        self.rx = np.zeros((2, words8(rx_B)), np.uint8)
        self.addr = np.zeros((2, rk.A_PARTS, rk.A_B), np.uint8)
        self.notices = np.zeros((2, 6), np.int64)
        self.rows = np.zeros((ROWS, rk.ROW_COLS))
        self._pending_rows: list[np.ndarray] = []  # taken when the record filled between two flushes
        self._width = words8(size_B)
        self._held(HELD)
        st[rk.G_SIZE], st[rk.G_NOTIFY], st[rk.G_OFFSET_NS] = size_B, int(notify), offset_ns
        st[rk.G_SPIN_NS] = int(spin_s * 1e9)
        ft[rk.F_PERIOD], ft[rk.F_END_CAP], ft[rk.F_DRAIN], ft[rk.F_FUTURE] = period_s, end_cap_s, drain_s, future_s
        for d in Direction:
            o = int(d) * rk.DIR_SLOTS
            st[o + rk.FD_IN], st[o + rk.FD_OUT], st[o + rk.EXPECT] = inputs[d].fileno(), outputs[d].fileno(), expect[d]
            st[o + rk.W_NEWEST], st[o + rk.W_CAND], st[o + rk.W_WINDOW] = -1, -1, window
            st[o + rk.T_PLANNED], st[o + rk.T_LAST] = int(d in table.dirs), -1
            src, dest = sockaddr(*sources[d]), sockaddr(*dests[d])
            self.addr[d, rk.A_SRC, :len(src)] = np.frombuffer(src, np.uint8)
            self.addr[d, rk.A_DEST, :len(dest)] = np.frombuffer(dest, np.uint8)
        payload_table(ft, limits)
        st[rk.G_FAMILY] = 6 if ":" in sources[Direction.M2S][0] else 4
        # Where the JIT runs, it compiles here, before the netem says READY, not in the run: a
        # call that returns at once (its end is long past).
        self.serve(-math.inf, -1, 0, 0.0)

    def _held(self, cap: int) -> None:
        """Rings of ``cap`` held frames per direction, what they hold kept in order."""
        hf, hs, hd = np.zeros((2, cap, 4)), np.zeros((2, cap), np.int64), np.zeros((2, cap, self._width), np.uint8)
        if hasattr(self, "hs"):
            for d in range(2):
                o = d * rk.DIR_SLOTS
                n = self.st[o + rk.H_COUNT]
                idx = ring_order(self.st[o + rk.H_HEAD], n, self.hs.shape[1])
                hf[d, :n], hs[d, :n], hd[d, :n] = self.hf[d, idx], self.hs[d, idx], self.hd[d, idx]
                self.st[o + rk.H_HEAD] = 0
        self.hf, self.hs, self.hd = hf, hs, hd

    def serve(self, until_s: float, wake_fd: int, t0_ns: int, end_s: float) -> float:
        """Relay until run time ``until_s`` (or a stop on ``wake_fd``); the hot loop's end, which
        a sender behind the clock moves later. Whatever the kernel needs Python for is done here."""
        st, ft, table = self.st, self.ft, self.table
        st[rk.G_T0_NS], st[rk.G_WAKE_FD] = t0_ns, wake_fd
        ft[rk.F_END] = end_s
        while True:
            for d, p in table.dirs.items():
                o = int(d) * rk.DIR_SLOTS
                st[o + rk.T_BASE], st[o + rk.T_N], st[o + rk.T_DONE] = p.base, p.n, int(p.done)
            r = rk.relay(st, ft, self.io, self.rx, self.rx.view(np.int64), self.rx.view(np.float64), self.addr,
                        self.notices, self.notices.view(np.float64), table.t_offer, table.t_deliver, table.outcome,
                        table.offered, self.hf, self.hs, self.hd, self.hd.view(np.float64), self.rows, until_s)
            if r == rk.R_PLAN:  # a sender past the planned rows: plan to it (or to the run's end)
                table.plan_to(table.dirs[Direction(st[rk.G_PENDING] - 1)], int(st[rk.G_P_SEQ]))
            elif r == rk.R_ROOM:
                self._held(2 * self.hs.shape[1])
            elif r == rk.R_ROWS:
                self._pending_rows.append(self._take())
            else:
                return float(ft[rk.F_END])

    def _take(self) -> np.ndarray:
        k = int(self.st[rk.G_ROWS])
        out = self.rows[:k].copy()
        self.st[rk.G_ROWS] = 0
        return out

    def take_rows(self) -> np.ndarray:
        """The release records since the last call: direction, seq, offered, emulated, read,
        actual, kernel arrival (run seconds); their delays go to the model's statistics
        (`note_delays`, a step of its own on the netem's SCHED_FIFO thread)."""
        parts = [*self._pending_rows, self._take()]
        self._pending_rows = []
        return np.concatenate(parts) if len(parts) > 1 else parts[0]

    def note_delays(self, rows: np.ndarray, d: Direction) -> None:
        """Direction ``d``'s delays among release records ``rows``, into the model's statistics."""
        mine = rows[rows[:, 0] == int(d)]
        self.table.stats[d].delay_s.extend((mine[:, 3] - mine[:, 2]).tolist())

    def sync_stats(self) -> None:
        """The model's statistics (offered, delivered, lost by cause) and the last power shown,
        from the kernel's counts."""
        st, table = self.st, self.table
        for d, s in table.stats.items():
            o = int(d) * rk.DIR_SLOTS
            s.offered, s.delivered = int(st[o + rk.S_OFFERED]), int(st[o + rk.S_DELIVERED])
            s.lost = {OUTCOMES[k]: int(st[o + rk.S_LOST + k]) for k in range(1, len(OUTCOMES)) if st[o + rk.S_LOST + k]}
            p = table.dirs.get(d)
            i = int(st[o + rk.T_LAST]) - (p.base if p is not None else 0)
            if p is not None and 0 <= i < p.n and not np.isnan(table.rx_dBm[p.row, i]):
                table.last_rx_dBm = float(table.rx_dBm[p.row, i])

    def counters(self) -> dict[str, int]:
        """The kernel's counts under the node's names (``<name>_<direction>``), those not zero."""
        out = {}
        for d in Direction:
            o = int(d) * rk.DIR_SLOTS
            for k, name in enumerate(rk.COUNTER_NAMES):
                if self.st[o + k]:
                    out[f"{name}_{d.label}"] = int(self.st[o + k])
        return out

    def newest(self) -> dict[Direction, int | None]:
        """Per direction, the newest sequence number accepted (None: none yet)."""
        out: dict[Direction, int | None] = {}
        for d in Direction:
            k = int(self.st[int(d) * rk.DIR_SLOTS + rk.W_NEWEST])
            out[d] = k if k >= 0 else None
        return out
