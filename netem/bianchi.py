"""Bianchi's saturation throughput of the 802.11 DCF (IEEE JSAC 18(3), 2000), basic access.

n saturated stations in one collision domain, every one always with a frame. Each transmits in a
slot with probability tau and collides with probability p, the fixed point of

    tau = 2 (1 - 2p) / ((1 - 2p)(W + 1) + p W (1 - (2p)^m)),    p = 1 - (1 - tau)^(n - 1),

with W the first window's size (the number of backoff values) and m the doublings to CWmax; then

    P_tr = 1 - (1 - tau)^n,  P_s = n tau (1 - tau)^(n - 1) / P_tr,
    S = P_s P_tr E[P] / ((1 - P_tr) slot + P_tr P_s T_s + P_tr (1 - P_s) T_c).

Bianchi's chain retries without limit and draws from W_i = 2^i W values. Which durations match
NS2 2.35's MAC (and so ``dcf``) is `ns2_durations`' docstring; tests/test_bianchi.py holds ``dcf`` to
this within 3 %.
"""

from __future__ import annotations

import math

from scipy.optimize import brentq


def tau_p(n: int, W: float, m: int) -> tuple[float, float]:
    """Bianchi's fixed point (tau, p) for n stations, first window W, m doublings."""
    if n == 1:
        return 2.0 / (W + 1.0), 0.0

    def tau_of(p: float) -> float:
        return 2 * (1 - 2 * p) / ((1 - 2 * p) * (W + 1) + p * W * (1 - (2 * p) ** m))

    p = brentq(lambda p: p - (1 - (1 - tau_of(p)) ** (n - 1)), 1e-12, 1 - 1e-12)
    return tau_of(p), p


def saturation_bps(n: int, W: float, m: int, payload_bits: float, slot_s: float, ts_s: float,
                   tc_s: float) -> float:
    """The aggregate saturation throughput (bit/s of payload) for n stations."""
    tau, _p = tau_p(n, W, m)
    p_tr = 1 - (1 - tau) ** n
    p_s = n * tau * (1 - tau) ** (n - 1) / p_tr
    return p_s * p_tr * payload_bits / ((1 - p_tr) * slot_s + p_tr * p_s * ts_s + p_tr * (1 - p_s) * tc_s)


def ns2_durations(t_data_s: float, t_ack_s: float, sifs_s: float, difs_s: float, eifs_s: float,
                  prop_s: float = 0.0) -> dict[str, tuple[float, float]]:
    """(T_s, T_c) of a success and of a collision, in the forms the literature uses.

    A success holds the medium for DATA + SIFS + ACK, then every station waits DIFS (the others'
    NAV, from the DATA's duration field, ends with the ACK). After a collision the stations that
    heard it set a NAV of EIFS at its end (NS2 sets EIFS = SIFS + DIFS + T_ACK at 1 Mbit/s) and
    then wait DIFS again before counting slots (NS2's navHandler resumes the backoff with DIFS);
    the colliding senders wait their ACK timeout and DIFS. Forms: ``difs`` (Bianchi's T_c = DATA
    + DIFS), ``eifs`` (DATA + EIFS, the usual correction), ``ns2`` (DATA + EIFS + DIFS: what NS2
    2.35's code does for the stations that heard it).
    """
    ts = t_data_s + sifs_s + t_ack_s + difs_s + 2 * prop_s
    return {
        "difs": (ts, t_data_s + difs_s + prop_s),
        "eifs": (ts, t_data_s + eifs_s + prop_s),
        "ns2": (ts, t_data_s + eifs_s + difs_s + prop_s),
    }


def doublings(cw_min: int, cw_max: int) -> int:
    """m: how many times cw = 2 cw + 1 doubles cw_min before it reaches cw_max."""
    return round(math.log2((cw_max + 1) / (cw_min + 1)))
