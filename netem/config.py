"""Settings of the wireless channel between master and slave (the scenario's ``channel`` block).

``model`` picks a channel model by name from ``netem.models.REGISTRY``. The radio block records the
paper's propagation parameters (Eqs. 3-5, Table IV, Table VI's n, Pt, d) even for models that do not
use them, so a scenario always says where it is.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from common.schema import spec
from netem.mac_params import MacParams


@dataclass(frozen=True)
class RadioParams:
    """Propagation (Eqs. 3-5). Linear vs dB is in each name: mW and dBm are powers, dBi gains."""

    pt_mW: float = field(default=60.0, metadata=spec(gt=0, doc="transmit power (mW)"))
    gt_dBi: float = field(default=2.0, metadata=spec(doc="transmit antenna gain (dBi; NS2 takes it linear)"))
    gr_dBi: float = field(default=2.0, metadata=spec(doc="receive antenna gain (dBi)"))
    freq_Hz: float = field(default=2.4e9, metadata=spec(gt=0, doc="carrier frequency (paper: unstated)"))
    L: float = field(default=1.0, metadata=spec(ge=1, doc="system loss factor, linear (NS2 L_)"))
    d0_m: float = field(default=1.0, metadata=spec(gt=0, doc="reference distance"))
    n: float = field(default=2.3, metadata=spec(gt=0, doc="path loss exponent"))
    sigma_dB: float = field(default=4.0, metadata=spec(ge=0, doc="shadowing deviation"))
    pmin_dBm: float = field(default=-83.0, metadata=spec(doc="receive threshold Pmin (Table IV)"))
    cs_dBm: float = field(default=-83.0, metadata=spec(doc="carrier-sense threshold (Table IV)"))
    d_m: float = field(default=120.0, metadata=spec(gt=0, doc="master-slave distance"))


@dataclass(frozen=True)
class ChannelConfig:
    model: str = field(default="ideal", metadata=spec(doc="channel model name (netem.models.REGISTRY)"))
    delay_s: float = field(default=0.0, metadata=spec(ge=0, doc="constant one-way delay"))
    loss: float = field(default=0.0, metadata=spec(ge=0, le=1, doc="Bernoulli loss per packet, each direction"))
    loss_m2s: float | None = field(default=None, metadata=spec(ge=0, le=1, doc="override for master->slave"))
    loss_s2m: float | None = field(default=None, metadata=spec(ge=0, le=1, doc="override for slave->master"))
    radio: RadioParams = field(default_factory=RadioParams)
    mac: MacParams = field(default_factory=MacParams)

    def check(self, path: str) -> None:
        from common.errors import ConfigError
        from netem.models import REGISTRY

        if self.model not in REGISTRY:
            raise ConfigError(f"{path}.model", self.model, f"unknown channel model (known: {', '.join(REGISTRY)})")
