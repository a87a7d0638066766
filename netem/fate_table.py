"""Every frame's fate decided ahead, from the model's own `plan`: the netem relays by lookup.

For the per-packet models (ideal, delay, bernoulli, burst, phy: those with ``plan``) a frame's
fate depends only on its direction's intended offer instants and the seed, never on its payload or
on when the host got round to reading it. The twin decides them all at once (testbed/twin.py,
`_plan_ticks`); the real-time netem does the same here, with the same call on the same instants
(common/traffic.py `tick_times`, the cores' own floats), a direction at a time and a chunk at a
time ahead of its sender. What the netem does per datagram is then a table read -- no draw, no
object, no model call on the hot path (docs/realtime.md, "The datagram path") -- and two things
hold that the model offered frame by frame could not promise:

* a datagram lost before the netem (a socket overflow, a sender's failed send) no longer shifts
  every later draw of its direction: frame k has the twin's fate whatever reached the netem;
* a restarted netem gives every frame after the restart the twin's fate too.

Directions are planned independently, which is exact because a per-packet model's draws, delay
line and schedules are per direction (netem/models/simple.py). The table keeps only the frames a
sender may still send: a direction's rows up to its newest accepted sequence number are settled
(a receiver's window, common/wire.py, refuses anything older), written out as fate records of the
frames that were offered, and forgotten.
"""

from __future__ import annotations

import math

import numpy as np

from common.traffic import TrafficParams, tick_times
from netem.fates import DELIVERED, OUTCOMES
from netem.link import ChannelModel, Direction, DirectionStats
from netem.trace import concat_columns, take_rows

# Planned per direction at a time, one chunk per direction every PLAN_CHUNK_S in a run (the netem's
# own housekeeping: ~0.3 ms a call at 5 kHz). Half a second at a time took 1.4 ms of a SCHED_FIFO
# netem, and the master and the slave it shares a vCPU with then ran 5-50 ms behind (measured).
PLAN_CHUNK_S = 0.1
PLAN_BULK_S = 0.5  # the chunk when it plans all it takes at once (at set-up, a sender far ahead)
PLAN_AHEAD_S = 1.5  # kept planned ahead of a sender's newest frame: more than flush_s, so the hot
# path plans only for a sender that jumped ahead (a burst after a stall); a frame beyond it is planned then
# At set-up a run of up to this many frames (both directions) is planned whole: 60 s at 5 kHz each
# way in ~0.14 s and ~35 MB. Such a run then plans and settles nothing while it runs (the netem's
# SCHED_FIFO planning, ~0.5 ms a direction's chunk at 5 kHz, made the next ticks late: measured).
PLAN_SETUP_FRAMES = 600_000
_LABEL = {d.label: d for d in Direction}
_DELIVERED = OUTCOMES.index(DELIVERED)


class PlannedDirection:
    """One direction's frames from ``base`` (its first unsettled sequence number) to ``base + n``:
    row ``int(direction)`` of the table's arrays (``FateTable.t_offer`` ...), column ``seq - base``."""

    def __init__(self, table: FateTable, d: Direction, t0_s: float, period_s: float, duration_s: float) -> None:
        self._table = table
        self.direction = d
        self.row = int(d)
        self.t0_s, self.period_s, self.duration_s = t0_s, period_s, duration_s
        self.base = 0
        self.n = 0  # planned past base
        self.done = False  # every tick of the run is planned
        self.chunks: list[dict[str, np.ndarray]] = []  # planned fate columns not yet settled, oldest first

    @property
    def end(self) -> int:
        """One past the newest planned sequence number."""
        return self.base + self.n

    @property
    def t_offer(self) -> np.ndarray:
        return self._table.t_offer[self.row, :self.n]


