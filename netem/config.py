"""Settings of the wireless channel between master and slave (the scenario's ``channel`` block).

``model`` picks a channel model by name from ``netem.models.REGISTRY``. The radio block records the
paper's propagation parameters (Eqs. 3-5, Table IV, Table VI's n, Pt, d) even for models that do not
use them, so a scenario always says where it is. ``schedule`` makes any numeric setting a function
of time (netem/schedule.py); ``burst`` is the Gilbert-Elliott model's block. docs/channel.md has the
table of which model reads which setting.

Linear vs dB, once and for all: ``pt_mW`` and ``L`` are linear; ``pt_dBm``, ``*_dBi``, ``*_dBm``,
``sigma_dB`` are logarithmic; ``n`` multiplies 10*log10(d/d0) (Eq. 4). NS2 takes antenna gains and
powers linear (2 dBi -> Gt_ = 1.585); netem.propagation converts.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Literal

from common.errors import ConfigError
from common.schema import spec, to_plain
from netem.mac_params import MacParams
from netem.schedule import MODEL_SETTINGS, Schedule, check_model_settings, model_reads, reads_list

# Powers and gains given in dB are taken linear (10^(x/10)) on the way in: beyond +-100 dB (10 MW,
# or a gain of 10^10) a value is a typo, and past ~3000 dB the conversion itself overflows.
DB_BOUND = 100.0


@dataclass(frozen=True)
class RadioParams:
    """Propagation (Eqs. 3-5). Linear vs dB is in each name: mW and dBm are powers, dBi gains."""

    pt_mW: float = field(default=60.0, metadata=spec(gt=0, doc="transmit power (mW, linear)"))
    pt_dBm: float | None = field(
        default=None,
        metadata=spec(
            ge=-DB_BOUND, le=DB_BOUND,
            doc="transmit power in dBm; when set it wins over pt_mW (which is then derived from it)"
        ),
    )
    gt_dBi: float = field(
        default=2.0, metadata=spec(ge=-DB_BOUND, le=DB_BOUND, doc="transmit antenna gain (dBi; NS2 takes it linear)")
    )
    gr_dBi: float = field(default=2.0, metadata=spec(ge=-DB_BOUND, le=DB_BOUND, doc="receive antenna gain (dBi)"))
    # Friis at d0 squares the wavelength and d0: past these bounds (no radio link is there) a float
    # underflows to 0 and Eq. 3 divides by it or takes its log
    freq_Hz: float = field(
        default=2.4e9, metadata=spec(ge=1e3, le=1e12, doc="carrier frequency (paper: unstated)")
    )
    L: float = field(default=1.0, metadata=spec(ge=1, doc="system loss factor, linear (NS2 L_)"))
    d0_m: float = field(default=1.0, metadata=spec(ge=1e-3, le=1e4, doc="reference distance"))
    n: float = field(default=2.3, metadata=spec(gt=0, doc="path loss exponent"))
    sigma_dB: float = field(default=4.0, metadata=spec(ge=0, doc="shadowing deviation"))
    pmin_dBm: float = field(
        default=-83.0, metadata=spec(doc="receive threshold Pmin (Table IV), NS2 RXThresh_")
    )
    cs_dBm: float = field(
        default=-83.0, metadata=spec(doc="carrier-sense threshold (Table IV), NS2 CSThresh_")
    )
    d_m: float = field(default=120.0, metadata=spec(gt=0, doc="master-slave distance"))

    def __post_init__(self) -> None:
        if self.pt_dBm is not None:  # one source of truth: everything downstream reads pt_mW
            object.__setattr__(self, "pt_mW", 10.0 ** (self.pt_dBm / 10.0))

    def check(self, path: str) -> None:
        if self.cs_dBm > self.pmin_dBm:
            raise ConfigError(
                f"{path}.cs_dBm",
                self.cs_dBm,
                f"carrier sense threshold above the receive threshold ({self.pmin_dBm:g} dBm)",
            )


@dataclass(frozen=True)
class BurstParams:
    """Gilbert-Elliott burst loss (model ``burst``): a two-state Markov chain stepped per packet."""

    p_gb: float = field(default=0.05, metadata=spec(ge=0, le=1, doc="P(good -> bad) per packet"))
    p_bg: float = field(default=0.25, metadata=spec(ge=0, le=1, doc="P(bad -> good) per packet"))
    loss_good: float = field(
        default=0.0, metadata=spec(ge=0, le=1, doc="loss probability in the good state (1-k)")
    )
    loss_bad: float = field(
        default=1.0, metadata=spec(ge=0, le=1, doc="loss probability in the bad state (1-h)")
    )

    def check(self, path: str) -> None:
        if self.p_gb + self.p_bg <= 0:
            raise ConfigError(
                f"{path}.p_bg", self.p_bg, "p_gb and p_bg cannot both be 0 (no stationary state)"
            )


MAX_BACKGROUND = 62  # background stations on the medium at most (netem.models.dcf_core.MAX_STA - 2)


@dataclass(frozen=True)
class StationGroup:
    """Background stations of ``dcf`` (``channel.stations``): one collision domain with the master
    and the slave, no hidden terminals. They sit on the perpendicular bisector of the master-slave
    line, the group's first one ``offset_m`` from its midpoint and the others ``spacing_m`` apart beyond it."""

    count: int = field(default=1, metadata=spec(ge=1, le=MAX_BACKGROUND, doc="stations in the group"))
    traffic: Literal["saturated", "cbr", "poisson"] = field(
        default="saturated", metadata=spec(doc="saturated (always a frame to send), cbr or poisson at rate_hz")
    )
    rate_hz: float = field(default=100.0, metadata=spec(gt=0, le=1e5, doc="frames/s per station (cbr, poisson)"))
    packet_B: int = field(
        default=1500, metadata=spec(ge=1, le=2304, doc="IP packet per frame (NS2 packetSize_); the MAC adds 58 B")
    )
    to: Literal["master", "slave", "peer"] = field(
        default="master", metadata=spec(doc="whom each station sends to (peer: the next station of the group)")
    )
    offset_m: float = field(default=0.0, metadata=spec(ge=0, le=1e4, doc="from the master-slave midpoint"))
    spacing_m: float = field(default=1.0, metadata=spec(ge=0, le=1e4, doc="between the group's stations (0: one spot)"))
    start_s: float = field(default=0.0, metadata=spec(ge=0, doc="first frame (cbr: staggered over one interval)"))

    def check(self, path: str) -> None:
        if self.traffic == "saturated" and self.rate_hz != StationGroup.rate_hz:
            raise ConfigError(f"{path}.rate_hz", self.rate_hz, "saturated stations have no rate (leave it out)")
        if self.to == "peer" and self.count < 2:
            raise ConfigError(f"{path}.to", self.to, "a group of one station has no peer")


