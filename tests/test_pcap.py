"""`teleop channel --pcap`: the emulated link in the emulator's wire format, drops included, each
frame behind the documented pseudo-header; read back by dpkt and scapy, independent of our reader."""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from common.wire import MSG_MASTER_STATE, MSG_SLAVE_STATE, decode
from netem.fates import OUTCOMES
from netem.trace import LINKTYPE_USER0, PSEUDO_HEADER, read_pcap, read_trace
from teleop.cli import main

LUA = Path(__file__).resolve().parents[1] / "tools" / "teleop.lua"
SIZE_B = 50  # S3's traffic.payload_B: the captured datagrams are the ones the real-time testbed sends


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """A lossy DCF run (queue drops, retries, collisions): every kind of fate in one capture."""
    d = tmp_path_factory.mktemp("pcap")
    t, p = d / "f.npz", d / "f.pcap"
    assert main(["channel", "S3", "--set", "channel.model=dcf", "--set", "channel.radio.d_m=150",
                 "--duration", "0.5", "--trace", str(t), "--pcap", str(p), "--json"]) == 0
    return read_trace(t), p


def _frames_dpkt(path: Path) -> list[tuple[float, bytes]]:
    dpkt = pytest.importorskip("dpkt")
    with path.open("rb") as fh:
        r = dpkt.pcap.Reader(fh)
        assert r.datalink() == LINKTYPE_USER0
        return [(ts, bytes(buf)) for ts, buf in r]


def test_dpkt_reads_every_attempt_and_the_drops_equal_the_fate_trace(capture, capsys):
    tr, p = capture
    capsys.readouterr()
    frames = _frames_dpkt(p)
    assert len(frames) == int(np.maximum(tr.attempts, 1).sum())  # one frame per attempt, one per queue drop
    ts = [t for t, _ in frames]
    assert ts == sorted(ts)
    lost_pcap: Counter = Counter()
    per_packet: dict[tuple[int, int], list] = {}
    for _, buf in frames:
        ver, d, fate, flags, attempt, total, rx, ack, t_enq = PSEUDO_HEADER.unpack_from(buf, 0)
        wire = buf[PSEUDO_HEADER.size:]
        assert ver == 1 and len(wire) == SIZE_B and wire[:2] == b"TE" and wire[48:] == bytes(SIZE_B - 48)
        mtype, msg, t_send, _t_due = decode(wire, size_B=SIZE_B)  # the emulator's own decoder accepts every one
        assert mtype == (MSG_MASTER_STATE if d == 0 else MSG_SLAVE_STATE) and t_send == t_enq
        per_packet.setdefault((d, msg.seq), []).append((attempt, total, fate, flags, rx))
        if flags & 1 and OUTCOMES[fate] != "delivered":
            lost_pcap[(d, OUTCOMES[fate])] += 1
    lost_trace: Counter = Counter()
    for d, outcome in zip(tr.direction.tolist(), tr.outcome_names.tolist(), strict=True):
        if outcome != "delivered":
            lost_trace[(d, outcome)] += 1
    assert lost_pcap == lost_trace and sum(lost_trace.values()) > 0
    assert {k[1] for k in lost_trace} >= {"queue", "retries"}  # the capture shows both kinds of drop
    for i in range(len(tr)):  # attempts and powers, packet by packet
        rows = per_packet[(int(tr.direction[i]), int(tr.seq[i]) & 0xFFFFFFFF)]
        n = int(tr.attempts[i])
        assert [r[0] for r in rows] == (list(range(1, n + 1)) if n else [0])
        rx, _ = tr.powers(i)
        got = np.array([r[4] for r in rows if r[0] > 0], dtype=np.float32)
        assert np.array_equal(got, rx.astype(np.float32), equal_nan=True)


def test_scapy_reads_it_too(capture):
    scapy_all = pytest.importorskip("scapy.all")
    _, p = capture
    pkts = scapy_all.rdpcap(str(p))
    assert len(pkts) == len(read_pcap(p))
    first = bytes(pkts[0])
    assert len(first) == PSEUDO_HEADER.size + SIZE_B and first[PSEUDO_HEADER.size:][:2] == b"TE"


def test_our_reader_and_the_channel_summary_agree(capture, tmp_path, capsys):
    tr, p = capture
    frames = read_pcap(p)
    delivered = [f for f in frames if f["delivered"]]
    assert len(delivered) == int((tr.outcome_names == "delivered").sum())
    by_key = {(int(d), int(s) & 0xFFFFFFFF): float(t) for d, s, t in
              zip(tr.direction, tr.seq, tr.t_deliver_s, strict=True) if np.isfinite(t)}
    for f in delivered:
        assert f["t_ns"] == round(by_key[(f["direction"], f["seq"])] * 1e9)
    out = tmp_path / "b.pcap"
    assert main(["channel", "burst", "--duration", "0.2", "--pcap", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["pcap_frames"] == len(read_pcap(out)) == sum(d["offered"] for d in s["directions"].values())
    assert struct.unpack_from("<I", out.read_bytes(), 20)[0] == LINKTYPE_USER0


@pytest.mark.skipif(shutil.which("tshark") is None, reason="tshark not installed")
def test_the_wireshark_dissector_decodes_both_layers(capture):
    tr, p = capture
    r = subprocess.run(["tshark", "-X", f"lua_script:{LUA}", "-r", str(p), "-T", "fields", "-e", "teleop.fate",
                        "-e", "teleop.attempt", "-e", "teleop_wire.seq", "-Y", "teleop.last == 1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = [ln.split("\t") for ln in r.stdout.splitlines() if ln.strip()]
    assert len(rows) == len(tr)
    assert sum(int(f) != 0 for f, _, _ in rows) == int((tr.outcome_names != "delivered").sum())
