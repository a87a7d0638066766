"""Settings of the slave: the hydraulic actuator (Table II), its friction (Eq. 13), the spring.

The model is const (Drake's rule): these numbers never change during a run; the plant's state
lives in a separate float64 array. ``to_array`` packs them, in SI, for the numba kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np

from common.errors import ConfigError
from common.schema import spec

FrictionModel = Literal["karnopp_hold", "paper_clamp", "viscous_only"]
MODELS: tuple[str, ...] = get_args(FrictionModel)


@dataclass(frozen=True)
class FrictionParams:
    """Eq. (13), read as a Karnopp model (see docs/plant.md for why not literally)."""

    # karnopp_hold: the stick band also cancels D*v and the residual velocity (stick_tau_s), so a
    # stuck piston stays put; paper_clamp: the band's force is the paper's clamp(F_u) alone;
    # viscous_only: no dry friction, D only (docs/plant.md, "Friction").
    model: FrictionModel = field(
        default="karnopp_hold", metadata=spec(doc="karnopp_hold | paper_clamp | viscous_only")
    )
    v_th_m_per_s: float = field(default=0.005, metadata=spec(gt=0, doc="stick band half-width"))
    static_pos_N: float = field(default=985.42, metadata=spec(ge=0, doc="breakaway, v >= 0"))
    static_neg_N: float = field(
        default=726.97, metadata=spec(ge=0, doc="breakaway, v < 0 (magnitude)")
    )
    # Stribeck / viscous branches of Eq. 13, as written in the paper (N and N*s/m).
    pos_fast: tuple[float, float] = (513.2, 1219.1)      # v > v_pos_knee: a + b*v
    pos_slow: tuple[float, float] = (1015.4, -5996.6)    # v_th <= v <= v_pos_knee
    neg_slow: tuple[float, float] = (-739.7, -2545.4)    # -v_neg_knee <= v <= -v_th
    neg_fast: tuple[float, float] = (-426.9, 1339.4)     # v < -v_neg_knee
    v_pos_knee_m_per_s: float = field(default=0.0696, metadata=spec(gt=0))
    v_neg_knee_m_per_s: float = field(default=0.0805, metadata=spec(gt=0))
    # Not in the paper (karnopp_hold only): inside the stick band the friction also cancels the
    # residual velocity with this time constant, so a stuck piston does not creep.
    stick_tau_s: float = field(
        default=1e-3, metadata=spec(gt=0, doc="stick band: residual velocity decays with this tau")
    )

    def check(self, path: str) -> None:
        # The schema checks a YAML value against the Literal; this also covers a direct call.
        if self.model not in MODELS:
            raise ConfigError(f"{path}.model", self.model, f"expected one of {', '.join(MODELS)}")


@dataclass(frozen=True)
class PlantParams:
    """Table II of the paper, plus the numerics and the environment spring (Eq. 12)."""

    ps_Pa: float = field(default=17.2e6, metadata=spec(gt=0, doc="supply pressure"))
    pr_Pa: float = field(default=0.0, metadata=spec(ge=0, doc="tank pressure"))
    ms_kg: float = field(default=12.3, metadata=spec(gt=0, doc="piston + rod mass"))
    d_Ns_per_m: float = field(default=50.0, metadata=spec(ge=0, doc="viscous damping D"))
    stroke_m: float = field(default=0.609, metadata=spec(gt=0, doc="actuator stroke L"))
    area_m2: float = field(default=6.33e-4, metadata=spec(gt=0, doc="piston annulus area A"))
    v1_line_m3: float = field(default=8.87e-5, metadata=spec(gt=0, doc="line volume, chamber 1"))
    v2_line_m3: float = field(default=8.87e-5, metadata=spec(gt=0, doc="line volume, chamber 2"))
    w_m2_per_m: float = field(default=0.0207, metadata=spec(gt=0, doc="orifice area gradient w"))
    kv_m_per_V: float = field(default=4.06e-5, metadata=spec(gt=0, doc="spool position gain"))
    omega_v_Hz: float = field(
        default=175.0, metadata=spec(gt=0, doc="valve natural frequency (Hz; x 2*pi inside)")
    )
    zeta_v: float = field(default=0.5, metadata=spec(gt=0, doc="valve damping ratio"))
    beta_Pa: float = field(default=689e6, metadata=spec(gt=0, doc="bulk modulus"))
    cd: float = field(default=0.6, metadata=spec(gt=0, le=1, doc="discharge coefficient"))
    rho_kg_per_m3: float = field(default=847.16, metadata=spec(gt=0, doc="fluid density"))
    # Environment (Eq. 12): a spring that starts acting when x_s passes contact_m.
    ks_N_per_m: float = field(default=45e3, metadata=spec(ge=0, doc="environment stiffness"))
    contact_m: float = field(default=0.35, metadata=spec(ge=0, doc="spring contact position"))
    # Numerics (not in the paper; see docs/plant.md).
    p_cr_Pa: float = field(default=1e4, metadata=spec(gt=0, doc="orifice regularisation pressure"))
    # >= 0.1 us: a 20 s trial is then 2e8 RK4 steps (~40 s); 1e-9, a typo for 1e-4, would run for hours
    substep_s: float = field(default=1e-4, metadata=spec(ge=1e-7, le=1e-3, doc="RK4 step"))
    x0_m: float = field(default=0.30, metadata=spec(ge=0, doc="initial piston position"))
    friction: FrictionParams = field(default_factory=FrictionParams)

    def check(self, path: str) -> None:
        if not 0 <= self.x0_m <= self.stroke_m:
            raise ConfigError(
                f"{path}.x0_m", self.x0_m, f"must lie in [0, stroke_m={self.stroke_m}]"
            )
        if self.pr_Pa >= self.ps_Pa:
            raise ConfigError(f"{path}.pr_Pa", self.pr_Pa, "must be below ps_Pa")
        if self.friction.model == "karnopp_hold" and self.friction.stick_tau_s < self.substep_s:
            # RK4 on the stick relaxation -v/tau needs h/tau well inside its stability limit.
            raise ConfigError(
                f"{path}.friction.stick_tau_s", self.friction.stick_tau_s,
                f"must be >= substep_s={self.substep_s:g}",
            )
        self.friction.check(f"{path}.friction")

    def to_array(self) -> np.ndarray:
        """Pack for the kernel, in SI, in the order of ``slave.plant.P_*`` indices."""
        f = self.friction
        return np.array(
            [
                self.ps_Pa, self.pr_Pa, self.ms_kg, self.d_Ns_per_m, self.stroke_m, self.area_m2,
                self.v1_line_m3, self.v2_line_m3, self.w_m2_per_m, self.kv_m_per_V,
                2.0 * math.pi * self.omega_v_Hz, self.zeta_v, self.beta_Pa, self.cd,
                self.rho_kg_per_m3, self.ks_N_per_m, self.contact_m, self.p_cr_Pa,
                0.0 if f.model == "viscous_only" else 1.0, f.v_th_m_per_s, f.static_pos_N,
                f.static_neg_N, *f.pos_fast, *f.pos_slow, *f.neg_slow, *f.neg_fast,
                f.v_pos_knee_m_per_s, f.v_neg_knee_m_per_s, f.stick_tau_s,
                1.0 if f.model == "karnopp_hold" else 0.0,
            ],
            dtype=np.float64,
        )
