"""The simplest channels: ideal, constant delay, independent (Bernoulli) loss per packet.

Fates are decided the moment a frame is offered, so these models have no internal events; their
only deadlines are pending deliveries. With a constant delay nothing can reorder.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from netem.config import ChannelConfig
from netem.link import Delivery, Direction, DirectionStats, Frame


class BernoulliDelayChannel:
    """Each frame is lost with probability ``loss[dir]``, else delivered after ``delay_s``."""

    def __init__(self, loss: dict[Direction, float], delay_s: float, rngs: dict[Direction, np.random.Generator]) -> None:
        self.loss = loss
        self.delay_s = delay_s
        self.rngs = rngs
        self.stats = {d: DirectionStats() for d in Direction}
        self._pending: dict[Direction, deque[Delivery]] = {d: deque() for d in Direction}

    def offer(self, frame: Frame, now_s: float) -> None:
        st = self.stats[frame.direction]
        st.offered += 1
        p = self.loss[frame.direction]
        # Always draw, even at p = 0, so a scenario's fates do not shift when a loss is changed.
        if self.rngs[frame.direction].random() < p:
            st.count_loss("phy")
            return
        self._pending[frame.direction].append(Delivery(now_s + self.delay_s, frame))

    def advance(self, now_s: float) -> list[Delivery]:
        out: list[Delivery] = []
        for d in Direction:
            q = self._pending[d]
            st = self.stats[d]
            while q and q[0].t_s <= now_s:
                dv = q.popleft()
                st.delivered += 1
                st.delay_s.append(dv.t_s - dv.frame.t_offer_s)
                out.append(dv)
        out.sort(key=lambda dv: dv.t_s)
        return out

    def next_deadline_s(self) -> float | None:
        heads = [q[0].t_s for q in self._pending.values() if q]
        return min(heads) if heads else None


def _loss_per_direction(cfg: ChannelConfig) -> dict[Direction, float]:
    return {
        Direction.M2S: cfg.loss if cfg.loss_m2s is None else cfg.loss_m2s,
        Direction.S2M: cfg.loss if cfg.loss_s2m is None else cfg.loss_s2m,
    }


def make_ideal(cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], rate_hz: float) -> BernoulliDelayChannel:
    return BernoulliDelayChannel({d: 0.0 for d in Direction}, 0.0, rngs)


def make_delay(cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], rate_hz: float) -> BernoulliDelayChannel:
    return BernoulliDelayChannel({d: 0.0 for d in Direction}, cfg.delay_s, rngs)


def make_bernoulli(cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], rate_hz: float) -> BernoulliDelayChannel:
    return BernoulliDelayChannel(_loss_per_direction(cfg), cfg.delay_s, rngs)
