"""The simplest channels (ideal, delay, bernoulli) and the two pieces every model here shares.

`DelayLine` is the last stage of every model in this package: a per-direction FIFO that adds
``delay_s`` plus jitter and never lets a packet overtake its predecessor (a packet whose draw would
put it ahead of the one before is released at the same instant as that one, as a FIFO link does).
`Draws` hands out a direction's random numbers from blocks, which is several times faster than one
NumPy call per number and just as deterministic.

Fates are decided the moment a frame is offered, so these models have no internal events; their
only deadlines are pending deliveries.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from netem.config import ChannelConfig
from netem.fates import DELIVERED, DROP_PHY, FateLog
from netem.link import Delivery, Direction, DirectionStats, Frame
from netem.schedule import Schedule

_BLOCK = 2048
_DIRECTIONS = (Direction.M2S, Direction.S2M)


class Draws:
    """Uniform [0, 1) and standard normal numbers from one generator, fetched in blocks."""

    __slots__ = ("_rng", "_u", "_ui", "_n", "_ni")

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._u: list[float] = []
        self._ui = 0
        self._n: list[float] = []
        self._ni = 0

    def uniform(self) -> float:
        if self._ui >= len(self._u):
            self._u = self._rng.random(_BLOCK).tolist()
            self._ui = 0
        x = self._u[self._ui]
        self._ui += 1
        return x

    def normal(self) -> float:
        if self._ni >= len(self._n):
            self._n = self._rng.standard_normal(_BLOCK).tolist()
            self._ni = 0
        x = self._n[self._ni]
        self._ni += 1
        return x


class DelayLine:
    """Per-direction FIFO: deliver at ``t_ready + delay_s(t) + jitter``, in order, never reordered.

    Jitter comes from a child of the direction's generator (``Generator.spawn``), so switching
    jitter on or off never shifts the loss fates drawn from the parent.
    """

    def __init__(
        self, cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], delay: bool = True
    ) -> None:
        sched = cfg.schedule
        self.delay_s = cfg.delay_s if delay else 0.0
        self.jitter_s = cfg.jitter_s if delay else 0.0
        self._delay_ramp = sched.get("delay_s") if delay else None
        self._jitter_ramp = sched.get("jitter_s") if delay else None
        self._exp = cfg.jitter_dist == "exponential"
        uses_jitter = self.jitter_s > 0 or self._jitter_ramp is not None
        self._jitter = {d: Draws(rngs[d].spawn(1)[0]) for d in Direction} if uses_jitter else None
        self._last = {d: -math.inf for d in Direction}
        # Indexed by int(direction): this is the hot path of every model (a dict keyed by an
        # IntEnum and `for d in Direction` cost more than the work itself).
        self._pending: tuple[deque[Delivery], deque[Delivery]] = (deque(), deque())

    def push(self, frame: Frame, t_ready_s: float) -> float:
        """Queue ``frame`` for delivery; return its delivery time."""
        d = frame.direction
        r = self._delay_ramp
        t = t_ready_s + (self.delay_s if r is None else r.at(t_ready_s))
        if self._jitter is not None:
            rj = self._jitter_ramp
            j = self.jitter_s if rj is None else rj.at(t_ready_s)
            u = self._jitter[d].uniform()
            t += -j * math.log1p(-u) if self._exp else j * u
        if t < self._last[d]:
            t = self._last[d]
        self._last[d] = t
        self._pending[d].append(Delivery(t, frame))
        return t

    def pop_due(self, now_s: float, stats: dict[Direction, DirectionStats]) -> list[Delivery]:
        out: list[Delivery] = []
        for d, q in zip(_DIRECTIONS, self._pending, strict=True):
            if not q or q[0].t_s > now_s:
                continue
            st = stats[d]
            while q and q[0].t_s <= now_s:
                dv = q.popleft()
                st.delivered += 1
                st.delay_s.append(dv.t_s - dv.frame.t_offer_s)
                out.append(dv)
        if len(out) > 1:
            out.sort(key=lambda dv: dv.t_s)  # stable: per-direction order survives ties
        return out

    def next_deadline_s(self) -> float | None:
        a, b = self._pending
        if a:
            t = a[0].t_s
            return b[0].t_s if b and b[0].t_s < t else t
        return b[0].t_s if b else None

    def in_flight(self, d: Direction) -> int:
        return len(self._pending[d])


class PerPacketLossChannel:
    """What every model that decides a fate per packet on arrival shares (bernoulli, burst, phy):
    per-direction draws, the delay line, the statistics and the fate log. A subclass's ``offer``
    decides lost-or-not and calls `_settle`."""

    def __init__(self, cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], delay: bool = True) -> None:
        self._draws = {d: Draws(rngs[d]) for d in Direction}
        self.line = DelayLine(cfg, rngs, delay)
        # The twin asks for the deadline on every pass: skip a delegating method's extra call.
        self.next_deadline_s = self.line.next_deadline_s
        self.stats = {d: DirectionStats() for d in Direction}
        self.fates = FateLog()

    def _settle(self, frame: Frame, now_s: float, lost: bool, rx_dBm: tuple[float, ...] = ()) -> None:
        d = frame.direction
        if lost:
            self.stats[d].count_loss(DROP_PHY)
            self.fates.record(d, frame.seq, now_s, DROP_PHY, rx_dBm=rx_dBm, attempts=1)
            return
        t = self.line.push(frame, now_s)
        self.fates.record(d, frame.seq, now_s, DELIVERED, t, rx_dBm, attempts=1)

    def advance(self, now_s: float) -> list[Delivery]:
        return self.line.pop_due(now_s, self.stats)


class BernoulliDelayChannel(PerPacketLossChannel):
    """Each frame is lost with probability ``loss[dir]`` (or its schedule), else delivered."""

    def __init__(
        self,
        cfg: ChannelConfig,
        loss: dict[Direction, float],
        rngs: dict[Direction, np.random.Generator],
        delay: bool = True,
        schedule: Schedule | None = None,
    ) -> None:
        self.loss = loss
        sched = schedule if schedule is not None else Schedule()
        # A direction's loss follows its own override's schedule, else the shared "loss" schedule
        # (unless a static override pins it).
        self._ramps = {}
        for d, own in ((Direction.M2S, cfg.loss_m2s), (Direction.S2M, cfg.loss_s2m)):
            r = sched.get(f"loss_{d.label}")
            if r is None and own is None:
                r = sched.get("loss")
            self._ramps[d] = r
        super().__init__(cfg, rngs, delay)

    def loss_at(self, d: Direction, t_s: float) -> float:
        r = self._ramps[d]
        return self.loss[d] if r is None else r.at(t_s)

    def offer(self, frame: Frame, now_s: float) -> None:
        d = frame.direction
        st = self.stats[d]
        st.offered += 1
        p = self.loss_at(d, now_s)
        # Always draw, even at p = 0, so a scenario's fates do not shift when a loss is changed.
        self._settle(frame, now_s, self._draws[d].uniform() < p)


def _loss_per_direction(cfg: ChannelConfig) -> dict[Direction, float]:
    return {
        Direction.M2S: cfg.loss if cfg.loss_m2s is None else cfg.loss_m2s,
        Direction.S2M: cfg.loss if cfg.loss_s2m is None else cfg.loss_s2m,
    }


def make_ideal(
    cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], rate_hz: float
) -> BernoulliDelayChannel:
    return BernoulliDelayChannel(cfg, {d: 0.0 for d in Direction}, rngs, delay=False)


def make_delay(
    cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], rate_hz: float
) -> BernoulliDelayChannel:
    return BernoulliDelayChannel(cfg, {d: 0.0 for d in Direction}, rngs)


def make_bernoulli(
    cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], rate_hz: float
) -> BernoulliDelayChannel:
    return BernoulliDelayChannel(cfg, _loss_per_direction(cfg), rngs, schedule=cfg.schedule)
