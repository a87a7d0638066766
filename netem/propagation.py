"""NS2 2.35's shadowing model (mobile/shadowing.cc) and the paper's Eqs. 3-5. Pure functions.

Linear vs dB, because NS2 and the paper mix them: powers in the config are mW (``pt_mW``) or dBm
(``*_dBm``); antenna gains are dBi in the config and converted to the *linear* factors NS2 uses
(2 dBi -> 1.585); the system loss ``L`` is linear (>= 1), as in NS2's ``L_``; ``n`` and
``sigma_dB`` are as in Eq. 4.
"""

from __future__ import annotations

import math

import numpy as np

C_M_PER_S = 3e8  # NS2 uses exactly 3e8 (propagation.cc), so do we


def dbm_to_w(p_dbm: float) -> float:
    return 10.0 ** ((p_dbm - 30.0) / 10.0)


def w_to_dbm(p_w: float) -> float:
    return 10.0 * math.log10(p_w) + 30.0


def db_to_linear(x_db: float) -> float:
    return 10.0 ** (x_db / 10.0)


def friis_w(pt_w: float, gt_lin: float, gr_lin: float, freq_Hz: float, d_m: float, L: float) -> float:
    """Eq. 3: free-space received power at distance ``d_m`` (W)."""
    lam = C_M_PER_S / freq_Hz
    return pt_w * gt_lin * gr_lin * lam * lam / ((4.0 * math.pi * d_m) ** 2 * L)


def mean_rx_dbm(
    pt_mW: float, gt_dBi: float, gr_dBi: float, freq_Hz: float, L: float, d0_m: float, n: float, d_m: float
) -> float:
    """Eq. 4 without X_sigma: mean received power (dBm) at ``d_m``, exactly as NS2 computes it.

    NS2 applies the log-distance term only for d > d0 (closer receivers get Pr(d0)).
    """
    pr0_w = friis_w(pt_mW * 1e-3, db_to_linear(gt_dBi), db_to_linear(gr_dBi), freq_Hz, d0_m, L)
    avg_db = -10.0 * n * math.log10(d_m / d0_m) if d_m > d0_m else 0.0
    return w_to_dbm(pr0_w) + avg_db


def drop_probability(mean_dbm: float | np.ndarray, pmin_dBm: float, sigma_dB: float) -> float | np.ndarray:
    """Eq. 5: P[Pr <= Pmin] for a log-normal Pr with the given mean (dBm) and sigma (dB)."""
    if sigma_dB == 0:
        return np.where(np.asarray(mean_dbm) <= pmin_dBm, 1.0, 0.0) if isinstance(mean_dbm, np.ndarray) else float(mean_dbm <= pmin_dBm)
    z = (pmin_dBm - np.asarray(mean_dbm, dtype=float)) / (sigma_dB * math.sqrt(2.0))
    p = 0.5 * (1.0 + _erf(z))
    return float(p) if np.ndim(p) == 0 else p


def _erf(z: np.ndarray) -> np.ndarray:
    return np.vectorize(math.erf, otypes=[float])(z)