@dataclass(frozen=True)
class FadingParams:
    """Correlated shadowing and small-scale fading of the master-slave link (netem/fading.py); the
    default is NS2's independent draw per frame."""

    shadowing: Literal["iid", "gudmundson"] = field(
        default="iid",
        metadata=spec(doc="iid: NS2's N(0, sigma) per frame; gudmundson: correlated over distance travelled"),
    )
    decorrelation_m: float = field(
        default=20.0, metadata=spec(gt=0, le=1e5, doc="Gudmundson's decorrelation distance (R = exp(-dx/d_c))")
    )
    small_scale: Literal["none", "rayleigh", "rician"] = field(
        default="none", metadata=spec(doc="small-scale fading on top of the shadowing (sum of sinusoids)")
    )
    rician_K: float = field(default=1.0, metadata=spec(ge=0, le=1e4, doc="Rician K factor (linear)"))
    speed_mps: float = field(
        default=0.0,
        metadata=spec(ge=0, le=1e3, doc="relative speed; 0: the distance travelled follows radio.d_m's schedule"),
    )

    @property
    def active(self) -> bool:
        return self.shadowing != "iid" or self.small_scale != "none"

    def check(self, path: str) -> None:
        unread = [("decorrelation_m", self.shadowing == "gudmundson"), ("rician_K", self.small_scale == "rician"),
                  ("speed_mps", self.active)]
        for name, read in unread:
            if not read and getattr(self, name) != getattr(FadingParams, name):
                raise ConfigError(f"{path}.{name}", getattr(self, name),
                                  f"not read with shadowing {self.shadowing} and small_scale {self.small_scale}")


@dataclass(frozen=True)
class TraceParams:
    """Model ``trace``: replay a recorded link (netem/link_trace.py has the formats, docs/survey.md
    the rules)."""

    path: str = field(default="", metadata=spec(
        doc="a survey or run directory, a fates .npz, an NS2 .tr trace or a .csv (seq, t_send_s, t_recv_s)"))
    end: Literal["refuse", "stop", "loop"] = field(default="refuse", metadata=spec(
        doc="a trial longer than the trace: refused (default), the link stops (every later packet lost), "
        "or the trace starts again"))
    other_rate: Literal["refuse", "resample"] = field(default="refuse", metadata=spec(
        doc="a trace recorded at another rate: refused (default), or resampled by time (each packet "
        "gets the fate of the trace's latest packet sent at or before it)"))
    offset_s: float = field(default=0.0, metadata=spec(
        ge=0, doc="where in the trace the trial starts (a block of a long trace)"))

    def __post_init__(self) -> None:
        # the scenario records where the trace was, whatever directory a child process runs in
        if self.path and not os.path.isabs(self.path):
            object.__setattr__(self, "path", os.path.abspath(self.path))