class FateTable:
    """The fates of a run's frames, planned ahead of the senders (see the module docstring).

    The hot path (common/rt/kernels.py) reads, per direction row and column ``seq - base``:
    ``t_offer`` (the tick the frame was planned at), ``t_deliver`` (NaN: lost), ``outcome``
    (netem.fates.OUTCOMES) and ``rx_dBm`` (the frame's last attempt's received power; NaN: no
    radio), and marks ``offered``. Flat numpy arrays, two rows, grown as a plan needs and shifted
    left as rows are settled, so that the compiled relay indexes them directly."""

    t_offer: np.ndarray
    t_deliver: np.ndarray
    rx_dBm: np.ndarray
    outcome: np.ndarray
    offered: np.ndarray

    def __init__(self, model: ChannelModel, traffic: TrafficParams, duration_s: float,
                 setup_frames: int | None = None) -> None:
        """``setup_frames``: plan the run whole at set-up if it has at most this many frames
        (None: ``PLAN_SETUP_FRAMES``; 0: always a chunk at a time)."""
        self._plan = model.plan  # type: ignore[attr-defined]
        self._log = model.fates  # type: ignore[attr-defined]  # plan records into it; taken at once
        self._grow(0)
        self.dirs: dict[Direction, PlannedDirection] = {
            _LABEL[lbl]: PlannedDirection(self, _LABEL[lbl], traffic.t0_s(lbl), traffic.period_s, duration_s)
            for lbl in traffic.sending}
        self.stats = {d: DirectionStats() for d in Direction}  # of the frames offered, as a model counts them
        # settled chunks not yet taken, each with which of its frames were offered; the records are
        # cut out when taken (every FATE_CHUNK records: one cut, not one per chunk at each flush)
        self._settled: list[tuple[dict[str, np.ndarray], np.ndarray]] = []
        self._settled_n = 0  # offered frames among them
        self.last_rx_dBm: float | None = None
        # the run's ticks, counted without making them (an upper bound: tick_times may drop the last)
        frames = sum(max(0, math.ceil((duration_s - p.t0_s) / p.period_s) + 1) for p in self.dirs.values())
        whole = frames <= (PLAN_SETUP_FRAMES if setup_frames is None else setup_frames)
        for p in self.dirs.values():
            self.plan_to(p, 1 << 62 if whole else p.end + int(PLAN_AHEAD_S / p.period_s))

    def _grow(self, cap: int) -> None:
        """Room for ``cap`` planned rows per direction (the planned ones kept)."""
        m = self.t_offer.shape[1] if hasattr(self, "t_offer") else 0

        def grown(dtype: type) -> np.ndarray:
            return np.zeros((2, cap), dtype)

        t_offer, t_deliver, rx_dBm = grown(np.float64), grown(np.float64), grown(np.float64)
        outcome, offered = grown(np.uint8), grown(np.uint8)
        if m:
            t_offer[:, :m], t_deliver[:, :m], rx_dBm[:, :m] = self.t_offer, self.t_deliver, self.rx_dBm
            outcome[:, :m], offered[:, :m] = self.outcome, self.offered
        self.t_offer, self.t_deliver, self.rx_dBm, self.outcome, self.offered = (
            t_offer, t_deliver, rx_dBm, outcome, offered)

    def plan_to(self, p: PlannedDirection, seq: int, max_chunks: int | None = None) -> None:
        """Plan direction ``p`` in chunks until ``seq`` is planned (or the run's ticks end), at
        most ``max_chunks`` of ``PLAN_CHUNK_S`` (None: as many as it takes, of ``PLAN_BULK_S``;
        a frame's fate does not depend on the chunk it was planned in)."""
        chunk = max(1, int(round((PLAN_BULK_S if max_chunks is None else PLAN_CHUNK_S) / p.period_s)))
        r = p.row
        left = -1 if max_chunks is None else max_chunks
        while not p.done and p.end <= seq and left != 0:
            left -= 1
            t = tick_times(p.t0_s, p.period_s, p.duration_s, p.end, chunk)
            if len(t) < chunk:
                p.done = True
            if not len(t):
                return
            k = p.end + np.arange(len(t))
            td = self._plan(np.full(len(t), int(p.direction)), k, t)
            cols = self._log.take_arrays()
            p.chunks.append(cols)
            a, b = p.n, p.n + len(t)
            if b > self.t_offer.shape[1]:
                self._grow(max(b, 2 * self.t_offer.shape[1]))
            self.t_offer[r, a:b] = t
            self.t_deliver[r, a:b] = td
            self.outcome[r, a:b] = cols["outcome"]
            self.offered[r, a:b] = 0
            if len(cols["rx_dBm"]):  # one power per attempt; a frame's last attempt's is the one shown
                last = np.append(cols["rx_offset"][1:], len(cols["rx_dBm"])) - 1
                self.rx_dBm[r, a:b] = cols["rx_dBm"][last]
            else:
                self.rx_dBm[r, a:b] = np.nan
            p.n = b

    def count_offered(self, d: Direction, i: int) -> bool:
        """Frame ``base + i`` of ``d`` reached the netem: count it as the model counts an offer;
        whether it is delivered."""
        r = self.dirs[d].row
        self.offered[r, i] = 1
        st = self.stats[d]
        st.offered += 1
        if not np.isnan(self.rx_dBm[r, i]):
            self.last_rx_dBm = float(self.rx_dBm[r, i])
        o = int(self.outcome[r, i])
        if o != _DELIVERED:
            st.count_loss(OUTCOMES[o])
            return False
        return True

    def keep_ahead(self, newest: dict[Direction, int | None], max_chunks: int | None = None) -> None:
        """Settle each direction's rows up to its newest accepted sequence number (``newest[d]``;
        None: none yet) and keep it planned ``PLAN_AHEAD_S`` past that, planning at most
        ``max_chunks`` chunks a direction (None: all it takes; 0: settle only). A direction planned
        to its last tick is left as it is: nothing to plan, and its rows settle at the end."""
        for d, p in self.dirs.items():
            k = newest.get(d)
            if k is None or p.done:  # planned to its last tick: settled at the end (take_all)
                continue
            self._settle(p, k + 1)
            self.plan_to(p, k + int(PLAN_AHEAD_S / p.period_s), max_chunks)

    def _settle(self, p: PlannedDirection, upto: int) -> None:
        """Move whole chunks below sequence number ``upto`` out of ``p``: their offered frames'
        fate records to `take_settled`, the rest forgotten."""
        r, m = p.row, 0
        while p.chunks and p.base + m + len(p.chunks[0]["seq"]) <= upto:
            cols = p.chunks.pop(0)
            k = len(cols["seq"])
            offered = self.offered[r, m:m + k].astype(bool)
            self._settled.append((cols, offered))
            self._settled_n += int(np.count_nonzero(offered))
            m += k
        if m:
            for a in (self.t_offer, self.t_deliver, self.rx_dBm, self.outcome, self.offered):
                a[r, :p.n - m] = a[r, m:p.n]  # numpy copies overlapping slices safely
            p.base += m
            p.n -= m

    def take_settled(self, at_least: int = 0) -> dict[str, np.ndarray] | None:
        """The settled fate records (every row once), if there are ``at_least`` of them."""
        if not self._settled or self._settled_n < at_least:
            return None
        cols = concat_columns([c for c, _ in self._settled])
        offered = np.concatenate([o for _, o in self._settled])
        self._settled.clear()
        self._settled_n = 0
        return take_rows(cols, np.flatnonzero(offered))

    def take_all(self) -> dict[str, np.ndarray] | None:
        """At the end: every offered frame's fate record not yet taken."""
        for p in self.dirs.values():
            self._settle(p, p.end)
        return self.take_settled()
