"""``burst``: Gilbert-Elliott loss, a two-state Markov chain stepped once per packet and direction.

States G(ood) and B(ad); per packet the chain first moves (G->B with ``p_gb``, B->G with ``p_bg``),
then the packet is lost with ``loss_good`` or ``loss_bad``. Each direction has its own chain,
started from the stationary distribution so statistics hold from the first packet. Like
``tc netem loss gemodel``, the chain is indexed by packets, not by time: halving the packet rate
doubles the mean burst duration in seconds. All four parameters may follow a schedule
(``burst.p_gb``, ...).

Analytics (used by the tests and by ``teleop channel``):
    pi_B = p_gb / (p_gb + p_bg),   mean loss = (1 - pi_B) loss_good + pi_B loss_bad,
    mean burst length (consecutive losses) = P(loss) / P(loss, then no loss)
    -> 1 / p_bg for the classic Gilbert case (loss_good = 0, loss_bad = 1).
"""

from __future__ import annotations

import numpy as np

from netem.config import BurstParams, ChannelConfig
from netem.link import Direction, Frame
from netem.models.simple import PerPacketLossChannel

_NAMES = ("p_gb", "p_bg", "loss_good", "loss_bad")


class GilbertElliottChannel(PerPacketLossChannel):
    def __init__(self, cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator]) -> None:
        super().__init__(cfg, rngs)
        self.params = cfg.burst
        self._ramps = cfg.schedule.section("burst")
        pi_b = stationary_bad(cfg.burst)
        self.bad = {d: self._draws[d].uniform() < pi_b for d in Direction}

    def _at(self, t_s: float) -> tuple[float, float, float, float]:
        p = self.params
        if not self._ramps:
            return p.p_gb, p.p_bg, p.loss_good, p.loss_bad
        r = self._ramps
        vals = [r[n].at(t_s) if n in r else getattr(p, n) for n in _NAMES]
        return vals[0], vals[1], vals[2], vals[3]

    def offer(self, frame: Frame, now_s: float) -> None:
        d = frame.direction
        st = self.stats[d]
        st.offered += 1
        dr = self._draws[d]
        u_move, u_loss = dr.uniform(), dr.uniform()
        self.bad[d], lost = _step(self.bad[d], u_move, u_loss, *self._at(now_s))
        self._settle(frame, now_s, lost)

    def _plan_lost(self, d: Direction, t_s: np.ndarray) -> tuple[np.ndarray, None]:
        # `offer`'s two uniforms per frame, in the same order; the chain is sequential, so a loop
        u = self._draws[d].uniforms(2 * len(t_s)).tolist()
        lost = np.zeros(len(t_s), dtype=bool)
        bad = self.bad[d]
        for i, t in enumerate(t_s.tolist()):
            bad, lost[i] = _step(bad, u[2 * i], u[2 * i + 1], *self._at(t))
        self.bad[d] = bad
        return lost, None


def _step(bad: bool, u_move: float, u_loss: float, p_gb: float, p_bg: float, l_g: float,
          l_b: float) -> tuple[bool, bool]:
    """One packet of one direction's chain: it moves first (G->B with p_gb, B->G with p_bg), then
    the packet is lost with its new state's loss. The new state, and whether the packet is lost."""
    bad = (u_move >= p_bg) if bad else (u_move < p_gb)
    return bad, u_loss < (l_b if bad else l_g)


def make_burst(
    cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], rate_hz: float
) -> GilbertElliottChannel:
    return GilbertElliottChannel(cfg, rngs)


def stationary_bad(p: BurstParams) -> float:
    return p.p_gb / (p.p_gb + p.p_bg)


def stationary_loss(p: BurstParams) -> float:
    pi_b = stationary_bad(p)
    return (1 - pi_b) * p.loss_good + pi_b * p.loss_bad


def mean_burst_length(p: BurstParams) -> float:
    """Mean number of consecutive lost packets: P(loss) / P(a loss followed by a delivery)."""
    pi = np.array([1 - stationary_bad(p), stationary_bad(p)])
    lose = np.array([p.loss_good, p.loss_bad])
    move = np.array([[1 - p.p_gb, p.p_gb], [p.p_bg, 1 - p.p_bg]])
    p_loss = float(pi @ lose)
    p_end = float((pi * lose) @ move @ (1 - lose))
    return p_loss / p_end if p_end > 0 else float("inf")


def params_for(mean_loss: float, mean_burst: float) -> BurstParams:
    """The classic Gilbert chain (loss_good 0, loss_bad 1) with this mean loss and burst length."""
    p_bg = 1.0 / mean_burst
    return BurstParams(
        p_gb=p_bg * mean_loss / (1 - mean_loss), p_bg=p_bg, loss_good=0.0, loss_bad=1.0
    )
