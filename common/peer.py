"""What a core knows of its peer's stream, the one piece of receive logic every core shares.

A packet is new when the sequence window takes it (common/wire.py `SeqWindow`: newer than the
newest taken, and not absurdly far ahead, so a bogus seq cannot lock the real stream out); the
newest new packet is what the core holds through losses (zero-order hold). When nothing new has
come for the watchdog time, the core is *starved*: the master renders zero force, the slave nulls
its valve. ``trips`` counts the outages, ``new`` the packets taken since the core last looked.

It is compiled (common/rt/kernels.py ``core_state``, ``peer_take``, ``peer_at_tick``): the master's
and the slave's cores keep it in their own state arrays and call it from their compiled ticks;
`PeerState` is the same functions for a core that stays Python (testbed/external.py).
"""

from __future__ import annotations

import numpy as np

from common.rt import kernels as rk
from common.traffic import tick_times


class PeerSlots:
    """What a compiled peer's state says (``ci``: common.rt.kernels ``core_state``)."""

    ci: np.ndarray

    @property
    def watchdog(self) -> bool:
        """Starved: the peer silent past the watchdog at the last tick."""
        return bool(self.ci[rk.KI_STARVED])

    @property
    def watchdog_trips(self) -> int:
        return int(self.ci[rk.KI_TRIPS])

    @property
    def newest_seq(self) -> int:
        """The newest seq taken from the peer (-1: none)."""
        return int(self.ci[rk.W_NEWEST])


class PeerState(PeerSlots):
    """The compiled peer on arrays of its own: ``check`` a packet, ``at_tick`` at each tick."""

    __slots__ = ("ci", "cf")

    def __init__(self, period_s: float, t0_s: float, watchdog_s: float) -> None:
        # the peer ticks at the same period; the start counts as an arrival
        self.ci, self.cf = rk.core_state(period_s, t0_s, watchdog_s)

    def check(self, seq: int, now_s: float) -> int:
        """The packet's verdict (common.wire.SEQ_NEW: taken)."""
        return int(rk.peer_take(self.ci, self.cf, seq, now_s))

    def at_tick(self, now_s: float) -> tuple[bool, int]:
        """At a tick: whether the peer has been silent longer than the watchdog (counting the trips),
        and how many new packets came since the last tick (the traces' ``*_rx`` column)."""
        starved, n = rk.peer_at_tick(self.ci, self.cf, now_s)
        return bool(starved), int(n)


class PeriodicCore(PeerSlots):
    """What the master and the slave core share: ticks on absolute deadlines ``t0 + k period``
    (they slip and catch up, never drift), the peer's stream, and the compiled core's context --
    ``ci``/``cf`` (common.rt.kernels ``core_state``, then the role's slots, which a subclass names:
    ``K_SLOT``, ``SEQ_SLOT``, ``ROWS_SLOT``, ``RECORD_SLOT`` in ``ci``, ``NEXT_SLOT`` in ``cf``) -- and
    its trace rows (``rows``, the trace's ``TRACE_COLS`` columns first)."""

    K_SLOT: int
    SEQ_SLOT: int
    ROWS_SLOT: int
    RECORD_SLOT: int
    NEXT_SLOT: int
    TRACE_COLS: int
    TRACE_ROWS = 1 << 12  # rows to start with; doubled whenever they fill
    t0_s: float
    period_s: float

    def _context(self, period_s: float, t0_s: float, watchdog_s: float, record: bool, row_cols: int) -> None:
        self.period_s, self.t0_s = period_s, t0_s
        self.ci, self.cf = rk.core_state(period_s, t0_s, watchdog_s)
        self.ci[self.RECORD_SLOT], self.cf[self.NEXT_SLOT] = int(record), t0_s
        self.rows = np.zeros((self.TRACE_ROWS if record else 0, row_cols))

    def _room(self) -> None:
        """Before a step: room for its trace row (twice the rows, those written kept)."""
        if self.ci[self.ROWS_SLOT] >= len(self.rows) and self.ci[self.RECORD_SLOT]:
            grown = np.zeros((2 * len(self.rows), self.rows.shape[1]))
            grown[:len(self.rows)] = self.rows
            self.rows = grown

    def reserve(self, n: int) -> None:
        """Room for ``n`` more trace rows at once (a compiled loop of many ticks: testbed/twin_loop.py)."""
        have = int(self.ci[self.ROWS_SLOT])
        if self.ci[self.RECORD_SLOT] and have + n > len(self.rows):
            grown = np.zeros((max(have + n, 2 * len(self.rows)), self.rows.shape[1]))
            grown[:have] = self.rows[:have]  # the rows written; past them nothing is read
            self.rows = grown

    def take_rows(self, copy: bool = True) -> np.ndarray:
        """The rows since the last call (the real-time shells write them out as they go).
        ``copy=False``: a view of the core's own rows, which its next tick writes over -- for a
        caller that is done with them before (the twin's segments: a fresh copy of a segment's
        ~1 MB costs more in page faults than everything it computes from it)."""
        n = int(self.ci[self.ROWS_SLOT])
        out = self.rows[:n].copy() if copy else self.rows[:n]
        self.ci[self.ROWS_SLOT] = 0
        return out

    @property
    def trace(self) -> np.ndarray | None:
        """Every trace row so far, None when not recording."""
        return self.rows[:int(self.ci[self.ROWS_SLOT]), :self.TRACE_COLS] if self.ci[self.RECORD_SLOT] else None

    @property
    def ticks(self) -> int:
        """The ticks run so far (the next one's k)."""
        return int(self.ci[self.K_SLOT])

    def upcoming_ticks(self, t_end_s: float) -> tuple[np.ndarray, int]:
        """The instants of the ticks still to come before ``t_end_s`` (the floats `tick` will be
        due at) and the sequence number of the first one's message."""
        return tick_times(self.t0_s, self.period_s, t_end_s, self.ticks), int(self.ci[self.SEQ_SLOT])

    def next_deadline_s(self) -> float:
        """When the core wants its next tick (run seconds): one tick per period, on absolute deadlines."""
        return float(self.cf[self.NEXT_SLOT])
