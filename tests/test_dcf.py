"""The ``dcf`` model against the closed-form timings of the shared reference note (ns2-80211.md).

Most tests pin the random numbers: the model pre-draws its shadowing normals and backoff uniforms
into buffers (netem/models/dcf.py), and a test may overwrite the first few values to say "this DATA
copy is lost" (z = -100) or "this backoff draws slot 2" -- then the timing is exact, to the
floating-point sum NS2 itself would compute.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from netem.config import ChannelConfig, RadioParams
from netem.fates import FateLog
from netem.link import Direction, Frame
from netem.mac_params import NS2_HDR_B, MacParams
from netem.models import REGISTRY
from netem.models import dcf as dcf_mod
from netem.models import dcf_core as core
from netem.models.dcf import DcfChannel
from netem.propagation import C_M_PER_S

M2S, S2M = Direction.M2S, Direction.S2M
MAC = MacParams()  # Table IV: 11 Mbit/s DATA, 1 Mbit/s ACK, CW 1-31, SRL 2
US = 1e-6
T_DATA = 192 * US + 8 * (50 + 34) / 11e6  # 253.09 us
T_ACK = 304 * US
DIFS = 50 * US
LL = 25 * US


def model(d_m: float = 120.0, sigma: float = 1.0, margin_dB: float = 20.0, seed: int = 1, kind: str = "dcf",
          **mac) -> DcfChannel:
    """A dcf model (or ``kind``) whose every frame is received (mean 20 sigma above Pmin) unless a test says so."""
    base = RadioParams(d_m=d_m, sigma_dB=sigma)
    from netem.propagation import mean_rx_dbm

    mean = mean_rx_dbm(base.pt_mW, base.gt_dBi, base.gr_dBi, base.freq_Hz, base.L, base.d0_m, base.n, d_m)
    radio = replace(base, pmin_dBm=mean - margin_dB, cs_dBm=mean - margin_dB)
    cfg = ChannelConfig(model=kind, radio=radio, mac=replace(MAC, **mac))
    rngs = {d: np.random.default_rng(seed * 10 + int(d)) for d in Direction}
    return REGISTRY[kind](cfg, rngs, 1000.0)


def pin_normals(m: DcfChannel, d: Direction, zs: list[float]) -> None:
    """The next shadowing draws of direction d's exchange (DATA at the receiver, ACK back)."""
    st = m._st
    pos = int(st.gi[core.G_RN0 + int(d)])
    st.rn[int(d), pos:pos + len(zs)] = zs


def pin_uniforms(m: DcfChannel, s: Direction, us: list[float]) -> None:
    st = m._st
    pos = int(st.gi[core.G_RU0 + int(s)])
    st.ru[int(s), pos:pos + len(us)] = us


def deliver_all(m: DcfChannel, frames: list[Frame], t_end: float = 10.0) -> list:
    for f in frames:
        m.offer(f, f.t_offer_s)
    return m.advance(t_end)


def test_d0_single_sender_idle_medium():
    d = 120.0
    m = model(d_m=d)
    (dv,) = deliver_all(m, [Frame(M2S, 0, 0.0, 50)])
    d0 = LL + DIFS + T_DATA + d / C_M_PER_S + LL
    assert dv.t_s == pytest.approx(d0, abs=1e-12)
    assert dv.t_s == pytest.approx(353.5 * US, abs=0.2 * US)  # the reference note's D_0 ~ 353 us
    f = m.fates.to_arrays()
    assert f["attempts"].tolist() == [1] and f["outcome"].tolist() == [0]
    assert f["t_mac_s"][0] == pytest.approx(LL)


