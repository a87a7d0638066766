"""``trace``: replay a recorded link -- a survey, a run's fates, NS2's own trace, a CSV -- packet by packet.

Each direction replays its own recording (netem/link_trace.py reads them all into per-direction
arrays by sequence number). Packet ``k`` of a direction gets the fate of the trace's packet
``k + offset_s * rate_hz``: lost with the trace's cause, or delivered with the trace's one-way delay
(at ``t_offer + (t_recv - t_send)`` of that packet; when the offer instant is the recorded one, as
for the twin on a run's own fates, that is the recorded delivery instant to the last bit). Nothing
is drawn: the seed does not change the fates.

* ``trace.other_rate``: a trace recorded at another packet rate (its send instants say which) is
  refused, or with ``resample`` replayed by time: a packet offered at ``t`` gets the fate and delay
  of the trace's latest packet sent at or before ``t + offset_s``.
* ``trace.end``: a trial longer than the trace (from ``offset_s``) is refused when the scenario is
  checked (``refuse``, the default), or past the trace's end every packet is lost (``stop``, cause
  ``trace_end``), or the trace starts again from its first packet (``loop``).
* A packet the file holds no record of (a frame the netem of a run never saw) is lost with cause
  ``not_offered``, as in the reference verdict (testbed/reference.py, which replays with this class).
* Deliveries keep the order of a direction (a FIFO link, as every model here): a packet whose
  recorded delay would put it ahead of its predecessor is released with it (a survey's reordered
  packets are counted in its summary, not replayed out of order).

* ``loss`` / ``loss_m2s`` / ``loss_s2m`` (and their schedules) add an independent per-packet loss
  on top of the recorded fates, drawn from the direction's seeded generator exactly as model
  ``bernoulli`` draws it (cause ``added``): what `teleop thresholds` controls on a trace. At their
  defaults (0, none) nothing is drawn and the replay is the recording's.

In the fate log a ``trace_end``, ``not_offered`` or ``added`` loss is recorded as ``phy`` (its stats
say which).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from functools import lru_cache

import numpy as np

from netem.config import ChannelConfig, TraceParams
from netem.fates import DELIVERED, DROP_PHY, OUTCOMES, NullFateLog
from netem.link import Direction, Frame
from netem.link_trace import MISSING, DirectionTrace, LinkTrace, load_link_trace
from netem.models.simple import BernoulliDelayChannel, DelayLine, PerPacketLossChannel, _frames_of, _loss_per_direction

NOT_OFFERED = "not_offered"  # the file holds no fate for this packet
TRACE_END = "trace_end"  # past the end of the trace, with end: stop
ADDED = "added"  # the added loss (channel.loss on a trace)
RATE_TOLERANCE = 1e-6  # relative: a trace's rate is the trial's when its period is within this
_DELIVERED = OUTCOMES.index(DELIVERED)
_PHY = OUTCOMES.index(DROP_PHY)
_GONE = 254  # internal outcome code: past the end (stop)
_ADDED = 253  # internal outcome code: delivered by the trace, lost to the added loss


class _TraceLine(DelayLine):
    """The FIFO of every model, with no delay of its own: the trace's delay is in the ready time."""

    @property
    def immediate(self) -> bool:
        return False  # a recorded link has its own delays: the twin must queue


@lru_cache(maxsize=8)
def _cached(path: str, mtime_ns: int) -> LinkTrace:
    return load_link_trace(path)


def link_for(params: TraceParams) -> LinkTrace:
    """The recorded link ``params.path`` names (read once per file version and process)."""
    import os

    try:
        mtime = os.stat(params.path).st_mtime_ns
    except OSError:
        mtime = 0
    return _cached(params.path, mtime)


