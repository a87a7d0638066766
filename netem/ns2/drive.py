"""Run the ``dcf`` model on exactly the traffic of an NS2 setup, through the model interface.

Offer times are NS2's CBR instants (`cbr_times` reproduces them: the first packet at start, each
next one an ``interval`` later, accumulated in floating point as NS2's timer does), shifted so the
measured traffic starts at 0 on an idle MAC; the s2m flow starts ``s2m_phase`` of an interval
later (0: the same instants, m2s first -- NS2 runs same-time events FIFO and starts m2s first).
The driver advances the model whenever its deadline is due, like ``teleop channel``, so the
incremental path is what is compared.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from common.rng import stream
from netem.link import Direction, Frame
from netem.models import REGISTRY
from netem.ns2.script import T0_S, Ns2Setup


def cbr_times(setup: Ns2Setup, direction: str = "m2s") -> np.ndarray:
    """NS2's CBR send instants of one direction (from its start to its stop), minus T0_S."""
    out = []
    t = setup.t_start_s(direction)
    stop = setup.t_stop_s + (t - T0_S)
    while t < stop:
        out.append(t - T0_S)
        t = t + setup.interval_s
    return np.array(out)


def offers(setup: Ns2Setup) -> list[tuple[float, Direction, int]]:
    """Every (time, direction, seq) both flows offer, in time order, m2s first at equal times."""
    rows = []
    for d in setup.directions:
        direction = Direction.M2S if d == "m2s" else Direction.S2M
        rows += [(t, direction, k) for k, t in enumerate(cbr_times(setup, d).tolist())]
    rows.sort(key=lambda r: (r[0], int(r[1])))
    return rows


@dataclass
class DirResult:
    """The per-direction numbers both NS2 and dcf runs reduce to."""

    sent: int
    delivered: int
    queue_drops: int
    mac_drops: int
    delays_s: np.ndarray = field(repr=False)
    arp_drops: int = 0

    @property
    def loss(self) -> float:
        return 1.0 - self.delivered / self.sent if self.sent else math.nan

    def p50_ms(self) -> float:
        return float(np.median(self.delays_s)) * 1e3 if len(self.delays_s) else math.nan

    @classmethod
    def from_flow(cls, ft) -> DirResult:  # ft: netem.ns2.trace.FlowTrace
        mac = ft.sent - ft.delivered - ft.queue_drops - ft.arp_drops
        return cls(ft.sent, ft.delivered, ft.queue_drops, mac, ft.delays_s(), ft.arp_drops)


@dataclass
class DcfRun:
    wall_s: float
    events: int
    dirs: dict[str, DirResult]


def run_dcf(setup: Ns2Setup, seed: int, batch: bool = False) -> DcfRun:
    """``seed`` feeds common.rng's channel streams, as ``teleop channel --seed`` does."""
    dirs = [Direction.M2S, Direction.S2M] if setup.two_way else [Direction.M2S]
    rngs = {Direction.M2S: stream(seed, "channel_m2s"), Direction.S2M: stream(seed, "channel_s2m")}
    model = REGISTRY["dcf"](setup.cfg, rngs, 1.0 / setup.interval_s)
    size = setup.payload_B
    offer, advance, deadline = model.offer, model.advance, model.next_deadline_s
    rows = offers(setup)
    w0 = time.perf_counter()
    for t, d, k in rows:
        if not batch:
            dl = deadline()
            if dl is not None and dl <= t:
                advance(t)
        offer(Frame(d, k, t, size), t)
    t_end = setup.t_end_s - T0_S
    advance(t_end)
    wall = time.perf_counter() - w0
    out: dict[str, DirResult] = {}
    for d in dirs:
        st = model.stats[d]
        mac = st.lost.get("retries", 0) + st.lost.get("collision", 0)
        out[d.label] = DirResult(st.offered, st.delivered, st.lost.get("queue", 0), mac, np.asarray(st.delay_s))
    return DcfRun(wall, model.events, out)