@pytest.mark.parametrize(("u", "slots"), [(0.1, 0), (0.5, 1), (0.9, 2)])
def test_d1_one_lost_data_copy(u: float, slots: int):
    d = 120.0
    m = model(d_m=d)
    pin_normals(m, M2S, [-100.0, 0.0, 0.0])  # DATA #1 lost, DATA #2 and its ACK received
    pin_uniforms(m, M2S, [0.0, u])  # first backoff (cw 1: always 0), retry backoff (cw 3)
    (dv,) = deliver_all(m, [Frame(M2S, 0, 0.0, 50)])
    d0 = LL + DIFS + T_DATA + d / C_M_PER_S + LL
    timeout = T_DATA + 2 * US + 10 * US + T_ACK + 2 * US  # F = 571.1 us
    assert dv.t_s - d0 == pytest.approx(timeout + DIFS + slots * 20 * US, abs=1e-12)
    assert dv.t_s - d0 == pytest.approx((621.1 + 20 * slots) * US, abs=0.05 * US)
    f = m.fates.to_arrays()
    assert f["attempts"].tolist() == [2]
    assert f["rx_dBm"][0] < f["rx_dBm"][1]
    assert np.isnan(f["ack_dBm"][0]) and np.isfinite(f["ack_dBm"][1])  # no ACK for the lost copy


def test_retry_limit_counts_transmissions():
    for limit in (2, 7):
        m = model(margin_dB=-50.0, sigma=0.0, short_retry_limit=limit)  # every frame below Pmin
        assert deliver_all(m, [Frame(M2S, 0, 0.0, 50)]) == []
        f = m.fates.to_arrays()
        assert f["attempts"].tolist() == [limit]
        assert m.stats[M2S].lost == {"retries": 1}


@pytest.mark.parametrize("rts", [0, 49, 50, 57, 58, 100, 107, 108, 109, 10000])
def test_retry_limit_follows_the_mac_frame_size(rts: int):
    """NS2 (RetransmitDATA) compares the MAC frame, packet + 58 B, with RTSThreshold_: a 50-byte
    packet is a 108-byte frame, so a threshold below 108 B means the long limit."""
    expect = 5 if rts >= 108 else 3
    assert MacParams(rts_threshold_B=rts, short_retry_limit=5, long_retry_limit=3).retry_limit() == expect
    for kind in ("dcf", "retry"):
        m = model(margin_dB=-50.0, sigma=0.0, kind=kind, rts_threshold_B=rts, short_retry_limit=5, long_retry_limit=3)
        deliver_all(m, [Frame(M2S, 0, 0.0, 50)])
        assert m.fates.to_arrays()["attempts"].tolist() == [expect], kind


def test_retry_and_dcf_limits_agree_between_50_and_107_B():
    """The thresholds where the packet (50 B) fits but the MAC frame (108 B) does not."""
    for rts in range(50, 108):
        att = {}
        for kind in ("dcf", "retry"):
            m = model(margin_dB=-50.0, sigma=0.0, kind=kind, rts_threshold_B=rts, short_retry_limit=4,
                      long_retry_limit=2)
            deliver_all(m, [Frame(M2S, 0, 0.0, 50)])
            att[kind] = m.fates.to_arrays()["attempts"].tolist()
        assert att == {"dcf": [2], "retry": [2]}, rts


def test_mac_header_is_the_one_dcf_adds():
    assert NS2_HDR_B == dcf_mod.NS2_HDR_LEN_B == 58


def test_cw_doubles_and_resets():
    m = model(margin_dB=-50.0, sigma=0.0, short_retry_limit=7, cw_min=1, cw_max=31)
    st = m._st
    seen: list[int] = []
    m.offer(Frame(M2S, 0, 0.0, 50), 0.0)
    t = 0.0
    while t < 0.02:
        t += 20 * US
        m.advance(t)
        cw = int(st.si[0, core.S_CW])
        if not seen or seen[-1] != cw:
            seen.append(cw)
    assert seen == [1, 3, 7, 15, 31, 1]  # 2 cw + 1 capped at CWMax, reset after the drop


