"""The simplest channels (ideal, delay, bernoulli) and the two pieces every model here shares.

`DelayLine` is the last stage of every model in this package: a per-direction FIFO that adds
``delay_s`` plus jitter and never lets a packet overtake its predecessor (a packet whose draw would
put it ahead of the one before is released at the same instant as that one, as a FIFO link does).
`Draws` hands out a direction's random numbers from blocks, which is several times faster than one
NumPy call per number and just as deterministic.

Fates are decided the moment a frame is offered, so these models have no internal events; their
only deadlines are pending deliveries. Since a fate does not depend on the frame's content, a
shell that knows its offer instants in advance (the twin: the cores tick on a fixed schedule) can
ask for many at once: `PerPacketLossChannel.plan` decides them with array arithmetic, drawing the
very same numbers in the same order as one `offer` per frame (a generator's stream does not depend
on how it is chunked), so the fates, powers and delivery times are equal to the last bit (tested
in tests/test_twin_speed.py).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from netem.config import ChannelConfig
from netem.fates import DELIVERED, DROP_PHY, OUTCOMES, FateLog, NullFateLog
from netem.link import Delivery, DeliveryQueues, Direction, DirectionStats, Frame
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

    def uniforms(self, n: int) -> np.ndarray:
        """The next ``n`` uniforms, exactly those ``n`` calls of `uniform` would return."""
        out, self._u, self._ui = _take(self._u, self._ui, n, self._rng.random)
        return out

    def normals(self, n: int) -> np.ndarray:
        """The next ``n`` normals, exactly those ``n`` calls of `normal` would return."""
        out, self._n, self._ni = _take(self._n, self._ni, n, self._rng.standard_normal)
        return out


def _take(buf: list[float], i: int, n: int, fetch) -> tuple[np.ndarray, list[float], int]:
    """``n`` numbers: what is left of ``buf`` from ``i``, then straight from the generator (the
    block is then empty, so the next single draw starts a new block where these stopped)."""
    have = len(buf) - i
    if n <= have:
        return np.array(buf[i:i + n]), buf, i + n
    head = np.array(buf[i:])
    return (np.concatenate((head, fetch(n - have))) if have else fetch(n)), [], 0


def _frames_of(d: Direction, direction: np.ndarray, at: Mapping[Direction, slice | np.ndarray] | None,
               ) -> slice | np.ndarray:
    """Where direction ``d``'s frames are among a plan's (``at``'s, when the caller said)."""
    return np.flatnonzero(direction == int(d)) if at is None else at[d]


class DelayLine(DeliveryQueues):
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
        super().__init__()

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

    @property
    def immediate(self) -> bool:
        """Whether every frame leaves the moment it is ready (no delay, no jitter, nothing queued)."""
        return (self.delay_s == 0.0 and self._delay_ramp is None and self._jitter is None
                and not self._pending[0] and not self._pending[1])

    def plan(self, d: Direction, t_ready_s: np.ndarray) -> np.ndarray:
        """`push`'s delivery times for frames ready at ``t_ready_s`` (ascending) in direction
        ``d``, all at once, with the same draws and float operations; nothing is queued (the caller
        holds the frames, and hands back the undelivered ones with `requeue`)."""
        n = len(t_ready_s)
        r = self._delay_ramp
        t = t_ready_s + self.delay_s if r is None else np.array([x + r.at(x) for x in t_ready_s.tolist()])
        if self._jitter is not None and n:
            rj = self._jitter_ramp
            j = np.full(n, self.jitter_s) if rj is None else np.array([rj.at(x) for x in t_ready_s.tolist()])
            u = self._jitter[d].uniforms(n)
            if self._exp:  # math.log1p per number: NumPy's may differ from it in the last bit
                t = t + np.array([-a * math.log1p(-b) for a, b in zip(j.tolist(), u.tolist(), strict=True)])
            else:
                t = t + j * u
        if n:  # FIFO: never ahead of the frame before, nor of the last one planned (t is ours: in place)
            np.maximum(np.maximum.accumulate(t, out=t), self._last[d], out=t)
            self._last[d] = float(t[-1])
        return t

    def take_pending(self) -> tuple[list[Delivery], list[Delivery]]:
        """Every queued delivery, per direction (for a shell that takes over the delivering)."""
        out = (list(self._pending[0]), list(self._pending[1]))
        self._pending[0].clear()
        self._pending[1].clear()
        return out

    def requeue(self, d: Direction, deliveries: list[Delivery]) -> None:
        """Queue deliveries planned by `plan` that are not yet due (in order, after any queued)."""
        self._pending[d].extend(deliveries)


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

    def plan(self, direction: np.ndarray, seq: np.ndarray, t_offer_s: np.ndarray,
             at: Mapping[Direction, slice | np.ndarray] | None = None) -> np.ndarray:
        """`offer` for many frames at once, in the given (time) order: each frame's delivery time,
        NaN when lost. Counts them offered and lost and records their fates exactly as one
        `offer` per frame would; the caller delivers the others itself (and counts them delivered)
        or hands them back to ``line.requeue``. ``at``: where each direction's frames are in the
        arrays, when the caller knows (the twin, which interleaved them, as slices); else they are
        found from ``direction``."""
        n = len(seq)
        t_deliver = np.full(n, math.nan)
        record = not isinstance(self.fates, NullFateLog)  # else no fate needs the losses and powers kept
        lost_all = np.zeros(n, dtype=bool) if record else None
        rx_all = np.zeros(n) if self._has_power and record else None
        for d in _DIRECTIONS:
            mine = _frames_of(d, direction, at)
            t = np.ascontiguousarray(t_offer_s[mine])
            if not len(t):
                continue
            lost, rx = self._plan_lost(d, t)
            if lost_all is not None:
                lost_all[mine] = lost
            if rx_all is not None:
                rx_all[mine] = rx
            kept = ~lost
            if kept.all():  # nothing lost: the line's times are the delivery times
                t_deliver[mine] = self.line.plan(d, t)
            else:
                td = np.full(len(t), math.nan)
                td[kept] = self.line.plan(d, t[kept])
                t_deliver[mine] = td
            st = self.stats[d]
            st.offered += len(t)
            k = int(lost.sum())
            if k:
                st.lost[DROP_PHY] = st.lost.get(DROP_PHY, 0) + k
        if lost_all is not None:
            self._record_plan(direction, seq, t_offer_s, lost_all, t_deliver, rx_all)
        return t_deliver

    _has_power = False  # whether fates carry a received power per frame (phy)

    def _plan_lost(self, d: Direction, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Which frames of direction ``d`` offered at ``t_s`` are lost (and their powers, if any),
        drawing what ``offer`` draws."""
        raise NotImplementedError

    def _record_plan(self, direction: np.ndarray, seq: np.ndarray, t_offer_s: np.ndarray, lost: np.ndarray,
                     t_deliver: np.ndarray, rx: np.ndarray | None) -> None:
        log = self.fates
        if isinstance(log, NullFateLog):
            return
        if type(log) is not FateLog:  # a log of its own kind gets its own record() per fate
            for i, (d, s, t, x, td) in enumerate(zip(direction.tolist(), seq.tolist(), t_offer_s.tolist(),
                                                     lost.tolist(), t_deliver.tolist(), strict=True)):
                p = () if rx is None else (float(rx[i]),)
                log.record(d, s, t, DROP_PHY if x else DELIVERED, td, p, attempts=1)
            return
        n = len(seq)
        power = rx is not None
        log.extend({
            "direction": direction.astype(np.uint8), "seq": seq.astype(np.int64),
            "t_enqueue_s": t_offer_s.astype(np.float64), "attempts": np.ones(n, np.uint16),
            "outcome": np.where(lost, OUTCOMES.index(DROP_PHY), OUTCOMES.index(DELIVERED)).astype(np.uint8),
            "t_deliver_s": t_deliver.astype(np.float64),
            "rx_dBm": rx.astype(np.float32) if power else np.zeros(0, np.float32),  # type: ignore[union-attr]
            "rx_offset": np.arange(n, dtype=np.int64) if power else np.zeros(n, np.int64),
            "ack_dBm": np.full(n if power else 0, np.nan, np.float32),
            "t_mac_s": np.full(n, np.nan)})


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

    def _plan_lost(self, d: Direction, t_s: np.ndarray) -> tuple[np.ndarray, None]:
        r = self._ramps[d]
        p = self.loss[d] if r is None else np.array([r.at(t) for t in t_s.tolist()])
        return self._draws[d].uniforms(len(t_s)) < p, None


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
