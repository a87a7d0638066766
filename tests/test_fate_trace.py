"""Fate traces on disk: round trip, byte-identical reruns, the pcap (parsed here and by tshark)."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import zipfile

import numpy as np
import pytest

from common.errors import InputFileError
from common.wire import MESSAGE_B
from netem.channel_sim import run_channel
from netem.fates import OUTCOMES
from netem.trace import read_pcap, read_trace, write_pcap, write_trace
from testbed.scenario import load_scenario

RETRY_LOSSY = [
    "channel.model=retry",
    "channel.radio.pmin_dBm=-70",
    "channel.radio.cs_dBm=-70",
    "channel.radio.d_m=75",
]  # S3's radio at Fig. 2's threshold: ~46 % per frame


def run(seed: int = 3, over=RETRY_LOSSY, T: float = 1.0):
    scn = load_scenario("S3", over, seed)
    return run_channel(scn.channel, scn.traffic, seed, T)


def sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_round_trip_keeps_every_column_and_the_powers(tmp_path):
    res = run()
    f = write_trace(tmp_path / "t.npz", res.fates, {"scenario": "S3", "seed": 3})
    tr = read_trace(f)
    cols = res.fates.to_arrays()
    assert len(tr) == len(res.fates) == 2000
    for name, arr in cols.items():
        assert np.array_equal(getattr(tr, name), arr, equal_nan=True), name
    assert tr.meta["scenario"] == "S3" and tr.meta["outcomes"] == list(OUTCOMES)
    # packet i's powers are exactly its attempts
    multi = np.flatnonzero(tr.attempts >= 2)
    assert len(multi) > 50
    i = int(multi[0])
    rx, ack = tr.powers(i)
    assert len(rx) == len(ack) == tr.attempts[i]
    names = tr.outcome_names
    assert set(names) <= set(OUTCOMES) and (names == "delivered").sum() == tr.mask(outcome="delivered").sum()
    m2s = tr.mask(direction=0)
    assert m2s.sum() == 1000 and np.all(np.diff(tr.seq[m2s]) == 1)
    dl = tr.mask(outcome="delivered")
    assert np.all(tr.delay_s[dl] > 0) and np.all(np.isnan(tr.delay_s[~dl]))


def test_same_scenario_and_seed_give_a_byte_identical_trace(tmp_path):
    a = write_trace(tmp_path / "a.npz", run(5).fates, {"seed": 5})
    b = write_trace(tmp_path / "b.npz", run(5).fates, {"seed": 5})
    c = write_trace(tmp_path / "c.npz", run(6).fates, {"seed": 5})
    assert sha(a) == sha(b)
    assert sha(a) != sha(c)
    with zipfile.ZipFile(a) as zf:  # no wall-clock time inside (zip stamps have 2 s resolution)
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}
    ta, tc = read_trace(a), read_trace(c)
    assert not np.array_equal(ta.rx_dBm, tc.rx_dBm)


@pytest.mark.parametrize("model", ["ideal", "bernoulli", "phy", "burst", "delay"])
def test_every_model_is_deterministic(model):
    over = [f"channel.model={model}", "channel.jitter_s=0.002", "channel.delay_s=0.001"]
    if model == "ideal":
        over = over[:1]
    if model == "bernoulli":
        over.append("channel.loss=0.3")  # the one model here that reads it
    a, b = run(9, over, 0.5).fates.to_arrays(), run(9, over, 0.5).fates.to_arrays()
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), (model, k)


def test_reader_refuses_what_is_not_a_trace(tmp_path):
    with pytest.raises(InputFileError, match="cannot read"):
        read_trace(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(InputFileError):
        read_trace(junk)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.arange(3))
    with pytest.raises(InputFileError, match="not a fate trace"):
        read_trace(other)


def test_pcap_holds_every_attempt_with_the_delivered_ones_at_their_emulated_times(tmp_path):
    res = run()
    p = tmp_path / "d.pcap"
    n = write_pcap(p, res.fates, payload_B=50)
    a = res.fates.to_arrays()
    ok = np.isfinite(a["t_deliver_s"])
    assert n == int(np.maximum(a["attempts"], 1).sum()) > ok.sum() > 0
    pkts = read_pcap(p)
    assert len(pkts) == n
    t = np.array([x["t_ns"] for x in pkts])
    assert np.all(np.diff(t) >= 0)
    assert all(x["wire_B"] == 50 and x["version"] == 1 for x in pkts)  # pseudo-header v1, a payload_B datagram
    by_key = {
        (int(d), int(s)): float(td)
        for d, s, td in zip(a["direction"][ok], a["seq"][ok], a["t_deliver_s"][ok], strict=True)
    }
    delivered = [x for x in pkts if x["delivered"]]
    assert len(delivered) == ok.sum()
    for x in delivered:
        assert x["t_ns"] == round(by_key[(x["direction"], x["seq"])] * 1e9)
        assert x["type"] == (1 if x["direction"] == 0 else 2)


def test_pcap_datagrams_are_the_payload_size_and_never_less_than_the_message(tmp_path):
    res = run(T=0.05)
    for size, want in ((120, 120), (22, MESSAGE_B), (0, MESSAGE_B)):
        p = tmp_path / f"{size}.pcap"
        write_pcap(p, res.fates, payload_B=size)
        assert {x["wire_B"] for x in read_pcap(p)} == {want}


@pytest.mark.skipif(shutil.which("tshark") is None, reason="tshark not installed")
def test_tshark_reads_the_pcap(tmp_path):
    res = run(over=["channel.model=retry"], T=0.2)
    p = tmp_path / "d.pcap"
    n = write_pcap(p, res.fates, payload_B=50)
    out = subprocess.run(
        ["tshark", "-r", str(p), "-T", "fields", "-e", "frame.time_epoch", "-e", "frame.len"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    rows = [line.split("\t") for line in out.stdout.strip().splitlines()]
    assert len(rows) == n
    got = np.array([float(r[0]) for r in rows])
    assert np.allclose(got, np.array([x["t_ns"] for x in read_pcap(p)]) * 1e-9, atol=1e-9)
    assert {r[1] for r in rows} == {str(24 + 50)}  # 24-byte pseudo-header + the datagram (payload_B)