def test_zero_backoff_stations_collide():
    """CWMin = 1: both stations resume after DIFS with zero backoff and destroy each other's DATA."""
    m = model(sigma=0.0, short_retry_limit=1)
    out = deliver_all(m, [Frame(M2S, 0, 0.0, 50), Frame(S2M, 0, 0.0, 50)])
    assert out == []
    assert m.stats[M2S].lost == {"collision": 1}
    assert m.stats[S2M].lost == {"collision": 1}
    # with retries they get through eventually: the retry backoffs differ
    m = model(sigma=0.0, short_retry_limit=7)
    pin_uniforms(m, M2S, [0.0, 0.1])
    pin_uniforms(m, S2M, [0.0, 0.9])  # slots 0 and 2 after the first collision
    out = deliver_all(m, [Frame(M2S, 0, 0.0, 50), Frame(S2M, 0, 0.0, 50)])
    assert sorted(dv.frame.direction for dv in out) == [M2S, S2M]
    assert m.fates.to_arrays()["attempts"].tolist() == [2, 2]


def test_queue_tail_drop_keeps_limit_minus_one():
    """NS2's DropTail drops when len + 1 >= limit: 1 frame in the MAC + 49 waiting, the rest dropped."""
    m = model(sigma=0.0)
    frames = [Frame(M2S, k, 0.0, 50) for k in range(100)]
    out = deliver_all(m, frames)
    assert len(out) == 50
    assert m.stats[M2S].lost == {"queue": 50}
    assert [dv.frame.seq for dv in out] == list(range(50))  # FIFO
    assert m.queue_peak(M2S) == 49
    gaps = np.diff([dv.t_s for dv in out])
    # one DATA/ACK exchange per frame: DATA + SIFS + ACK + 2 d/c + DIFS (zero backoff with CW 1)
    exch = T_DATA + 10 * US + T_ACK + 2 * 120.0 / C_M_PER_S + DIFS
    assert np.allclose(gaps, exch, atol=1e-9)


def test_saturation_at_0p2ms_mostly_queue_drops():
    """The paper's 0.2 ms interval on one link: ~2/3 of the packets die in the queue (NS2: ~68 %)."""
    m = model(d_m=50.0, sigma=0.0)
    frames = [Frame(M2S, k, k * 0.2e-3, 50) for k in range(5000)]
    deliver_all(m, frames, 5.0)
    st = m.stats[M2S]
    assert 0.62 < st.loss_ratio < 0.72
    assert set(st.lost) == {"queue"}


def test_lost_ack_duplicate_is_suppressed():
    m = model()
    pin_normals(m, M2S, [0.0, -100.0, 0.0, 0.0])  # DATA ok, ACK lost, DATA again (duplicate), ACK ok
    out = deliver_all(m, [Frame(M2S, 0, 0.0, 50)])
    assert len(out) == 1
    assert out[0].t_s == pytest.approx(LL + DIFS + T_DATA + 120.0 / C_M_PER_S + LL, abs=1e-12)
    f = m.fates.to_arrays()
    assert f["attempts"].tolist() == [2] and f["outcome"].tolist() == [0]
    assert f["t_deliver_s"][0] == out[0].t_s
    # the second frame waits for the retransmission of the first (head of line)
    m = model()
    pin_normals(m, M2S, [0.0, -100.0, 0.0, 0.0, 0.0, 0.0])
    out = deliver_all(m, [Frame(M2S, 0, 0.0, 50), Frame(M2S, 1, 0.0, 50)])
    assert [dv.frame.seq for dv in out] == [0, 1]
    assert out[1].t_s - out[0].t_s > 2 * T_DATA + T_ACK


def test_all_ack_copies_lost_still_delivered_once():
    m = model(short_retry_limit=2)
    pin_normals(m, M2S, [0.0, -100.0, 0.0, -100.0])  # both ACKs lost: the sender gives up
    out = deliver_all(m, [Frame(M2S, 0, 0.0, 50)])
    assert len(out) == 1
    assert m.stats[M2S].lost == {}
    assert m.fates.to_arrays()["outcome"].tolist() == [0]  # the application got it