@dataclass(frozen=True)
class ChannelConfig:
    model: str = field(
        default="ideal", metadata=spec(doc="channel model name (netem.models.REGISTRY)")
    )
    delay_s: float = field(default=0.0, metadata=spec(ge=0, doc="constant one-way delay"))
    jitter_s: float = field(
        default=0.0,
        metadata=spec(
            ge=0,
            doc="extra delay on top of delay_s: U[0, jitter_s] or exponential with that mean; "
            "never reorders",
        ),
    )
    jitter_dist: Literal["uniform", "exponential"] = field(
        default="uniform", metadata=spec(doc="jitter distribution")
    )
    loss: float = field(
        default=0.0, metadata=spec(ge=0, le=1, doc="Bernoulli loss per packet, each direction")
    )
    loss_m2s: float | None = field(
        default=None, metadata=spec(ge=0, le=1, doc="override for master->slave")
    )
    loss_s2m: float | None = field(
        default=None, metadata=spec(ge=0, le=1, doc="override for slave->master")
    )
    radio: RadioParams = field(default_factory=RadioParams)
    mac: MacParams = field(default_factory=MacParams)
    burst: BurstParams = field(default_factory=BurstParams)
    trace: TraceParams = field(default_factory=TraceParams)
    fading: FadingParams = field(default_factory=FadingParams)
    stations: tuple[StationGroup, ...] = field(
        default=(), metadata=spec(doc="background station groups on the dcf medium (docs/channel.md)")
    )
    schedule: Schedule = field(
        default_factory=Schedule,
        metadata=spec(doc="setting name -> piecewise-linear points in time (docs/channel.md)"),
    )

    def check(self, path: str) -> None:
        # MODEL_SETTINGS names every model (a test holds it to netem.models.REGISTRY): checking
        # against it keeps the configuration free of the models that are built from it.
        if self.model not in MODEL_SETTINGS:
            raise ConfigError(
                f"{path}.model", self.model, f"unknown channel model (known: {', '.join(MODEL_SETTINGS)})"
            )
        check_model_settings(self.schedule, self.model, f"{path}.schedule" if path else "schedule")
        check_reads(self, path)
        here = f"{path}." if path else ""
        if sum(g.count for g in self.stations) > MAX_BACKGROUND:
            raise ConfigError(f"{here}stations", sum(g.count for g in self.stations),
                              f"background stations in all (at most {MAX_BACKGROUND})")
        if self.model == "trace" and not self.trace.path:
            raise ConfigError(f"{here}trace.path", "",
                              "model trace needs the recorded link (a survey directory, a fates .npz, an NS2 "
                              ".tr trace or a .csv)")


# Not user settings, so never "unread": the model name, the schedules (checked on their own) and
# the MAC's packet size (derived from traffic.payload_B by the scenario).
_NOT_SETTINGS = ("model", "schedule", "mac.packet_B")


def settings(cfg: ChannelConfig) -> list[tuple[str, object]]:
    """Every static setting of ``cfg`` as (key path below ``channel``, value), blocks flattened."""
    out: list[tuple[str, object]] = []
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            out += [(f"{f.name}.{g.name}", getattr(v, g.name)) for g in dataclasses.fields(v)]
        else:
            out.append((f.name, v))
    return [(k, v) for k, v in out if k not in _NOT_SETTINGS]


def check_reads(cfg: ChannelConfig, path: str, radio: bool = False) -> None:
    """Refuse a setting ``cfg.model`` does not read that differs from its default: a setting that
    is silently ignored is a wrong experiment that looks right.

    The ``radio`` block is left out unless ``radio`` is true: a scenario file records where it is
    (Table VI's n, Pt, d) whatever the model, so ``S3 --set channel.model=bernoulli`` keeps S3's
    geometry on record; testbed/scenario.py checks the radio settings given on the command line.
    """
    default = dict(settings(ChannelConfig()))
    for name, value in settings(cfg):
        if (name.startswith("radio.") and not radio) or value == default[name] or model_reads(cfg.model, name):
            continue
        key = f"{path}.{name}" if path else name
        raise ConfigError(key, to_plain(value), f"model {cfg.model} does not read this setting (it reads: "
                          f"{reads_list(cfg.model)}); leave it at {default[name]!r} or pick a model that reads it")