class _Replay:
    """One direction's lookup: sequence number or offer instant -> row of the trace."""

    def __init__(self, link: LinkTrace, d: Direction, tr: DirectionTrace, rate_hz: float, params: TraceParams) -> None:
        self.tr = tr
        self.end = params.end
        self.offset_s = params.offset_s
        trace_rate = tr.rate_hz()
        if trace_rate is None:
            n = int(np.count_nonzero(tr.present))
            raise link.problem(f"too short: {d.label} has {n} packets (needs 2 or more)")
        self.trace_rate_hz = trace_rate
        self.by_time = abs(trace_rate / rate_hz - 1.0) > RATE_TOLERANCE
        if self.by_time and params.other_rate == "refuse":
            raise link.problem(f"recorded at {trace_rate:.6g} packets/s in {d.label}, the trial sends {rate_hz:.6g}; "
                               "record at the trial's rate, or set channel.trace.other_rate=resample")
        self.k_off = int(round(params.offset_s * rate_hz))
        self.n = len(tr)
        self.span_s = self.n / trace_rate  # the trace's length in time (its packets' slots)
        present = np.flatnonzero(tr.present)
        self._rows = present[np.argsort(tr.t_send_s[present], kind="stable")]
        self._t_rows = tr.t_send_s[self._rows]
        self._t0 = float(self._t_rows[0])

    def rows(self, seq: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        """The trace row of each packet (``_GONE`` past the end with end: stop; end: refuse, which
        the scenario check enforces, is treated as stop here)."""
        if not self.by_time:
            i = seq.astype(np.int64) + self.k_off
            past = i >= self.n
            if self.end == "loop":
                return i % self.n
            return np.where(past, -1, i)
        tt = t_s + self.offset_s - self._t0
        past = tt >= self.span_s
        if self.end == "loop":
            tt = np.mod(tt, self.span_s)
        j = np.searchsorted(self._t_rows - self._t0, tt, side="right") - 1
        i = self._rows[np.clip(j, 0, len(self._rows) - 1)]
        return i if self.end == "loop" else np.where(past, -1, i)

    def needed_s(self, duration_s: float) -> float:
        """How much of the trace a trial of ``duration_s`` needs, from its start."""
        return self.offset_s + duration_s

    def length_s(self) -> float:
        return self.span_s


class TraceChannel(PerPacketLossChannel):
    """A recorded link as a channel model: ``offer`` and ``plan`` look each packet up (no draws).

    ``anchor``: ``offer`` (the model) delivers at the offer instant plus the recorded delay;
    ``trace`` (the reference verdict: ``params`` None) at the recorded delivery instant of the
    packet of the same sequence number, whatever the rate, and a packet past the end was never
    offered to the recording netem."""

    def __init__(self, link: LinkTrace, rate_hz: float, params: TraceParams | None,
                 rngs: dict[Direction, np.random.Generator] | None = None, cfg: ChannelConfig | None = None) -> None:
        rngs = rngs or {d: np.random.default_rng(0) for d in Direction}  # drawn only for an added loss
        super().__init__(ChannelConfig(), rngs, delay=False)
        self._added = None if cfg is None or not _adds_loss(cfg) else BernoulliDelayChannel(
            cfg, _loss_per_direction(cfg), rngs, delay=False, schedule=cfg.schedule)
        self.line = _TraceLine(ChannelConfig(), rngs, delay=False)
        self.next_deadline_s = self.line.next_deadline_s
        self.link = link
        self.exact = params is None
        self.replay = {} if params is None else {
            d: _Replay(link, d, link.dirs[d], rate_hz, params) for d in Direction if np.any(link.dirs[d].present)}

    def _decide(self, d: Direction, seq: np.ndarray, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each packet's ready time (NaN: lost) and outcome code (OUTCOMES index, MISSING, _GONE)."""
        if self.exact:
            tr = self.link.dirs[d]
            i = seq.astype(np.int64)
            past = i >= len(tr)
            i = np.where(past, 0, i)
            oc = np.where(past, MISSING, tr.outcome[i] if len(tr) else MISSING).astype(np.uint8)
            return np.where(oc == _DELIVERED, tr.t_recv_s[i] if len(tr) else math.nan, math.nan), oc
        rp = self.replay.get(d)
        if rp is None:  # the trace has nothing for this direction
            return np.full(len(seq), math.nan), np.full(len(seq), MISSING, np.uint8)
        i = rp.rows(seq, t_s)
        gone = i < 0
        i = np.where(gone, 0, i)
        tr = rp.tr
        oc = np.where(gone, _GONE, tr.outcome[i]).astype(np.uint8)
        if self._added is not None:  # one draw per packet, lost or not, as model bernoulli draws
            lost, _ = self._added._plan_lost(d, t_s)
            oc = np.where(lost & (oc == _DELIVERED), _ADDED, oc).astype(np.uint8)
        ok = oc == _DELIVERED
        return np.where(ok, tr.t_recv_s[i] + (t_s - tr.t_send_s[i]), math.nan), oc

    def _count(self, d: Direction, oc: np.ndarray) -> None:
        st = self.stats[d]
        st.offered += len(oc)
        for code, n in zip(*np.unique(oc[oc != _DELIVERED], return_counts=True), strict=True):
            cause = {MISSING: NOT_OFFERED, _GONE: TRACE_END, _ADDED: ADDED}.get(int(code)) or OUTCOMES[int(code)]
            st.lost[cause] = st.lost.get(cause, 0) + int(n)

    def offer(self, frame: Frame, now_s: float) -> None:
        d = frame.direction
        t_ready, oc = self._decide(d, np.array([frame.seq & 0xFFFFFFFF]), np.array([now_s]))
        self._count(d, oc)
        code = int(oc[0])
        if code != _DELIVERED:
            self.fates.record(d, frame.seq, now_s, OUTCOMES[code] if code < len(OUTCOMES) else DROP_PHY, attempts=1)
            return
        t = self.line.push(frame, float(t_ready[0]))
        self.fates.record(d, frame.seq, now_s, DELIVERED, t, attempts=1)

    def plan(self, direction: np.ndarray, seq: np.ndarray, t_offer_s: np.ndarray,
             at: Mapping[Direction, slice | np.ndarray] | None = None) -> np.ndarray:
        """`offer` for many frames at once (time order): each one's delivery time, NaN when lost.
        ``at``: as `PerPacketLossChannel.plan`'s."""
        n = len(seq)
        t_deliver = np.full(n, math.nan)
        outcome = np.zeros(n, np.uint8)
        for d in Direction:
            mine = _frames_of(d, direction, at)
            t_offer = np.ascontiguousarray(t_offer_s[mine])
            if not len(t_offer):
                continue
            t_ready, oc = self._decide(d, np.ascontiguousarray(seq[mine]), t_offer)
            self._count(d, oc)
            ok = oc == _DELIVERED
            td = np.full(len(t_offer), math.nan)
            td[ok] = self.line.plan(d, t_ready[ok])
            t_deliver[mine] = td
            outcome[mine] = np.where(oc < len(OUTCOMES), oc, _PHY)
        if not isinstance(self.fates, NullFateLog):
            self.fates.extend({
                "direction": direction.astype(np.uint8), "seq": seq.astype(np.int64),
                "t_enqueue_s": t_offer_s.astype(np.float64), "attempts": np.ones(n, np.uint16),
                "outcome": outcome, "t_deliver_s": t_deliver.astype(np.float64),
                "rx_dBm": np.zeros(0, np.float32), "rx_offset": np.zeros(n, np.int64),
                "ack_dBm": np.zeros(0, np.float32), "t_mac_s": np.full(n, np.nan)})
        return t_deliver


def check_trace(params: TraceParams, rate_hz: float, duration_s: float, sending: tuple[str, ...]) -> None:
    """Refuse, before any trial, a trace that cannot be replayed for this traffic: unreadable, of
    another rate (unless resampled), or shorter than the trial (with end: refuse)."""
    link = link_for(params)
    for d in Direction:
        if d.label not in sending:
            continue
        if not np.any(link.dirs[d].present):
            raise link.problem(f"no packets in {d.label}, which the trial sends")
        rp = _Replay(link, d, link.dirs[d], rate_hz, params)
        if params.end == "refuse" and rp.needed_s(duration_s) > rp.length_s() + 0.5 / rate_hz:
            raise link.problem(f"too short: {d.label} holds {rp.length_s():.6g} s, the trial needs "
                               f"{rp.needed_s(duration_s):.6g} s (offset_s {params.offset_s:g} + duration); "
                               "set channel.trace.end=stop or loop to replay it anyway")


def trace_length_s(params: TraceParams, rate_hz: float, sending: tuple[str, ...]) -> float:
    """How much trace the sending directions hold from their start (the shorter one's, s)."""
    link = link_for(params)
    return min(_Replay(link, d, link.dirs[d], rate_hz, params).length_s()
               for d in Direction if d.label in sending)


def _adds_loss(cfg: ChannelConfig) -> bool:
    """Whether ``cfg`` puts a loss on top of the trace (a static one above 0, or a schedule)."""
    return (any(v for v in _loss_per_direction(cfg).values())
            or any(cfg.schedule.get(k) is not None for k in ("loss", "loss_m2s", "loss_s2m")))


def make_trace(cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], rate_hz: float) -> TraceChannel:
    return TraceChannel(link_for(cfg.trace), rate_hz, cfg.trace, rngs, cfg)
