"""The medium as a site has it (issue 30): background stations in ``dcf``, and the options-off pins.

Bianchi's saturation analysis (netem/bianchi.py) for 802.11b DSSS -- CWmin 31, CWmax 1023, 1500-byte
packets, 1, 2, 5.5 and 11 Mbit/s, 5 to 50 saturated stations -- is matched within 3 % by the
aggregate throughput of ``dcf``'s background stations, in the form with the collision duration
T_c = DATA + EIFS + DIFS (what NS2 2.35's code gives the stations that heard a collision: a NAV of
EIFS at its end, then DIFS before their backoff resumes) and W = CWmin = 31 (NS2 draws Random % cw:
31 values). The stations retry without limit in Bianchi's chain, so the test sets a retry limit
that is never reached in practice (64); they sit on one spot (spacing 0: equal powers, no capture),
with no shadowing. A couple of points run in the fast suite, the whole grid in a slow test.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace

import numpy as np
import pytest

from common.errors import ConfigError
from common.schema import build
from netem import bianchi
from netem.config import ChannelConfig, RadioParams, StationGroup
from netem.link import Direction, Frame
from netem.mac_params import NS2_DEFAULTS, MacParams
from netem.models import REGISTRY
from netem.models import dcf_core as core
from netem.models.dcf import DcfChannel
from netem.schedule import Schedule

US = 1e-6


# --- with the new options off, every fate is what it was (digests taken before issue 30) -------

NS2_MAC = replace(MacParams(), **{k: NS2_DEFAULTS[k] for k in ("cw_min", "cw_max", "short_retry_limit",
                                                                "long_retry_limit")})
BEFORE = {  # sha256 of deliveries + fate columns, computed on the tree before issue 30
    "dcf_paper_50m": ("dcf", MacParams(), 50.0, 1e-3, None, "afb9a5d7c1c84da7"),
    "dcf_ns2_60m": ("dcf", NS2_MAC, 60.0, 1e-3, None, "a40b3938e3f91b82"),
    "dcf_sat": ("dcf", MacParams(), 40.0, 2e-4, None, "d88c92f6da2b70ac"),
    "dcf_sched": ("dcf", MacParams(), 40.0, 1e-3, {"radio.d_m": [[0, 30], [3, 70]]}, "7d0974b2a2160749"),
    "phy_50m": ("phy", MacParams(), 50.0, 1e-3, None, "e2f9bb345b967fdc"),
    "retry_55m": ("retry", MacParams(), 55.0, 1e-3, None, "3ae54079fce94dc7"),
    "retry_sched": ("retry", MacParams(), 40.0, 1e-3, {"radio.d_m": [[0, 30], [3, 70]]}, "315c307902c8cc83"),
}


def digest(kind: str, mac: MacParams, d: float, period: float, sched: dict | None, n: int = 3000,
           seed: int = 5) -> str:
    cfg = ChannelConfig(model=kind, radio=RadioParams(n=3.0, pt_mW=30.0, pmin_dBm=-70, cs_dBm=-70, d_m=d), mac=mac,
                        **({"schedule": Schedule.from_config(sched, "schedule")} if sched else {}))
    m = REGISTRY[kind](cfg, {dd: np.random.default_rng(seed * 10 + int(dd)) for dd in Direction}, 1 / period)
    out = []
    for i in range(n):
        t = i * period
        m.offer(Frame(Direction.M2S, i, t, 50), t)
        m.offer(Frame(Direction.S2M, i, t + period / 3, 50), t + period / 3)
        out += [(dv.frame.direction, dv.frame.seq, dv.t_s) for dv in m.advance(t + period / 2)]
    out += [(dv.frame.direction, dv.frame.seq, dv.t_s) for dv in m.advance(n * period + 1)]
    f = m.fates.to_arrays()
    h = hashlib.sha256()
    h.update(repr(out).encode())
    for k in sorted(f):
        h.update(k.encode())
        h.update(np.ascontiguousarray(f[k]).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("name", list(BEFORE))
def test_options_off_fates_are_bit_for_bit_unchanged(name):
    *args, want = BEFORE[name]
    assert digest(*args) == want


# --- background stations ---------------------------------------------------------------------

def bg_model(groups: tuple[StationGroup, ...], seed: int = 1, **mac) -> DcfChannel:
    cfg = ChannelConfig(model="dcf", radio=RadioParams(sigma_dB=0.0, d_m=10.0, pmin_dBm=-90, cs_dBm=-90),
                        mac=replace(MacParams(), **mac), stations=groups)
    return DcfChannel(cfg, {d: np.random.default_rng(seed * 10 + int(d)) for d in Direction})


def test_light_cbr_background_is_all_delivered_at_its_rate():
    """Two stations at 10 frames/s each, staggered, on an otherwise idle medium: nothing lost,
    every frame's delay the idle-medium exchange (LL + DIFS + backoff + DATA + LL)."""
    m = bg_model((StationGroup(count=2, traffic="cbr", rate_hz=10.0, packet_B=500, to="slave"),))
    m.advance(10.0)
    (g,) = m.background_stats(10.0)
    assert g["offered"] == 200 and g["delivered"] == 200 and g["lost"] == {"queue": 0, "retries": 0}
    assert g["throughput_bps"] == pytest.approx(200 * 500 * 8 / 10.0)
    t_data = 192 * US + 8 * (500 + 34) / 11e6
    d0 = 25 * US + 50 * US + t_data + 25 * US  # CW 1 (Table IV): no backoff slot on a first attempt
    assert g["median_delay_s"] == pytest.approx(d0, rel=0.1)  # the histogram's 10 % bins
    assert g["mean_delay_s"] == pytest.approx(d0 + 5 / 3e8, rel=1e-6)