def test_standard_backoff_draws_cw_plus_one_slots():
    d0 = LL + DIFS + T_DATA + 120.0 / C_M_PER_S + LL
    for backoff, expected in (("ns2", {0}), ("standard", {0, 1})):
        m = model(backoff=backoff, sigma=0.0)
        out = deliver_all(m, [Frame(M2S, k, k * 0.01, 50) for k in range(100)])
        slots = {round((dv.t_s - dv.frame.t_offer_s - d0) / (20 * US)) for dv in out}
        assert slots == expected


@pytest.mark.parametrize("ack_z", [-10.0, -100.0])
def test_eifs_after_an_undecodable_ack(ack_z: float):
    """cs <= Pr < Pmin: the ACK is sensed, not decoded, and the retry waits EIFS (364 us) + DIFS
    from the end of that ACK; an ACK below carrier sense leaves only the timeout (+ DIFS)."""
    base = RadioParams(d_m=120.0, sigma_dB=1.0)
    from netem.propagation import mean_rx_dbm

    mean = mean_rx_dbm(base.pt_mW, base.gt_dBi, base.gr_dBi, base.freq_Hz, base.L, base.d0_m, base.n, 120.0)
    radio = replace(base, pmin_dBm=mean - 5.0, cs_dBm=mean - 20.0)
    cfg = ChannelConfig(model="dcf", radio=radio, mac=MAC)
    m = DcfChannel(cfg, {d: np.random.default_rng(int(d)) for d in Direction})
    pin_normals(m, M2S, [0.0, ack_z, 0.0, 0.0, 0.0, 0.0])  # frame 0's first ACK is the bad one
    pin_uniforms(m, M2S, [0.0] * 6)
    out = deliver_all(m, [Frame(M2S, 0, 0.0, 50), Frame(M2S, 1, 0.0, 50)])
    prop = 120.0 / C_M_PER_S
    exchange = T_DATA + 10 * US + T_ACK + 2 * prop
    t_data0 = LL + DIFS
    if ack_z == -10.0:
        t_retry = t_data0 + exchange + 364 * US + DIFS  # NAV = EIFS from the ACK's end, then DIFS
    else:
        t_retry = t_data0 + (T_DATA + 2 * US + 10 * US + T_ACK + 2 * US) + DIFS  # ACK timeout + DIFS
    t_data1 = t_retry + exchange + DIFS  # the duplicate is ACKed; frame 1 after DIFS + 0 slots
    assert [dv.frame.seq for dv in out] == [0, 1]
    assert out[1].t_s == pytest.approx(t_data1 + T_DATA + prop + LL, abs=1e-9)


def _two_way(m: DcfChannel, n: int, period: float, incremental: bool) -> None:
    for k in range(n):
        t = k * period
        if incremental:
            dl = m.next_deadline_s()
            if dl is not None and dl <= t:
                m.advance(t)
        m.offer(Frame(M2S, k, t, 50), t)
        m.offer(Frame(S2M, k, t, 50), t)
    m.advance(n * period + 1.0)


def _fates_equal(a: FateLog, b: FateLog) -> bool:
    x, y = a.to_arrays(), b.to_arrays()
    return all(np.array_equal(x[k], y[k], equal_nan=True) for k in x)


def test_deterministic_and_independent_of_call_pattern():
    kw: dict = {"d_m": 120.0, "sigma": 4.0, "margin_dB": 3.0}
    a, b, c = model(**kw), model(**kw), model(**kw)
    _two_way(a, 3000, 1e-3, incremental=False)
    _two_way(b, 3000, 1e-3, incremental=False)
    _two_way(c, 3000, 1e-3, incremental=True)
    assert _fates_equal(a.fates, b.fates)
    assert _fates_equal(a.fates, c.fates)  # batch and incremental shells see the same fates
    assert a.stats[M2S].lost == c.stats[M2S].lost and a.stats[M2S].delay_s == c.stats[M2S].delay_s
    other = model(seed=2, **kw)
    _two_way(other, 3000, 1e-3, incremental=False)
    assert not _fates_equal(a.fates, other.fates)


