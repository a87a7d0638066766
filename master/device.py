"""The haptic device and the hand that holds it (Eq. 2), in the device frame (m, N).

Eq. 2, ``m x'' + c x' + k_h x = F_h + F_m + F_b``, is read with the hand's rest position moving with
the operator's intention: the hand is a spring-damper (k_h, c) anchored at the intended device
position, so ``F_h = k_h x_int + c v_int`` and

    m x'' = k_h (x_int - x) + c (v_int - v) - F_m + F_b(v)

The rendered force ``-F_m`` resists extension: F_m > 0 when the slave presses on the spring.
``F_b`` is the Omni's backdrive friction (< 0.26 N, paper Sec. II-B), Coulomb smoothed by tanh.
The step itself is compiled with the master's core (master/core.py ``hand_step``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from common.errors import ConfigError
from common.schema import spec


@dataclass(frozen=True)
class DeviceParams:
    m_kg: float = field(default=0.3, metadata=spec(gt=0, doc="inertia of arm + device (Eq. 2 m)"))
    c_Ns_per_m: float = field(default=6.0, metadata=spec(ge=0, doc="damping of arm + device (Eq. 2 c)"))
    kh_N_per_m: float = field(default=300.0, metadata=spec(ge=0, doc="arm stiffness (Eq. 2 k_h)"))
    fb_N: float = field(default=0.26, metadata=spec(ge=0, doc="backdrive friction magnitude (Eq. 2 F_b)"))
    fb_v_m_per_s: float = field(default=1e-3, metadata=spec(gt=0, doc="velocity scale of the tanh smoothing"))


@dataclass(frozen=True)
class MasterParams:
    hand: str = field(default="rigid", metadata=spec(doc="rigid: device = intention; impedance: Eq. 2 operator model"))
    scale: float = field(default=2.0, metadata=spec(gt=0, doc="slave metres per device metre"))
    offset_m: float = field(default=0.30, metadata=spec(doc="slave-frame position of the device origin"))
    device: DeviceParams = field(default_factory=DeviceParams)

    def check(self, path: str) -> None:
        if self.hand not in ("rigid", "impedance"):
            raise ConfigError(f"{path}.hand", self.hand, "expected rigid or impedance")

    def to_slave(self, x_dev_m: float) -> float:
        return self.offset_m + self.scale * x_dev_m

    def to_device(self, x_slave_m: float) -> float:
        return (x_slave_m - self.offset_m) / self.scale
