"""``teleop survey`` over a real link: the project's own netem relaying between the two sides.

The netem (a known model, ``burst``) records every frame's fate; the survey, which knows nothing of
it, must find the very same fates packet for packet, and a clock offset that is truly 0 (one
host, one CLOCK_MONOTONIC) within 50 us. The loopback version runs in the fast suite; the
network-namespace one (two namespaces and a veth pair the test makes and removes) is slow.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from netem.link_trace import load_link_trace
from netem.trace import read_trace

ROOT = Path(__file__).resolve().parents[1]
NETEM = ["channel.model=burst", "channel.burst.p_gb=0.05", "channel.burst.p_bg=0.25", "channel.delay_s=0.002"]
DURATION_S = 2.0


def _popen(cmd, prefix=(), **kw):
    return subprocess.Popen([*prefix, *cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            **kw)


def _reap(p) -> str:
    """Stop ``p`` if it still runs, close its pipes; its stderr."""
    if p.poll() is None:
        p.kill()
    return p.communicate()[1]


def _wait_ready(p, what):
    line = p.stdout.readline()  # a netem started on its own says it runs with its first STAT line
    assert line.startswith(("READY", "STAT")), f"{what}: {line!r} {p.stderr.read() if p.poll() is not None else ''}"


def _survey_through_netem(tmp_path, ports):
    """(netem fates, survey dir, survey summary): client -> netem -> listener and back, on 127.0.0.1."""
    mp, nmp, nsp, sp = ports
    sets = [f"realtime.master_port={mp}", f"realtime.netem_master_port={nmp}", f"realtime.netem_slave_port={nsp}",
            f"realtime.slave_port={sp}", *NETEM]
    run_dir = tmp_path / "netem"
    netem = _popen([sys.executable, "-m", "netem", "S3", "--duration", "6", "--run-dir", str(run_dir),
                    *[a for s in sets for a in ("--set", s)]])
    listener = _popen([sys.executable, "-m", "teleop", "survey", "--listen", "--port", str(sp),
                       "--data-to", f"127.0.0.1:{nsp}"])
    try:
        _wait_ready(netem, "netem")
        _wait_ready(listener, "listener")
        out = tmp_path / "survey"
        client = subprocess.run([sys.executable, "-m", "teleop", "survey", "127.0.0.1", "S3", "--port", str(sp),
                                 "--data-port", str(mp), "--data-to", f"127.0.0.1:{nmp}", "--duration",
                                 str(DURATION_S), "--out", str(out), "--json"],
                                capture_output=True, text=True, cwd=ROOT, timeout=60)
        assert client.returncode == 0, client.stderr
        assert listener.wait(timeout=20) == 0
        netem.wait(timeout=30)
    finally:
        for p in (netem, listener):
            _reap(p)
    return read_trace(run_dir / "fates.npz"), out, json.loads(client.stdout)


def _check_same_fates(netem, out, summary):
    link = load_link_trace(str(out))
    assert link.kind == "survey"
    for d in (0, 1):
        m = netem.direction == d
        seq, delivered = netem.seq[m], netem.outcome[m] == 0
        mine = link.dirs[d]
        n = len(seq)
        assert n == 2000 and len(mine) == n
        # packet for packet: delivered exactly where the netem delivered
        assert np.array_equal(mine.outcome[seq] == 0, delivered)
        # each survey delay is the netem's 2 ms plus what the host adds (loopback, relaying, scheduling:
        # not bounded here, tests do not assert on timing), never less than 2 ms beyond the clock's error
        dly = mine.t_recv_s[seq[delivered]] - mine.t_send_s[seq[delivered]]
        assert np.all(dly > 0.002 - 50e-6)
        assert 0.05 < 1 - delivered.mean() < 0.3  # burst's 1/6 stationary loss: there is something to find
    c = summary["clock"]
    assert abs(c["offset_before_us"]) < 50 and abs(c["offset_after_us"]) < 50  # truly 0 on one host
    assert summary["complete"]


def test_a_loopback_survey_through_the_netem_finds_its_fates_packet_for_packet(tmp_path, testbed_ports):
    netem, out, summary = _survey_through_netem(tmp_path, testbed_ports)
    _check_same_fates(netem, out, summary)


def test_a_survey_onto_an_existing_directory_is_refused(tmp_path):
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "fates.npz").write_text("x")
    r = subprocess.run([sys.executable, "-m", "teleop", "survey", "127.0.0.1", "--port", "1", "--out",
                        str(tmp_path / "old")], capture_output=True, text=True, cwd=ROOT, timeout=30)
    assert r.returncode == 2 and "not empty" in r.stderr and r.stderr.count("\n") == 1


def test_a_survey_whose_peer_vanishes_keeps_what_it_recorded_and_says_so(tmp_path):
    from conftest import free_udp_ports

    (port,) = free_udp_ports(1)
    listener = _popen([sys.executable, "-m", "teleop", "survey", "--listen", "--port", str(port)])
    try:
        _wait_ready(listener, "listener")
        client = _popen([sys.executable, "-m", "teleop", "survey", "127.0.0.1", "--port", str(port),
                         "--duration", "3", "--out", str(tmp_path / "s")])
        time.sleep(1.5)  # noqa: the peer must vanish mid-way: a kill in the traffic, not a timing assertion
        listener.kill()
        _, err = client.communicate(timeout=30)
    finally:
        _reap(listener)
    assert client.returncode == 1 and "vanished" in err
    s = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert not s["complete"] and "vanished" in s
    assert s["directions"]["s2m"]["delivered"] > 0  # what this side received is kept
    assert "m2s" not in s["directions"]  # the listener's record never came: not made up


def _netns_available() -> bool:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return False
    r = subprocess.run(["ip", "netns", "list"], capture_output=True)
    return r.returncode == 0


@pytest.mark.slow
@pytest.mark.skipif(not _netns_available(), reason="ip netns is not available (needs root and iproute2)")
def test_a_survey_between_two_network_namespaces_over_a_veth_pair(tmp_path):
    """Two namespaces the test makes (and removes) joined by a veth pair. The netem binds loopback
    only (realtime.host), so here the survey runs straight over the veth: every packet delivered,
    both ways, and the offset of one host's clock estimated within 50 us of 0."""
    tag = f"tsv{os.getpid() % 100000}"
    a, b = f"{tag}a", f"{tag}b"
    cmds = [["ip", "netns", "add", a], ["ip", "netns", "add", b],
            ["ip", "link", "add", f"{tag}x", "type", "veth", "peer", "name", f"{tag}y"],
            ["ip", "link", "set", f"{tag}x", "netns", a], ["ip", "link", "set", f"{tag}y", "netns", b],
            ["ip", "-n", a, "addr", "add", "10.77.0.1/24", "dev", f"{tag}x"],
            ["ip", "-n", b, "addr", "add", "10.77.0.2/24", "dev", f"{tag}y"],
            ["ip", "-n", a, "link", "set", f"{tag}x", "up"], ["ip", "-n", b, "link", "set", f"{tag}y", "up"]]
    try:
        for c in cmds:
            r = subprocess.run(c, capture_output=True, text=True)
            if r.returncode != 0:
                pytest.skip(f"cannot make the namespaces: {' '.join(c)}: {r.stderr.strip()}")
        listener = _popen(["ip", "netns", "exec", b, sys.executable, "-m", "teleop", "survey", "--listen",
                           "--port", "47415"])
        try:
            _wait_ready(listener, "listener")
            out = tmp_path / "survey"
            client = subprocess.run(["ip", "netns", "exec", a, sys.executable, "-m", "teleop", "survey", "10.77.0.2",
                                     "S3", "--port", "47415", "--duration", str(DURATION_S), "--out", str(out),
                                     "--json"], capture_output=True, text=True, cwd=ROOT, timeout=60)
            assert client.returncode == 0, client.stderr
            assert listener.wait(timeout=20) == 0
        finally:
            _reap(listener)
        s = json.loads(client.stdout)
        assert s["complete"] and abs(s["clock"]["offset_before_us"]) < 50 and abs(s["clock"]["offset_after_us"]) < 50
        link = load_link_trace(str(out))
        for d in (0, 1):
            assert len(link.dirs[d]) == 2000 and np.all(link.dirs[d].outcome == 0)
    finally:
        subprocess.run(["ip", "netns", "del", a], capture_output=True)
        subprocess.run(["ip", "netns", "del", b], capture_output=True)
