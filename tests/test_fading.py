"""Correlated shadowing and small-scale fading (netem/fading.py) against the analytic statistics.

Rayleigh fading: level-crossing rate N_R = sqrt(2 pi) f_D rho exp(-rho^2) and average fade duration
T = (exp(rho^2) - 1) / (rho f_D sqrt(2 pi)) at thresholds rho = R / R_rms, within 5 %. Gudmundson
shadowing: the autocorrelation at 0.5, 1 and 2 decorrelation distances within three of its
standard errors (Bartlett's formula for an AR(1) process) of exp(-dx / d_c). Then the models:
the same seed gives the same fates whatever the batching, ``phy``'s loss under Rayleigh fading is
the exponential law's, and ``dcf``'s losses come in bursts.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from common.errors import ConfigError
from common.schema import build
from netem.config import ChannelConfig, FadingParams, RadioParams
from netem.fading import GRID_PER_DC, LinkProcess
from netem.link import Direction, Frame
from netem.models import REGISTRY
from netem.propagation import C_M_PER_S, mean_rx_dbm
from netem.schedule import Schedule

FREQ = 2.4e9
LAMBDA = C_M_PER_S / FREQ


def process(seed: int = 1, **fading) -> LinkProcess:
    return LinkProcess(RadioParams(freq_Hz=FREQ), FadingParams(**fading), Schedule(), np.random.default_rng(seed))


def lcr_afd(r: np.ndarray, rho: float, span_s: float) -> tuple[float, float]:
    """Downward crossings of rho per second, and the mean time below it per crossing."""
    below = r < rho
    crossings = np.count_nonzero(below[1:] & ~below[:-1])
    return crossings / span_s, below.mean() * span_s / crossings


def analytic(rho: float, fd: float) -> tuple[float, float]:
    return (math.sqrt(2 * math.pi) * fd * rho * math.exp(-rho ** 2),
            (math.exp(rho ** 2) - 1) / (rho * fd * math.sqrt(2 * math.pi)))


def rayleigh_check(seed: int, cycles: float, per_cycle: int, rhos: tuple[float, ...]) -> None:
    speed = 10.0
    fd = speed / LAMBDA  # 80 Hz
    lp = process(seed, small_scale="rayleigh", speed_mps=speed)
    span = cycles / fd
    t = np.arange(0.0, span, 1.0 / (fd * per_cycle))
    _sh, gi, gq = lp.samples(t)
    p = gi * gi + gq * gq
    assert p.mean() == pytest.approx(1.0, abs=0.02)  # E|h|^2 = 1: Eq. 4's mean power is kept
    r = np.sqrt(p / p.mean())
    for rho in rhos:
        n, afd = lcr_afd(r, rho, span)
        n_a, afd_a = analytic(rho, fd)
        assert n == pytest.approx(n_a, rel=0.05), rho
        assert afd == pytest.approx(afd_a, rel=0.05), rho


def test_rayleigh_level_crossings_and_fade_durations():
    rayleigh_check(seed=3, cycles=3000, per_cycle=100, rhos=(0.3, 0.5, 1.0, 1.5))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_rayleigh_level_crossings_long_run(seed):
    rayleigh_check(seed, cycles=8000, per_cycle=200, rhos=(0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0))


def bartlett_sd(rho: float, k: int, n: int) -> float:
    """Standard error of the lag-k sample autocorrelation of an AR(1) with coefficient rho."""
    r2 = rho ** 2
    return math.sqrt(((1 + r2) * (1 - rho ** (2 * k)) / (1 - r2) - 2 * k * rho ** (2 * k)) / n)


def test_gudmundson_autocorrelation_is_exponential():
    dc = 20.0
    speed = 1.0
    lp = process(5, shadowing="gudmundson", decorrelation_m=dc, speed_mps=speed)
    step_s = dc / GRID_PER_DC / speed
    n = 400_000  # 12 500 decorrelation distances
    sh, _gi, _gq = lp.samples(np.arange(n) * step_s)
    x = sh / 4.0  # sigma_dB 4 (RadioParams' default)
    assert x.std() == pytest.approx(1.0, abs=0.03)
    x = x - x.mean()
    rho1 = math.exp(-1 / GRID_PER_DC)
    for frac in (0.5, 1.0, 2.0):
        k = round(frac * GRID_PER_DC)
        r = float(np.dot(x[:-k], x[k:]) / np.dot(x, x))
        assert abs(r - math.exp(-frac)) < 3 * bartlett_sd(rho1, k, n), (frac, r)


def test_shadowing_follows_the_distance_schedule():
    """With speed 0 the distance travelled is the d(t) schedule's path length: standing still
    (the schedule's hold) freezes the shadowing, walking moves it."""
    sched = Schedule.from_config({"radio.d_m": [[0, 10], [10, 30]]}, "schedule")
    lp = LinkProcess(RadioParams(), FadingParams(shadowing="gudmundson", decorrelation_m=5.0), sched,
                     np.random.default_rng(2))
    assert lp.travelled.at(np.array([0.0, 5.0, 10.0, 20.0])).tolist() == [0.0, 10.0, 20.0, 20.0]
    sh = lp.samples(np.array([10.0, 15.0, 20.0]))[0]
    assert sh[0] == sh[1] == sh[2]
    assert lp.samples(np.array([0.0]))[0][0] != sh[0]


def test_same_seed_same_process_whatever_the_order():
    a = process(7, shadowing="gudmundson", small_scale="rician", rician_K=3.0, speed_mps=1.5)
    b = process(7, shadowing="gudmundson", small_scale="rician", rician_K=3.0, speed_mps=1.5)
    t = np.linspace(0, 300, 5001)
    whole = a.offsets_db(t)
    parts = np.concatenate([b.offsets_db(t[i:i + 700]) for i in range(4900, -1, -700)][::-1])
    np.testing.assert_array_equal(whole, parts)
    assert not np.array_equal(whole, process(8, shadowing="gudmundson", speed_mps=1.5).offsets_db(t))


def radio_at(loss_margin_dB: float, sigma: float = 0.0) -> RadioParams:
    base = RadioParams(d_m=30.0, sigma_dB=sigma)
    mean = mean_rx_dbm(base.pt_mW, base.gt_dBi, base.gr_dBi, base.freq_Hz, base.L, base.d0_m, base.n, 30.0)
    return replace(base, pmin_dBm=mean - loss_margin_dB, cs_dBm=mean - loss_margin_dB)


def run_model(kind: str, cfg: ChannelConfig, n: int, period: float, seed: int = 4) -> tuple[np.ndarray, object]:
    m = REGISTRY[kind](cfg, {d: np.random.default_rng(seed * 10 + int(d)) for d in Direction}, 1 / period)
    got = np.zeros(n, dtype=bool)
    for i in range(n):
        m.offer(Frame(Direction.M2S, i, i * period, 50), i * period)
        for dv in m.advance(i * period + period / 2):
            got[dv.frame.seq] = True
    for dv in m.advance(n * period + 1.0):
        got[dv.frame.seq] = True
    return got, m


def test_phy_rayleigh_loss_is_the_exponential_law():
    """sigma 0: a frame is lost when |h|^2 < 10^(-margin/10), P = 1 - exp(-10^(-margin/10))."""
    margin = 3.0
    cfg = ChannelConfig(model="phy", radio=radio_at(margin), fading=FadingParams(small_scale="rayleigh",
                                                                                   speed_mps=25.0))
    got, _m = run_model("phy", cfg, 80_000, 1e-3)  # 80 s at 1 kHz, 2 km travelled: 16 000 Doppler cycles
    assert 1 - got.mean() == pytest.approx(1 - math.exp(-10 ** (-margin / 10)), abs=0.01)


@pytest.mark.parametrize("kind", ["phy", "retry", "dcf"])
def test_losses_come_in_bursts_at_walking_speed(kind):
    """At 1 m/s (f_D ~ 8 Hz, fades of tens of ms) a lost packet is followed by another far more
    often than the loss rate; with NS2's iid draw it is not."""
    def burst(fading: FadingParams, sigma: float) -> tuple[float, float]:
        cfg = ChannelConfig(model=kind, radio=radio_at(2.0, sigma), fading=fading)
        got, _m = run_model(kind, cfg, 20_000, 1e-3)
        lost = ~got
        return lost.mean(), (lost[1:] & lost[:-1]).sum() / max(lost[:-1].sum(), 1)

    p, p_after = burst(FadingParams(small_scale="rayleigh", speed_mps=1.0), 0.0)
    assert 0.02 < p < 0.6 and p_after > 0.8
    p, p_after = burst(FadingParams(), 4.0)
    assert p_after < p + 0.1


@pytest.mark.parametrize("kind", ["phy", "retry", "dcf"])
def test_same_seed_same_fates_with_fading(kind):
    cfg = ChannelConfig(model=kind, radio=radio_at(2.0, 2.0),
                        fading=FadingParams(shadowing="gudmundson", decorrelation_m=5.0, small_scale="rician",
                                            rician_K=2.0, speed_mps=2.0))
    a, _ = run_model(kind, cfg, 3000, 1e-3)
    b, _ = run_model(kind, cfg, 3000, 1e-3)
    np.testing.assert_array_equal(a, b)


def test_unread_fading_settings_are_refused():
    with pytest.raises(ConfigError, match="rician_K"):
        build(ChannelConfig, {"model": "phy", "fading": {"rician_K": 3}}, "channel")
    with pytest.raises(ConfigError, match="speed_mps"):
        build(ChannelConfig, {"model": "phy", "fading": {"speed_mps": 1}}, "channel")
    with pytest.raises(ConfigError, match="fading"):
        build(ChannelConfig, {"model": "bernoulli", "fading": {"small_scale": "rayleigh"}}, "channel")
    cfg = build(ChannelConfig, {"model": "dcf", "fading": {"small_scale": "rician", "rician_K": 3,
                                                           "speed_mps": 1}}, "channel")
    assert cfg.fading.active
