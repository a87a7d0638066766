"""Eqs. 3-5 (netem.propagation) against numbers worked out by hand in dB.

The code computes in watts with linear gains (as NS2 does); the hand numbers below go the other way
round, in dB, so a slip in either path shows:

    Pt = 90 mW                       -> 10 log10(90)            = 19.5424 dBm
    Gt = Gr = 2 dBi                  ->                          + 4.0000 dB
    Friis at d0 = 1 m, 2.4 GHz       -> 20 log10(4 pi d0 f / c)  = 40.0460 dB   (lambda = 0.125 m)
    Pr(d0)                           = 19.5424 + 4 - 40.0460    = -16.5036 dBm
    log-distance, n = 2.7, d = 95.2  -> 27 log10(95.2)           = 53.4232 dB
    mean Pr(95.2 m)                  = -69.9268 dBm
    Eq. 5, Pmin = -70, sigma = 4     -> Phi((-70 + 69.9268) / 4) = Phi(-0.01831) = 0.49270
    Eq. 5, Pmin = -83 (Table IV)     -> Phi(-3.2683)             = 0.000541

(The paper quotes 40 % at 95.2 m for these settings; with 2.4 GHz the mean sits 0.07 dB above
-70 dBm, i.e. 49 %. docs/channel.md discusses the gap; the function implements Eqs. 3-5 as written.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.errors import ConfigError
from common.schema import build
from netem.config import ChannelConfig, RadioParams
from netem.propagation import (
    db_to_linear,
    dbm_to_w,
    drop_probability,
    friis_w,
    mean_rx_dbm,
    w_to_dbm,
)

PAPER = dict(pt_mW=90.0, gt_dBi=2.0, gr_dBi=2.0, freq_Hz=2.4e9, L=1.0, d0_m=1.0, n=2.7)


def test_mean_power_matches_the_hand_computation():
    assert mean_rx_dbm(**PAPER, d_m=1.0) == pytest.approx(-16.5036, abs=2e-4)
    assert mean_rx_dbm(**PAPER, d_m=95.2) == pytest.approx(-69.9268, abs=2e-4)


def test_eq5_matches_the_hand_computation():
    mean = mean_rx_dbm(**PAPER, d_m=95.2)
    assert drop_probability(mean, -70.0, 4.0) == pytest.approx(0.49270, abs=1e-4)
    assert drop_probability(mean, -83.0, 4.0) == pytest.approx(0.000541, abs=2e-6)


def test_each_decade_of_distance_costs_10n_dB():
    a = mean_rx_dbm(**PAPER, d_m=10.0)
    b = mean_rx_dbm(**PAPER, d_m=100.0)
    assert a - b == pytest.approx(27.0, abs=1e-9)


def test_inside_d0_ns2_uses_the_friis_power_at_d0():
    # NS2 shadowing.cc: avg_db = -10 n log10(d/d0) only when d > d0
    p0 = mean_rx_dbm(**PAPER, d_m=1.0)
    assert mean_rx_dbm(**PAPER, d_m=0.3) == p0
    assert mean_rx_dbm(**{**PAPER, "d0_m": 2.0}, d_m=1.5) == mean_rx_dbm(**{**PAPER, "d0_m": 2.0}, d_m=2.0)


def test_gains_are_linear_inside_and_the_system_loss_divides():
    assert db_to_linear(2.0) == pytest.approx(1.5849, abs=1e-4)
    lam = 0.125
    expect = 0.09 * 1.5849 * 1.5849 * lam**2 / ((4 * math.pi) ** 2 * 2.0)
    assert friis_w(0.09, db_to_linear(2.0), db_to_linear(2.0), 2.4e9, 1.0, 2.0) == pytest.approx(expect, rel=1e-4)
    assert w_to_dbm(dbm_to_w(-83.0)) == pytest.approx(-83.0)
    assert dbm_to_w(30.0) == pytest.approx(1.0)


def test_eq5_is_one_half_at_the_threshold_and_monotone_in_distance():
    assert drop_probability(-70.0, -70.0, 4.0) == pytest.approx(0.5)
    d = np.array([20.0, 50.0, 80.0, 120.0, 200.0])
    means = np.array([mean_rx_dbm(**PAPER, d_m=x) for x in d])
    p = drop_probability(means, -70.0, 4.0)
    assert isinstance(p, np.ndarray) and p.shape == d.shape
    assert np.all(np.diff(p) > 0)
    # one sigma below the threshold -> Phi(-1)
    assert drop_probability(-66.0, -70.0, 4.0) == pytest.approx(0.158655, abs=1e-6)


def test_without_shadowing_eq5_is_a_step():
    assert drop_probability(-69.0, -70.0, 0.0) == 0.0
    assert drop_probability(-71.0, -70.0, 0.0) == 1.0
    out = drop_probability(np.array([-71.0, -69.0]), -70.0, 0.0)
    assert list(out) == [1.0, 0.0]


def test_pt_in_dbm_wins_and_fills_pt_mW():
    r = RadioParams(pt_dBm=10 * math.log10(90.0))
    assert r.pt_mW == pytest.approx(90.0)
    cfg = build(ChannelConfig, {"radio": {"pt_mW": 30.0, "pt_dBm": 20.0}})
    assert cfg.radio.pt_mW == pytest.approx(100.0)


def test_carrier_sense_above_receive_threshold_is_rejected():
    with pytest.raises(ConfigError, match=r"channel\.radio\.cs_dBm = -60\.0"):
        build(ChannelConfig, {"radio": {"cs_dBm": -60.0, "pmin_dBm": -70.0}}, "channel")