def test_fate_log_is_complete_and_consistent():
    m = model(d_m=120.0, sigma=4.0, margin_dB=2.0)
    _two_way(m, 2000, 0.5e-3, incremental=True)
    f = m.fates.to_arrays()
    for d in Direction:
        st = m.stats[d]
        mine = f["direction"] == int(d)
        assert mine.sum() == st.offered  # everything has a fate after the drain
        assert (f["outcome"][mine] == 0).sum() == st.delivered
        assert st.delivered + st.lost_total == st.offered
    assert len(f["rx_dBm"]) == len(f["ack_dBm"]) == f["attempts"].sum()
    assert np.array_equal(f["rx_offset"], np.concatenate([[0], np.cumsum(f["attempts"])[:-1]]))
    queued = f["outcome"] == 1
    assert (f["attempts"][queued] == 0).all() and np.isnan(f["t_mac_s"][queued]).all()
    ok = f["outcome"] == 0
    assert (f["t_deliver_s"][ok] > f["t_enqueue_s"][ok]).all()


def test_bulk_fate_columns_equal_fatelog_record():
    """The shell appends fate columns in bulk; a FateLog subclass gets record() per fate instead."""

    class Recording(FateLog):
        pass

    kw: dict = {"d_m": 120.0, "sigma": 4.0, "margin_dB": 2.0}
    a, b = model(**kw), model(**kw)
    b.fates = Recording()
    _two_way(a, 1500, 0.5e-3, incremental=True)
    _two_way(b, 1500, 0.5e-3, incremental=True)
    assert isinstance(b.fates, Recording) and len(b.fates) == 3000
    assert _fates_equal(a.fates, b.fates)
    from netem.fates import NullFateLog

    c = model(**kw)
    c.fates = NullFateLog()
    _two_way(c, 1500, 0.5e-3, incremental=True)
    assert len(c.fates) == 0 and c.stats[M2S].lost == a.stats[M2S].lost


def test_deadline_is_a_lower_bound_on_deliveries():
    m = model(d_m=120.0, sigma=4.0, margin_dB=3.0)
    t, k, period = 0.0, 0, 1e-3
    prev_deadline = None
    while t < 1.0:
        dl = m.next_deadline_s()
        t_next = k * period
        t = min(t_next, dl) if dl is not None else t_next
        out = m.advance(t)
        for dv in out:
            assert dv.t_s <= t
            assert prev_deadline is None or dv.t_s >= prev_deadline - 1e-15
        if t == t_next:
            m.offer(Frame(M2S, k, t, 50), t)
            m.offer(Frame(S2M, k, t, 50), t)
            k += 1
        prev_deadline = m.next_deadline_s()
    assert m.stats[M2S].delivered > 500


def test_offer_in_the_past_is_refused():
    m = model()
    m.advance(1.0)
    with pytest.raises(ValueError, match="before the last advance"):
        m.offer(Frame(M2S, 0, 0.5, 50), 0.5)
    assert m.next_deadline_s() is None


def test_an_offer_a_picosecond_behind_the_clock_is_the_same_instant():
    # The twin advances to t + 1 ps to deliver what is due a rounding error after a tick, then the
    # tick offers at its own float (`teleop sim saturated --duration 1 --seed 2` raised here).
    m = model()
    t = 0.3782
    m.advance(t + 1e-12)
    m.offer(Frame(M2S, 0, t + 4e-17, 50), t + 4e-17)
    m.advance(1.0)
    assert m.stats[M2S].delivered == 1
    assert m.fates.t_enqueue_s == [t + 1e-12]  # taken at the channel's instant, which never runs back


def test_scheduled_distance_is_followed():
    """radio.* schedules (netem/schedule.py) are read every RADIO_STEP_S of virtual time."""
    from netem.schedule import Schedule

    sched = Schedule.from_config({"radio": {"d_m": [[0.0, 25.0], [1.0, 25.0], [1.0, 2000.0]]}}, "schedule")
    cfg = ChannelConfig(model="dcf", radio=RadioParams(n=3.0, pt_mW=30.0), schedule=sched)
    m = DcfChannel(cfg, {d: np.random.default_rng(int(d)) for d in Direction})
    frames = [Frame(M2S, k, k * 2e-3, 50) for k in range(1000)]
    deliver_all(m, frames, 3.0)
    f = m.fates.to_arrays()
    early = f["t_enqueue_s"] < 0.99
    assert (f["outcome"][early] == 0).all()  # 25 m: nothing lost
    assert (f["outcome"][~early & (f["t_enqueue_s"] > 1.01)] != 0).all()  # 2 km: everything lost
    assert f["rx_dBm"][: int(early.sum())].min() > f["rx_dBm"][-10:].max() + 30


