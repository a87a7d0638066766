"""``retry``: 802.11 DCF retransmissions for one sender on an idle medium, in closed form.

Each direction is one station sending to the other over a medium of its own (no contention between
the two directions: that is the event-driven ``dcf`` model's job). Every packet's whole MAC history
is computed the moment it is offered, with NS2 2.35's timing (shared reference ns2-80211.md):

    arrive at the MAC     t_a = t_offer + LL delay (25 us)
    FIFO / tail drop      at most queue_limit - 1 frames wait behind the one in service
                          (NS2 DropTail drops when length + 1 >= qlim_)
    attempt i starts      t_0 = max(t_a, end of the previous frame) + DIFS + B_0*slot
                          t_i = t_{i-1} + F (+ EIFS) + DIFS + B_i*slot
      B_i ~ U{0..cw_i-1} (NS2, mac.backoff: ns2) or U{0..cw_i} (mac.backoff: standard),
      cw_0 = cw_min, cw_{i+1} = min(2 cw_i + 1, cw_max)
      F = T_DATA + SIFS + T_ACK + 4 us (the ACK timeout); + EIFS when the ACK was sensed but not
      decodable (cs_dBm <= Pr_ack < pmin_dBm; never happens when the thresholds are equal)
    DATA decoded          Pr_data = mean(d) + N(0, sigma) >= pmin_dBm (fresh draw per attempt)
      delivered once      t_i + T_DATA + d/c + LL delay (a later copy is a suppressed duplicate)
    ACK decoded           Pr_ack = mean(d) + N(0, sigma) >= pmin_dBm (fresh draw, at the sender)
      frame done          t_i + T_DATA + SIFS + T_ACK + 2 d/c; cw resets; NS2 then runs a
                          post-backoff DIFS + U{0..cw_min-1} slots, which a frame already waiting
                          (or arriving before it ends) inherits instead of its own DIFS + backoff
    retry limit           after limit transmissions in total the frame is dropped ("retries")
                          -- unless some DATA copy got through, in which case the receiver has
                          delivered it and only the sender believes it lost

That gives the reference note's ``D_k = 25 us + sum A_i + k F + T_DATA + d/c + 25 us + queueing``.
Airtimes use ``mac.packet_B``, the IP packet of ``traffic.payload_B`` (the scenario derives it:
payload + 8 B UDP + 20 B IPv4, NS2's packet ``size``), so the real-time emulator and the
virtual-time twin time frames identically. A frame arriving while the previous
frame of the same station is still being served waits in the station's FIFO: saturation therefore
shows up as queueing delay and as ``queue`` drops, exactly as in NS2.

Random numbers per attempt: two normals (DATA, ACK: always both, so fates do not shift when only a
threshold changes) and one uniform (backoff); one uniform per post-backoff.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from netem.config import ChannelConfig
from netem.fading import link_process
from netem.fates import DELIVERED, DROP_QUEUE, DROP_RETRIES, NAN, FateLog
from netem.link import Delivery, Direction, DirectionStats, Frame
from netem.mac_params import MacParams
from netem.models.phy import RadioTimeline
from netem.models.simple import DelayLine, Draws
from netem.propagation import C_M_PER_S


class _Station:
    __slots__ = ("entries", "t_free", "t_post_end", "queue_peak")

    def __init__(self) -> None:
        self.entries: deque[float] = deque()  # MAC-entry times of accepted frames, non-decreasing
        self.t_free = -math.inf  # the MAC is done with the last accepted frame
        self.t_post_end = -math.inf  # end of the post-success backoff (-inf after a drop)
        self.queue_peak = 0


class RetryChannel:
    def __init__(self, cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator]) -> None:
        mac = cfg.mac
        self.mac = mac
        self.radio = RadioTimeline(cfg.radio, cfg.schedule)
        self.link = link_process(cfg.radio, cfg.fading, cfg.schedule, rngs[Direction.M2S])
        self._draws = {d: Draws(rngs[d]) for d in Direction}
        self._st = {d: _Station() for d in Direction}
        self.line = DelayLine(cfg, rngs)
        # The twin asks for the deadline on every pass: skip the delegating method's extra call.
        self.next_deadline_s = self.line.next_deadline_s  # type: ignore[method-assign]
        self.stats = {d: DirectionStats() for d in Direction}
        self.fates = FateLog()
        self._limit = mac.retry_limit()
        self._t_data = mac.t_data_s()
        self._t_ack = mac.t_ack_s
        self._timeout = mac.ack_timeout_s()
        self._difs = mac.difs_s
        self._eifs = mac.eifs_s
        self._sifs = mac.sifs_s
        self._slot = mac.slot_s
        self._ll = mac.ll_delay_s
        self._std = mac.backoff == "standard"

    def _backoff_s(self, d: Direction, cw: int) -> float:
        n = cw + 1 if self._std else cw
        return self._difs + int(self._draws[d].uniform() * n) * self._slot

    def offer(self, frame: Frame, now_s: float) -> None:
        d = frame.direction
        st = self.stats[d]
        sta = self._st[d]
        st.offered += 1
        t_a = now_s + self._ll
        q = sta.entries
        while q and q[0] <= t_a:
            q.popleft()
        if len(q) + 1 >= self.mac.queue_limit:
            st.count_loss(DROP_QUEUE)
            self.fates.record(d, frame.seq, now_s, DROP_QUEUE, attempts=0)
            return
        entry = t_a if t_a > sta.t_free else sta.t_free
        q.append(entry)
        if entry > t_a and len(q) > sta.queue_peak:  # q now holds exactly the frames waiting
            sta.queue_peak = len(q)
        t_tx = (
            sta.t_post_end
            if entry < sta.t_post_end
            else entry + self._backoff_s(d, self.mac.cw_min)
        )

        draws = self._draws[d]
        rx: list[float] = []
        ack: list[float] = []
        t_rx = NAN
        cw = self.mac.cw_min
        for i in range(self._limit):
            mean, sigma, rx_th, cs_th, dist = self.radio.at(t_tx)
            if self.link is None:
                p_data = mean + sigma * draws.normal()
                p_ack = mean + sigma * draws.normal()
            else:  # the link's process at the DATA's instant and at its ACK's (SIFS after its end)
                sg = self.link.iid_sigma(sigma)
                fd = self.link.offsets_db(np.array([t_tx, t_tx + self._t_data + self._sifs]))
                p_data = mean + sg * draws.normal() + fd[0]
                p_ack = mean + sg * draws.normal() + fd[1]
            data_ok = p_data >= rx_th
            rx.append(p_data)
            ack.append(p_ack if data_ok else NAN)
            prop = dist / C_M_PER_S
            if data_ok and t_rx != t_rx:  # first decoded copy (t_rx is NaN until then)
                t_rx = t_tx + self._t_data + prop + self._ll
            if data_ok and p_ack >= rx_th:
                sta.t_free = t_tx + self._t_data + self._sifs + self._t_ack + 2 * prop
                sta.t_post_end = sta.t_free + self._backoff_s(d, self.mac.cw_min)
                break
            t_fail = t_tx + self._timeout
            if data_ok and p_ack >= cs_th:
                t_fail += self._eifs  # ACK sensed but undecodable
            if i == self._limit - 1:
                sta.t_free = t_fail
                sta.t_post_end = -math.inf
                break
            cw = self.mac.next_cw(cw)
            t_tx = t_fail + self._backoff_s(d, cw)
        if t_rx != t_rx:
            st.count_loss(DROP_RETRIES)
            self.fates.record(
                d, frame.seq, now_s, DROP_RETRIES, rx_dBm=rx, ack_dBm=ack, t_mac_s=entry
            )
            return
        t = self.line.push(frame, t_rx)
        self.fates.record(d, frame.seq, now_s, DELIVERED, t, rx, ack_dBm=ack, t_mac_s=entry)

    def advance(self, now_s: float) -> list[Delivery]:
        return self.line.pop_due(now_s, self.stats)

    def next_deadline_s(self) -> float | None:
        return self.line.next_deadline_s()

    def queue_peak(self, d: Direction) -> int:
        """Most frames seen waiting behind the one in service (``queue_limit - 1`` = full)."""
        return self._st[d].queue_peak


def make_retry(
    cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], rate_hz: float
) -> RetryChannel:
    return RetryChannel(cfg, rngs)


def mean_backoff_slots(mac: MacParams, cw: int) -> float:
    return (cw - 1) / 2 if mac.backoff == "ns2" else cw / 2


def exchange_s(mac: MacParams, d_m: float) -> float:
    """Medium time of one successful first-attempt DATA+ACK exchange, contention included."""
    prop = d_m / C_M_PER_S
    return (
        mac.difs_s
        + mean_backoff_slots(mac, mac.cw_min) * mac.slot_s
        + mac.t_data_s()
        + mac.sifs_s
        + mac.t_ack_s
        + 2 * prop
    )


def mean_service_s(mac: MacParams, d_m: float, p_frame: float) -> float:
    """Expected time a frame holds its station's MAC, given a per-frame loss ``p_frame``.

    Attempt i fails when the DATA or the ACK is lost (each independently with ``p_frame``); a
    failed attempt costs the ACK timeout, a successful one the exchange; contention per attempt
    is DIFS plus the mean backoff of that attempt's window.
    """
    prop = d_m / C_M_PER_S
    q = 1.0 - (1.0 - p_frame) ** 2
    ok = mac.t_data_s() + mac.sifs_s + mac.t_ack_s + 2 * prop
    fail = mac.ack_timeout_s()
    limit = mac.retry_limit()
    total, reach, cw = 0.0, 1.0, mac.cw_min
    for _ in range(limit):
        contend = mac.difs_s + mean_backoff_slots(mac, cw) * mac.slot_s
        total += reach * (contend + (1 - q) * ok + q * fail)
        reach *= q
        cw = mac.next_cw(cw)
    return total


def app_loss(p_frame: float | np.ndarray, mac: MacParams) -> float | np.ndarray:
    """Loss the application sees without queue drops: every one of the R DATA copies lost."""
    return p_frame ** mac.retry_limit()