def test_background_is_deterministic_and_independent_of_the_call_pattern():
    groups = (StationGroup(count=3, traffic="poisson", rate_hz=200.0, packet_B=800),
              StationGroup(count=2, traffic="saturated", to="peer", packet_B=300))

    def run(step: float | None) -> tuple[list, list]:
        m = bg_model(groups, cw_min=31, cw_max=1023, short_retry_limit=7)
        got = []
        for i in range(2000):
            t = i * 1e-3
            m.offer(Frame(Direction.M2S, i, t, 50), t)
            if step is not None:
                got += [(dv.frame.seq, dv.t_s) for dv in m.advance(t + step)]
        got += [(dv.frame.seq, dv.t_s) for dv in m.advance(3.0)]
        return got, m.background_stats(3.0)

    a, sa = run(None)
    b, sb = run(3e-4)
    assert a == b and sa == sb
    assert sa[0]["delivered"] > 0 and sa[1]["delivered"] > 0


def test_background_changes_the_teleop_fates_and_streams_are_per_group():
    """Adding a second group leaves the first group's stations' own draws where they were (their
    streams are per group and station), and the teleoperation frames now share the medium."""
    g0 = StationGroup(count=2, traffic="cbr", rate_hz=50.0)
    one = bg_model((g0,))
    two = bg_model((g0, StationGroup(count=1, traffic="cbr", rate_hz=50.0)))
    np.testing.assert_array_equal(one._st.ru[2:4], two._st.ru[2:4])
    np.testing.assert_array_equal(one._st.rn[2:4], two._st.rn[2:4])
    assert not np.array_equal(two._st.ru[4], two._st.ru[2])


def test_frames_not_addressed_set_the_nav_of_their_duration():
    """A background frame to the slave: the master, not addressed, defers for the DATA's duration
    field (usec(T_ACK + SIFS)) after it, then DIFS: its own frame offered during the exchange goes
    out DIFS after the ACK's end (NS2 recv_timer's address filtering)."""
    m = bg_model((StationGroup(count=1, traffic="cbr", rate_hz=1.0, packet_B=500, to="slave", start_s=0.0),))
    t_bg = 25 * US + 50 * US  # the background frame starts at LL + DIFS
    t_data_bg = 192 * US + 8 * (500 + 34) / 11e6
    m.offer(Frame(Direction.M2S, 0, 100 * US, 50), 100 * US)  # the master has a frame during it
    (dv,) = m.advance(0.1)
    end_ack = t_bg + t_data_bg + 10 * US + 304 * US  # + propagation (5 m), below
    t_data = 192 * US + 8 * (50 + 34) / 11e6
    expect = end_ack + 50 * US + t_data + 25 * US
    assert dv.t_s == pytest.approx(expect, abs=0.1 * US)


def test_config_checks_for_stations():
    with pytest.raises(ConfigError, match="rate_hz"):
        build(ChannelConfig, {"model": "dcf", "stations": [{"count": 2, "rate_hz": 10}]}, "channel")
    with pytest.raises(ConfigError, match="peer"):
        build(ChannelConfig, {"model": "dcf", "stations": [{"count": 1, "to": "peer"}]}, "channel")
    with pytest.raises(ConfigError, match="stations"):
        build(ChannelConfig, {"model": "phy", "stations": [{"count": 1}]}, "channel")
    with pytest.raises(ConfigError, match="at most"):
        build(ChannelConfig, {"model": "dcf", "stations": [{"count": 40}, {"count": 40}]}, "channel")
    cfg = build(ChannelConfig, {"model": "dcf", "stations": [{"count": 3, "traffic": "poisson", "rate_hz": 20}]},
                "channel")
    assert cfg.stations[0].count == 3


def test_layout_fits_the_station_count():
    assert core.MAX_STA - 2 >= 50  # Bianchi's grid goes to 50 stations


# --- Bianchi -----------------------------------------------------------------------------------

