"""How `teleop thresholds` puts a controlled mean loss on a system's channel (analysis/thresholds.py).

A constant level (stepped method) or a linear ramp in time (ramp method), in both directions, as
scenario overrides: Bernoulli loss, a Gilbert-Elliott burst loss, or the ``phy`` shadowing channel
at the distance that gives the loss (Eq. 5 inverted). `configured_loss` reads back what a channel
configuration puts on it at any time, so the ramp's windows can be set against their mean loss.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.errors import ConfigError

RAMP_POINTS = 200  # breakpoints of a ramp that is not linear in the scheduled setting (burst, phy)


@dataclass(frozen=True)
class LossApplication:
    """How a mean loss L is put on the system's channel, in both directions.

    bernoulli: ``channel.loss = L`` (independent per packet). burst: the classic Gilbert chain with
    stationary loss L and mean burst ``burst_len`` packets (netem.models.burst.params_for). phy:
    the scenario's radio at the distance where Eq. 5 gives L (netem.propagation.distance_for_loss).
    """

    model: str = "bernoulli"
    burst_len: float = 4.0
    radio: Any = None  # netem.config.RadioParams, for phy
    # Overrides back to the default of the scenario's own loss settings this model does not read
    # (`replaced_settings`): the loss model replaces the channel's loss, so S3's or burst's own
    # loss settings are not a mistake here, and would otherwise be refused as unread.
    resets: tuple[str, ...] = ()
    # The system's channel is a recorded link (model trace): its fates and delays stay, and the
    # loss is *added* on top of them, independent per packet (netem/models/trace.py); the x axis is
    # then the added loss, not the total.
    on_trace: bool = False

    def describe(self) -> str:
        if self.on_trace:
            text = ("the recorded link (channel.trace) with a Bernoulli loss added on top, independent per "
                    "packet, the same in both directions (the axis is the added loss)")
        elif self.model == "bernoulli":
            text = "Bernoulli loss, independent per packet, the same mean loss in both directions"
        elif self.model == "burst":
            text = (f"Gilbert-Elliott burst loss (mean burst {self.burst_len:g} packets), the same "
                    "stationary loss in both directions")
        else:
            text = ("the phy shadowing channel (Eq. 5, one draw per packet) at the distance whose "
                    "drop probability is the loss, both directions")
        if self.resets:
            text += f" (in place of the scenario's {', '.join(r.split('=')[0] for r in self.resets)})"
        return text

    def max_level(self) -> float:
        if self.model == "burst":  # p_gb <= 1: the classic chain's loss is at most 1 / (1 + p_bg)
            return 1.0 / (1.0 + 1.0 / self.burst_len)
        return 1.0 if self.model == "bernoulli" else 0.999

    def _check(self, level: float, what: str) -> None:
        top = self.max_level()
        if not 0.0 <= level <= top:
            if self.model == "burst":
                why = (f"a Gilbert chain with mean bursts of {self.burst_len:g} packets gives a loss of at most "
                       f"{top * 100:.4g} % (p_gb <= 1)")
            else:
                why = f"a loss must be in [0, {'1]' if top == 1.0 else '1)'} for the {self.model} model"
            raise ConfigError(what, level, why)

    def _distance(self, level: float) -> float:
        from netem.propagation import distance_for_loss

        r = self.radio
        if level <= 0.0:
            return r.d0_m
        d = distance_for_loss(level, r.pt_mW, r.gt_dBi, r.gr_dBi, r.freq_Hz, r.L, r.d0_m, r.n,
                              r.pmin_dBm, r.sigma_dB)
        return r.d0_m if math.isnan(d) else d

    def level_overrides(self, level: float) -> list[str]:
        """Overrides that put a constant mean loss ``level`` on the channel."""
        self._check(level, "--levels")
        base = ["channel.schedule={}", *self.resets]
        if self.on_trace:
            return [*base, f"channel.loss={level!r}", "channel.loss_m2s=null", "channel.loss_s2m=null"]
        if self.model == "bernoulli":
            return [*base, "channel.model=bernoulli", f"channel.loss={level!r}",
                    "channel.loss_m2s=null", "channel.loss_s2m=null"]
        if self.model == "burst":
            from netem.models.burst import params_for

            b = params_for(level, self.burst_len)
            return [*base, "channel.model=burst", f"channel.burst.p_gb={min(1.0, b.p_gb)!r}",
                    f"channel.burst.p_bg={b.p_bg!r}", "channel.burst.loss_good=0", "channel.burst.loss_bad=1"]
        return [*base, "channel.model=phy", f"channel.radio.d_m={self._distance(level)!r}", "channel.radio.pt_dBm=null"]

    def ramp_overrides(self, loss_max: float, ramp_s: float) -> list[str]:
        """Overrides for one trial of ``ramp_s`` whose configured loss rises linearly 0 -> loss_max."""
        self._check(loss_max, "--ramp-max")
        base = ["channel.schedule={}", *self.resets, f"duration_s={ramp_s!r}"]
        if self.on_trace:
            return [*base, "channel.loss_m2s=null", "channel.loss_s2m=null",
                    f"channel.schedule.loss=[[0, 0.0], [{ramp_s!r}, {loss_max!r}]]"]
        if self.model == "bernoulli":
            return [*base, "channel.model=bernoulli", "channel.loss_m2s=null", "channel.loss_s2m=null",
                    f"channel.schedule.loss=[[0, 0.0], [{ramp_s!r}, {loss_max!r}]]"]
        ts = np.linspace(0.0, ramp_s, RAMP_POINTS + 1)
        levels = loss_max * ts / ramp_s
        if self.model == "burst":
            p_bg = 1.0 / self.burst_len
            pts = [[float(t), min(1.0, float(p_bg * x / (1.0 - x)))] for t, x in zip(ts, levels, strict=True)]
            return [*base, "channel.model=burst", f"channel.burst.p_bg={p_bg!r}", "channel.burst.loss_good=0",
                    "channel.burst.loss_bad=1", f"channel.schedule.burst.p_gb={pts!r}"]
        pts = [[float(t), float(self._distance(x))] for t, x in zip(ts, levels, strict=True)]
        return [*base, "channel.model=phy", "channel.radio.pt_dBm=null", f"channel.schedule.radio.d_m={pts!r}"]


def replaced_settings(channel: Any, model: str, user_overrides: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Overrides putting back to their defaults the settings of ``channel`` (the scenario's, a
    netem.config.ChannelConfig) that the loss ``model`` does not read, except the radio (where the
    system is: Table VI's geometry stays on record) and those the user set on the command line (a
    setting of theirs the model ignores stays a mistake, refused in one line)."""
    from netem.config import ChannelConfig, settings
    from netem.schedule import model_reads

    default = dict(settings(ChannelConfig()))
    mine = {o.split("=", 1)[0].strip() for o in user_overrides}
    return tuple(f"channel.{name}={json.dumps(default[name])}" for name, value in settings(channel)
                 if not name.startswith("radio.") and value != default[name] and not model_reads(model, name)
                 and f"channel.{name}" not in mine)


