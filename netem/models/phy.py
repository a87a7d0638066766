"""``phy``: one independent shadowing draw per packet (Eqs. 4-5), no MAC: what the charts assume.

Each offered frame gets a fresh ``X ~ N(0, sigma)``; it is received when ``Pr = mean(d) + X`` is at
least the receive threshold (NS2's ``Pr >= RXThresh_``), so the loss rate is exactly Eq. 5's
``Phi((Pmin - mean) / sigma)``. No airtime, no retries, no queue: delivery is after ``delay_s``
(+ jitter). `RadioTimeline` is shared with the ``retry`` model: it evaluates the radio settings at
a given time, following any ``radio.*`` schedule, and costs one tuple return when nothing is
scheduled.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from netem.config import ChannelConfig, RadioParams
from netem.fading import link_process
from netem.link import Direction, Frame
from netem.models.simple import PerPacketLossChannel
from netem.propagation import drop_probability, mean_rx_dbm
from netem.schedule import Schedule


class RadioState(NamedTuple):
    """The radio at one instant: what a frame sent then is received with."""

    mean_dBm: float  # mean received power at the distance (Eq. 3)
    sigma_dB: float  # shadowing deviation (Eq. 4)
    rx_dBm: float  # receive threshold (NS2's RXThresh_)
    cs_dBm: float  # carrier-sense threshold (CSThresh_)
    d_m: float  # distance


class RadioTimeline:
    """Radio settings over time: ``at(t) -> RadioState``."""

    def __init__(self, radio: RadioParams, schedule: Schedule | None = None) -> None:
        self.radio = radio
        self._ramps = (schedule or Schedule()).section("radio")
        self.static = not self._ramps
        self._const = self._eval(0.0)

    def at(self, t_s: float) -> RadioState:
        return self._const if self.static else self._eval(t_s)

    def settings_at(self, t_s: float) -> RadioParams:
        """Every radio setting at ``t_s`` (the scheduled ones at their value then)."""
        if self.static:
            return self.radio
        vals = {k: ramp.at(t_s) for k, ramp in self._ramps.items() if k != "pt_dBm"}
        if "pt_dBm" in self._ramps:
            vals["pt_mW"] = 10.0 ** (self._ramps["pt_dBm"].at(t_s) / 10.0)
        return dataclasses.replace(self.radio, pt_dBm=None, **vals)

    def _eval(self, t_s: float) -> RadioState:
        r, ramps = self.radio, self._ramps

        def v(name: str) -> float:
            ramp = ramps.get(name)
            return getattr(r, name) if ramp is None else ramp.at(t_s)

        pt_mW = 10.0 ** (ramps["pt_dBm"].at(t_s) / 10.0) if "pt_dBm" in ramps else v("pt_mW")
        d = v("d_m")
        mean = mean_rx_dbm(
            pt_mW, v("gt_dBi"), v("gr_dBi"), v("freq_Hz"), v("L"), v("d0_m"), v("n"), d
        )
        return RadioState(mean, v("sigma_dB"), v("pmin_dBm"), v("cs_dBm"), d)

    def frame_loss(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """Eq. 5 per-frame drop probability at time(s) ``t_s`` (an array gives an array)."""
        if np.ndim(t_s) == 0:
            r = self.at(float(t_s))
            return float(drop_probability(r.mean_dBm, r.rx_dBm, r.sigma_dB))
        t = np.asarray(t_s, dtype=float)
        if self.static:  # one value for every instant: no per-element evaluation
            return np.full(t.shape, self.frame_loss(0.0))
        return np.array([self.frame_loss(float(x)) for x in t])


class PhyChannel(PerPacketLossChannel):
    """Independent Eq. 5 loss per frame, per direction; fates record the drawn power."""

    def __init__(self, cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator]) -> None:
        super().__init__(cfg, rngs)
        self.radio = RadioTimeline(cfg.radio, cfg.schedule)
        self.link = link_process(cfg.radio, cfg.fading, cfg.schedule, rngs[Direction.M2S])

    def offer(self, frame: Frame, now_s: float) -> None:
        d = frame.direction
        self.stats[d].offered += 1
        mean, sigma, rx, _cs, _dist = self.radio.at(now_s)
        if self.link is None:
            pr = mean + sigma * self._draws[d].normal()
        else:  # the iid draw stays drawn (sigma 0 under correlated shadowing): no stream shifts
            pr = mean + self.link.iid_sigma(sigma) * self._draws[d].normal() + self.link.offset_db(now_s)
        # NS2 wireless-phy.cc: below RXThresh_ the frame is not received
        self._settle(frame, now_s, pr < rx, (pr,))

    _has_power = True

    def _plan_lost(self, d: Direction, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = self._draws[d].normals(len(t_s))
        link = self.link
        if self.radio.static:
            mean, sigma, rx, _cs, _dist = self.radio.at(0.0)
            if link is None:  # mean + sigma * z, in the draws' own array
                pr = np.add(mean, np.multiply(sigma, z, out=z), out=z)
            else:
                pr = mean + link.iid_sigma(sigma) * z + link.offsets_db(t_s)
            return pr < rx, pr
        states = [self.radio.at(t) for t in t_s.tolist()]  # the radio per frame, as `offer` reads it
        sig = np.array([s.sigma_dB for s in states])
        if link is None:
            pr = np.array([s.mean_dBm for s in states]) + sig * z
        else:
            pr = np.array([s.mean_dBm for s in states]) + np.array([link.iid_sigma(x) for x in sig]) * z
            pr = pr + link.offsets_db(t_s)
        return pr < np.array([s.rx_dBm for s in states]), pr


def make_phy(
    cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], rate_hz: float
) -> PhyChannel:
    return PhyChannel(cfg, rngs)
