"""NS2 2.35's shadowing model (mobile/shadowing.cc) and the paper's Eqs. 3-5. Pure functions.

Linear vs dB, because NS2 and the paper mix them: powers in the config are mW (``pt_mW``) or dBm
(``*_dBm``); antenna gains are dBi in the config and converted to the *linear* factors NS2 uses
(2 dBi -> 1.585); the system loss ``L`` is linear (>= 1), as in NS2's ``L_``; ``n`` and
``sigma_dB`` are as in Eq. 4.
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np
from numpy.typing import ArrayLike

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


def drop_probability(mean_dbm: ArrayLike, pmin_dBm: float, sigma_dB: float) -> float | np.ndarray:
    """Eq. 5: P[Pr <= Pmin] for a log-normal Pr with the given mean (dBm) and sigma (dB).

    A scalar in gives a float out; anything array-like (a list too) gives an array. With
    ``sigma_dB == 0`` there is no shadowing and Eq. 5 is a step: 1 where mean <= Pmin, else 0.
    """
    m = np.asarray(mean_dbm, dtype=float)
    if sigma_dB == 0:
        p = np.where(m <= pmin_dBm, 1.0, 0.0)
    else:
        p = 0.5 * (1.0 + _erf((pmin_dBm - m) / (sigma_dB * math.sqrt(2.0))))
    return float(p) if np.ndim(p) == 0 else p


def _erf(z: np.ndarray) -> np.ndarray:
    return np.vectorize(math.erf, otypes=[float])(z)


# --- Inverses of Eq. 5 (closed form: the mean power is affine in Pt_dBm and in log10 d) ---------

def margin_for_loss(p: float, sigma_dB: float) -> float:
    """mean - Pmin (dB) at which Eq. 5 gives the drop probability ``p``: -sigma * Phi^-1(p).

    ``p`` must lie strictly between 0 and 1 (0 and 1 need an infinite margin). With sigma = 0
    Eq. 5 is a step and every p in (0, 1) is reached exactly at mean = Pmin (margin 0).
    """
    if not 0.0 < p < 1.0:
        raise ValueError(f"loss {p!r} must be strictly between 0 and 1")
    if sigma_dB == 0:
        return 0.0
    return -sigma_dB * NormalDist().inv_cdf(p)


def mean_for_loss(p: float, pmin_dBm: float, sigma_dB: float) -> float:
    """The mean received power (dBm) at which Eq. 5's drop probability is ``p``."""
    return pmin_dBm + margin_for_loss(p, sigma_dB)


def distance_for_loss(
    p: float, pt_mW: float, gt_dBi: float, gr_dBi: float, freq_Hz: float, L: float, d0_m: float,
    n: float, pmin_dBm: float, sigma_dB: float,
) -> float:
    """The distance (m) at which Eq. 5's drop probability reaches ``p`` (loss grows with d).

    Solves Pr(d0) - 10 n log10(d/d0) = Pmin - sigma Phi^-1(p) for d. Inside d0 NS2 holds the
    mean at Pr(d0), so when the loss at d0 already exceeds ``p`` no distance gives a loss as low
    as ``p``: the answer is NaN.
    """
    target = mean_for_loss(p, pmin_dBm, sigma_dB)
    pr0 = mean_rx_dbm(pt_mW, gt_dBi, gr_dBi, freq_Hz, L, d0_m, n, d0_m)
    if pr0 < target:
        return math.nan
    return d0_m * 10.0 ** ((pr0 - target) / (10.0 * n))


def pt_for_loss(
    p: float, d_m: float, gt_dBi: float, gr_dBi: float, freq_Hz: float, L: float, d0_m: float,
    n: float, pmin_dBm: float, sigma_dB: float,
) -> float:
    """The transmit power (mW) at which Eq. 5's drop probability at ``d_m`` is exactly ``p``.

    The mean is Pt_dBm + (the mean for 1 mW), so Pt_dBm = target mean - mean(1 mW, d).
    """
    target = mean_for_loss(p, pmin_dBm, sigma_dB)
    per_mW = mean_rx_dbm(1.0, gt_dBi, gr_dBi, freq_Hz, L, d0_m, n, d_m)
    return 10.0 ** ((target - per_mW) / 10.0)