def test_teleop_channel_runs_dcf():
    from netem.channel_sim import run_channel, summarise
    from testbed.scenario import load_scenario

    scn = load_scenario("S3", ["channel.model=dcf", "duration_s=1.0"])
    run = run_channel(scn.channel, scn.traffic, scn.seed, scn.duration_s)
    out = summarise(run)
    for d in ("m2s", "s2m"):
        row = out["directions"][d]
        assert row["offered"] == 1000 and row["in_flight"] == 0
    assert run.fates is not None and len(run.fates) == 2000


def _offset(view: np.ndarray, buf: np.ndarray) -> int:
    return (view.__array_interface__["data"][0] - buf.__array_interface__["data"][0]) // buf.itemsize


def test_layout_views_tile_the_buffers_and_agree_with_the_kernel():
    """DcfState's named views cover ibuf / fbuf end to end (no gap, no overlap), and the kernel's
    own offsets of the configuration-sized tail (q_seq, at_f, one attempt's powers) are the views'."""
    m = model(queue_limit=7, short_retry_limit=3, long_retry_limit=5)
    st = m._st
    for buf in (st.ibuf, st.fbuf):
        views = sorted((_offset(v, buf), v.size) for v in vars(st).values()
                       if isinstance(v, np.ndarray) and v is not buf and np.shares_memory(v, buf))
        ends = [0] + [o + n for o, n in views]
        assert [o for o, _ in views] == ends[:-1] and ends[-1] == buf.size
    assert st.q_idx.shape == st.q_seq.shape == st.q_t.shape == (core.MAX_STA, 8)  # a queue per station
    assert st.at_f.shape == (core.MAX_STA, 5, core.N_AT)
    assert core._oq_seq(st.ibuf) == _offset(st.q_seq, st.ibuf)
    assert core._oat(st.ibuf) == _offset(st.at_f, st.fbuf)
    assert core._at(1, 3, st.ibuf) + core.AT_ACK == _offset(st.at_f[1, 3, core.AT_ACK:], st.fbuf)
    assert st.si.shape == (core.MAX_STA, core.N_SI) and core.S_N_TX == core.N_SI - 1  # the last field
    assert core.S_AR_HEAD == core.S_BUSY0 + core.N_TIMERS  # a block of one flag per timer


def test_kernel_matches_its_pure_python_self():
    """The numba kernel and the same code interpreted (NUMBA_DISABLE_JIT=1) give identical fates."""
    code = (
        "import json, numpy as np\n"
        "from tests.test_dcf import model, _two_way\n"
        "m = model(d_m=120.0, sigma=4.0, margin_dB=3.0)\n"
        "_two_way(m, 150, 0.5e-3, incremental=True)\n"
        "f = m.fates.to_arrays()\n"
        "print(json.dumps({k: np.nan_to_num(v.astype(float), nan=-1.0).tolist() for k, v in f.items()}))\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", TELEOP_KERNELS="jit")  # else the AOT build runs there too
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    res = subprocess.run([sys.executable, "-c", code], env=env, cwd=root, capture_output=True, text=True,
                         check=True, timeout=300)
    interpreted = json.loads(res.stdout)
    m = model(d_m=120.0, sigma=4.0, margin_dB=3.0)
    _two_way(m, 150, 0.5e-3, incremental=True)
    jit = {k: np.nan_to_num(v.astype(float), nan=-1.0).tolist() for k, v in m.fates.to_arrays().items()}
    assert jit == interpreted
