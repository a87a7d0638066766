"""Advice from the charts: the power a distance needs, the distance a power allows (Sec. IV-D).

At a distance d the loss falls as Pt rises, so the acceptable region needs Pt >= Pt_M(d) (loss
exactly F_M at Pt_M) and the marginal region Pt >= Pt_U(d); below Pt_U(d) it is unacceptable.
At a power Pt the loss grows with d, so acceptable up to d_M(Pt), marginal up to d_U(Pt). Given
both, the region of that point and its loss. Closed-form inverses of Eq. 5 (analysis.charts).
"""

from __future__ import annotations

import math
from typing import Any

from analysis.charts import LossModel, distance_for, loss_at, power_for, region_of
from common.errors import ConfigError, TeleopError
from netem.config import RadioParams


def advise(radio: RadioParams, n: float, fm: float, fu: float, model: LossModel,
           d_m: float | None = None, pt_mW: float | None = None) -> dict[str, Any]:
    if d_m is None and pt_mW is None:
        raise TeleopError("give a distance (--distance M), a power (--pt-mw P), or both")
    if n <= 0:
        raise ConfigError("--n", n, "the path loss exponent must be positive")
    for name, v in (("--distance", d_m), ("--pt-mw", pt_mW)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ConfigError(name, v, "must be a positive number")
    try:
        return _advise(radio, n, fm, fu, model, d_m, pt_mW)
    except OverflowError:  # the power a distance needs, or the distance a power reaches, past a float
        given = [(k, v) for k, v in (("--distance", d_m), ("--pt-mw", pt_mW)) if v is not None]
        raise ConfigError("/".join(k for k, _ in given), "/".join(f"{v:g}" for _, v in given),
                          f"out of range: at n = {n:g} the answer is beyond a float's range") from None


def _advise(radio: RadioParams, n: float, fm: float, fu: float, model: LossModel,
            d_m: float | None, pt_mW: float | None) -> dict[str, Any]:
    out: dict[str, Any] = {"model": model.name, "model_label": model.label, "n": n, "F_M": fm, "F_U": fu}
    if d_m is not None:
        p_m = power_for(radio, n, d_m, fm, model)
        p_u = power_for(radio, n, d_m, fu, model)
        out["d_m"] = d_m
        out["min_pt_mW"] = {"acceptable": p_m, "marginal": p_u}
        out["min_pt_dBm"] = {"acceptable": 10 * math.log10(p_m), "marginal": 10 * math.log10(p_u)}
    if pt_mW is not None:
        out["pt_mW"] = pt_mW
        out["max_d_m"] = {"acceptable": _nan_none(distance_for(radio, n, pt_mW, fm, model)),
                          "marginal": _nan_none(distance_for(radio, n, pt_mW, fu, model))}
    if d_m is not None and pt_mW is not None:
        loss = loss_at(radio, n, pt_mW, d_m, model)
        out["loss"] = loss
        out["region"] = region_of(loss, fm, fu)
    return out


# Beyond these the charts' geometry still computes, but no deployment looks like it: an 802.11
# router's legal EIRP is at most ~1-4 W, and a teleoperation link spans metres to a few km.
SANE_PT_MW = 4000.0
SANE_D_M = 10_000.0


def sanity_warnings(d_m: float | None, pt_mW: float | None) -> list[str]:
    out = []
    if pt_mW is not None and pt_mW > SANE_PT_MW:
        out.append(f"--pt-mw {pt_mW:g} mW is {10 * math.log10(pt_mW):.0f} dBm: far above what a Wi-Fi "
                   f"router may transmit (~{SANE_PT_MW:g} mW EIRP at most)")
    if d_m is not None and d_m > SANE_D_M:
        out.append(f"--distance {d_m:g} m is beyond any wireless teleoperation link (~{SANE_D_M / 1e3:g} km)")
    return out


def _nan_none(x: float) -> float | None:
    return None if math.isnan(x) else x


def describe(a: dict[str, Any]) -> list[str]:
    """Human lines for one `advise` result."""
    lines = [f"{a['model_label']}; n = {a['n']:g}; F_M = {a['F_M'] * 100:.4g} %, F_U = {a['F_U'] * 100:.4g} %"]
    if "min_pt_mW" in a:
        p = a["min_pt_mW"]
        lines.append(f"  at {a['d_m']:g} m: acceptable needs Pt >= {p['acceptable']:.4g} mW "
                     f"({a['min_pt_dBm']['acceptable']:.2f} dBm); marginal needs Pt >= {p['marginal']:.4g} mW; "
                     f"below {p['marginal']:.4g} mW unacceptable")
    if "max_d_m" in a:
        d = a["max_d_m"]

        def f(x: float | None) -> str:
            return "nowhere (loss at d0 already above)" if x is None else f"{x:.1f} m" if x < 1e7 else f"{x:.4g} m"

        lines.append(f"  at {a['pt_mW']:g} mW: acceptable up to {f(d['acceptable'])}, marginal up to "
                     f"{f(d['marginal'])}, unacceptable beyond")
    if "region" in a:
        lines.append(f"  at {a['d_m']:g} m with {a['pt_mW']:g} mW: loss {a['loss'] * 100:.2f} % -> {a['region']}")
    return lines