def configured_loss(cfg: Any, t_s: np.ndarray) -> np.ndarray:
    """The channel's configured mean loss at times ``t_s``, averaged over the two directions."""
    t_s = np.asarray(t_s, dtype=float)
    if cfg.model in ("bernoulli", "trace"):  # on a trace: the loss added on top of the recorded one
        out = np.zeros_like(t_s)
        for own in ("loss_m2s", "loss_s2m"):
            static = getattr(cfg, own)
            ramp = cfg.schedule.get(own) or (cfg.schedule.get("loss") if static is None else None)
            val = cfg.loss if static is None else static
            out += np.asarray(ramp.at_many(t_s)) if ramp is not None else val
        return out / 2.0
    if cfg.model in ("phy", "retry"):
        from netem.models.phy import RadioTimeline
        from netem.models.retry import app_loss

        p = np.asarray(RadioTimeline(cfg.radio, cfg.schedule).frame_loss(t_s))
        return np.asarray(app_loss(p, cfg.mac)) if cfg.model == "retry" else p
    if cfg.model == "burst":
        sched = cfg.schedule
        b = cfg.burst

        def v(name: str) -> np.ndarray:
            r = sched.get(f"burst.{name}")
            return np.asarray(r.at_many(t_s)) if r is not None else np.full_like(t_s, getattr(b, name))

        gb, bg = v("p_gb"), v("p_bg")
        pi_b = gb / (gb + bg)
        return pi_b * v("loss_bad") + (1 - pi_b) * v("loss_good")
    if cfg.model in ("ideal", "delay"):
        return np.zeros_like(t_s)
    raise ConfigError("channel.model", cfg.model,
                      "no configured mean loss for this model (use bernoulli, burst or phy)")
