"""Gains of the bilateral scheme (Eqs. 15-16), tuned at 0 delay and 0 % loss; see docs/tuning.md."""

from __future__ import annotations

from dataclasses import dataclass, field

from common.schema import spec


@dataclass(frozen=True)
class ControlParams:
    K_V_per_m: float = field(default=1600.0, metadata=spec(ge=0, doc="slave gain, Eq. 15 (valve V per m of error)"))
    u_max_V: float = field(default=10.0, metadata=spec(gt=0, doc="servovalve rated input (saturation)"))
    H: float = field(default=1e-3, metadata=spec(gt=0, doc="force scale, Eq. 16 (master N per slave N)"))
    G_N_per_m: float = field(default=1.5, metadata=spec(ge=0, doc="position-error gain, Eq. 16 (N per slave-frame m)"))
    f_max_N: float = field(default=3.3, metadata=spec(gt=0, doc="clamp on |F_m|: the Omni's peak force"))
    slave_watchdog_s: float = field(default=0.1, metadata=spec(gt=0, doc="no master command this long: valve to null"))
    master_watchdog_s: float = field(default=0.1, metadata=spec(gt=0, doc="no slave data this long: zero F_m"))