def bianchi_point(rate_bps: float, n: int, span_s: float, seeds: int = 2) -> tuple[float, float]:
    """dcf's aggregate saturation throughput (mean over seeds) and Bianchi's (bit/s)."""
    got = []
    for seed in range(seeds):
        m = bg_model((StationGroup(count=n, to="peer", packet_B=1500, spacing_m=0.0),), seed=seed,
                     cw_min=31, cw_max=1023, short_retry_limit=64, long_retry_limit=64, data_rate_bps=rate_bps,
                     basic_rate_bps=1e6)
        m.advance(span_s)
        got.append(m.background_stats(span_s)[0]["throughput_bps"])
    mac = MacParams()
    t_data = 192 * US + 8 * (1500 + 34) / rate_bps
    ts, tc = bianchi.ns2_durations(t_data, mac.t_ack_s, mac.sifs_s, mac.difs_s, mac.eifs_s)["ns2"]
    want = bianchi.saturation_bps(n, 31, bianchi.doublings(31, 1023), 1500 * 8, mac.slot_s, ts, tc)
    return float(np.mean(got)), want


def test_bianchi_fixed_point_by_hand():
    """n = 1: tau = 2 / (W + 1) and the throughput is one frame per (mean backoff + success)."""
    tau, p = bianchi.tau_p(1, 31, 5)
    assert tau == pytest.approx(2 / 32) and p == 0
    s = bianchi.saturation_bps(1, 31, 5, 12000, 20e-6, 1e-3, 2e-3)
    assert s == pytest.approx(12000 / ((1 - tau) / tau * 20e-6 + 1e-3))
    tau, p = bianchi.tau_p(10, 32, 5)
    assert p == pytest.approx(1 - (1 - tau) ** 9)
    assert tau == pytest.approx(2 * (1 - 2 * p) / ((1 - 2 * p) * 33 + p * 32 * (1 - (2 * p) ** 5)))


@pytest.mark.parametrize(("rate", "n", "span"), [(11e6, 10, 10.0), (2e6, 5, 20.0)])
def test_bianchi_saturation_throughput(rate, n, span):
    got, want = bianchi_point(rate, n, span)
    assert got == pytest.approx(want, rel=0.03)


@pytest.mark.slow
@pytest.mark.parametrize("rate", [1e6, 2e6, 5.5e6, 11e6])
@pytest.mark.parametrize("n", [5, 10, 20, 50])
def test_bianchi_saturation_throughput_grid(rate, n):
    """At least ~20 000 frames per point: a sampling error well below the 3 % (measured: the seeds
    of a point agree within ~0.5 %)."""
    span = 20000 * (192e-6 + 8 * 1534 / rate + 700e-6) / 1.0
    got, want = bianchi_point(rate, n, span, seeds=1)
    assert got == pytest.approx(want, rel=0.03)


def test_kernel_with_stations_and_fading_matches_its_pure_python_self():
    """The compiled kernel and the same code interpreted (NUMBA_DISABLE_JIT=1) give identical
    teleoperation fates and background counts with background stations and a fading link."""
    import json
    import os
    import subprocess
    import sys

    code = (
        "import json, numpy as np\n"
        "from tests.test_medium import contended\n"
        "print(json.dumps(contended()))\n"
    )
    # TELEOP_KERNELS=jit: else the ahead-of-time build would run there too (common/aot.py)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", TELEOP_KERNELS="jit")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    res = subprocess.run([sys.executable, "-c", code], env=env, cwd=root, capture_output=True, text=True,
                         check=True, timeout=300)
    jit = json.loads(json.dumps(contended()))
    assert len(jit["deliveries"]) > 100 and all(g["delivered"] > 10 for g in jit["background"])
    assert json.loads(res.stdout) == jit


def contended() -> dict:
    """0.3 s of two-way 1 kHz traffic with three kinds of background station and a Rician link."""
    from netem.config import FadingParams

    groups = (StationGroup(count=2, traffic="saturated", to="peer", packet_B=400),
              StationGroup(count=1, traffic="poisson", rate_hz=300.0, packet_B=200, to="master"),
              StationGroup(count=1, traffic="cbr", rate_hz=200.0, packet_B=100, to="slave"))
    # NS2's MAC: with Table IV's CW 1 two saturated stations would starve everyone else (each
    # resumes after DIFS with no backoff slot, a station with slots left never reaches them)
    cfg = ChannelConfig(model="dcf", radio=RadioParams(d_m=60.0, sigma_dB=3.0, pmin_dBm=-78, cs_dBm=-80), mac=NS2_MAC,
                        fading=FadingParams(shadowing="gudmundson", decorrelation_m=2.0, small_scale="rician",
                                            rician_K=2.0, speed_mps=5.0), stations=groups)
    m = DcfChannel(cfg, {d: np.random.default_rng(7 + int(d)) for d in Direction})
    got = []
    for i in range(300):
        t = i * 1e-3
        m.offer(Frame(Direction.M2S, i, t, 50), t)
        m.offer(Frame(Direction.S2M, i, t + 5e-4, 50), t + 5e-4)
        got += [[int(dv.frame.direction), dv.frame.seq, dv.t_s] for dv in m.advance(t + 7e-4)]
    got += [[int(dv.frame.direction), dv.frame.seq, dv.t_s] for dv in m.advance(0.6)]
    f = m.fates.to_arrays()
    return {"deliveries": got, "outcome": f["outcome"].tolist(), "attempts": f["attempts"].tolist(),
            "background": m.background_stats(0.6)}
