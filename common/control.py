"""The bilateral control scheme and its gains, tuned at 0 delay and 0 % loss (docs/tuning.md,
docs/schemes.md): which scheme (``scheme``, common/schemes/), what a receiver does for a missing
packet (``loss_handling``), and each scheme's own block. A setting the chosen scheme does not read
must stay at its default: set elsewhere, it is refused (a setting silently ignored is a wrong
experiment that looks right)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

from common.errors import ConfigError
from common.schema import spec
from common.schemes import REGISTRY
from common.schemes.fourch import FourChParams
from common.schemes.pp import PpParams
from common.schemes.tdpa import TdpaParams
from common.schemes.wave import WaveParams


@dataclass(frozen=True)
class LossParams:
    extrapolate_cap_ticks: int = field(default=10, metadata=spec(ge=1, doc="extrapolate: ticks after which it holds"))
    kalman_tracking_index: float = field(default=2.0, metadata=spec(gt=0, doc="kalman: process / measurement noise "
                                                                       "ratio (lambda = sigma_a T^2 / sigma_v)"))


@dataclass(frozen=True)
class DeadbandParams:
    """The perceptual deadband (``send: deadband``; common/schemes/codec.py): Weber's fraction for
    forces, velocities and waves, and each kind's floor (positions move on the floor alone)."""

    k: float = field(default=0.1, metadata=spec(ge=0, lt=1, doc="Weber fraction"))
    position_m: float = field(default=3e-4, metadata=spec(ge=0, doc="a position's deadband (slave frame)"))
    velocity_m_per_s: float = field(default=5e-3, metadata=spec(ge=0, doc="a velocity's floor"))
    force_N: float = field(default=5.0, metadata=spec(ge=0, doc="a force's floor (slave frame)"))
    wave_sqrtW: float = field(default=0.05, metadata=spec(ge=0, doc="a wave's floor"))
    max_silence_s: float = field(default=0.05, metadata=spec(gt=0, doc="a state at least this often (a heartbeat "
                                                              "within the peer's watchdog)"))


_LOSS_READS = {"extrapolate": ("extrapolate_cap_ticks",), "kalman": ("kalman_tracking_index",)}


@dataclass(frozen=True)
class ControlParams:
    scheme: Literal["pf", "pp", "wave", "tdpa", "4ch"] = field(
        default="pf", metadata=spec(doc="the bilateral scheme (docs/schemes.md)"))
    loss_handling: Literal["hold", "zero", "extrapolate", "kalman", "passive"] = field(
        default="hold", metadata=spec(doc="what a receiver uses for a missing packet"))
    K_V_per_m: float = field(default=1600.0, metadata=spec(ge=0, doc="slave gain, Eq. 15 (valve V per m of error)"))
    u_max_V: float = field(default=10.0, metadata=spec(gt=0, doc="servovalve rated input (saturation)"))
    H: float = field(default=1e-3, metadata=spec(gt=0, doc="force scale, Eq. 16 (master N per slave N)"))
    G_N_per_m: float = field(default=1.5, metadata=spec(ge=0, doc="position-error gain, Eq. 16 (N per slave-frame m)"))
    f_max_N: float = field(default=3.3, metadata=spec(gt=0, doc="clamp on |F_m|: the Omni's peak force"))
    slave_watchdog_s: float = field(default=0.1, metadata=spec(gt=0, doc="no master command this long: valve to null"))
    master_watchdog_s: float = field(default=0.1, metadata=spec(gt=0, doc="no slave data this long: zero F_m"))
    send: Literal["every_tick", "deadband"] = field(
        default="every_tick", metadata=spec(doc="what a sender puts on the air (common/schemes/codec.py)"))
    loss: LossParams = field(default_factory=LossParams)
    deadband: DeadbandParams = field(default_factory=DeadbandParams)
    pp: PpParams = field(default_factory=PpParams)
    wave: WaveParams = field(default_factory=WaveParams)
    tdpa: TdpaParams = field(default_factory=TdpaParams)
    fourch: FourChParams = field(default_factory=FourChParams)

    def reads(self) -> set[str]:
        """The settings (top-level names; a block covers the block) the scheme's laws read."""
        reads = set(REGISTRY[self.scheme].reads)
        if self.scheme == "tdpa":  # it reads the gains of the scheme under it only
            reads -= {"pp"} if self.tdpa.over == "pf" else {"G_N_per_m"}
        return reads

    def check(self, path: str) -> None:
        s = REGISTRY[self.scheme]
        key = f"{path}.loss_handling" if path else "loss_handling"
        if self.loss_handling not in s.loss_handlings:
            raise ConfigError(key, self.loss_handling, f"scheme {self.scheme} does not take this loss handling "
                              f"(it takes: {', '.join(s.loss_handlings)})")
        reads = self.reads()
        default = ControlParams()
        for f in dataclasses.fields(self):
            if f.name in ("scheme", "loss_handling", "loss", "send") or f.name in reads:
                continue
            v, d = getattr(self, f.name), getattr(default, f.name)
            if f.name == "deadband":
                if v != d and self.send != "deadband":
                    key = f"{path}.deadband" if path else "deadband"
                    raise ConfigError(key, v, f"send {self.send} does not read this setting; set {path}.send=deadband "
                                      "or leave it at its defaults")
                continue
            if v != d:
                self._unread(path, f.name, v, d)
        for name in ("extrapolate_cap_ticks", "kalman_tracking_index"):
            v, d = getattr(self.loss, name), getattr(default.loss, name)
            if v != d and name not in _LOSS_READS.get(self.loss_handling, ()):
                raise ConfigError(f"{path}.loss.{name}" if path else f"loss.{name}", v,
                                  f"loss handling {self.loss_handling} does not read this setting; leave it at {d!r}")

    def _unread(self, path: str, name: str, value: object, default: object) -> None:
        if dataclasses.is_dataclass(value):
            for g in dataclasses.fields(value):  # name the leaf that was set
                if getattr(value, g.name) != getattr(default, g.name):
                    name, value, default = f"{name}.{g.name}", getattr(value, g.name), getattr(default, g.name)
                    break
        key = f"{path}.{name}" if path else name
        raise ConfigError(key, value, f"scheme {self.scheme} does not read this setting; leave it at {default!r} "
                          f"or pick a scheme that reads it")
