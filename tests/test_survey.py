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


LOOPBACK = {"netem": [], "listener": [], "client": [], "netem_args": [], "to_master": "127.0.0.1",
            "to_slave": "127.0.0.1", "listener_host": "127.0.0.1", "distance": ["--distance-m", "30"]}


def _survey_through_netem(tmp_path, ports, where=LOOPBACK):
    """(netem fates, survey dir, survey summary): client -> netem -> listener and back; ``where``
    each process runs (its command's prefix) and the addresses between them (127.0.0.1 by default)."""
    mp, nmp, nsp, sp = ports
    sets = [f"realtime.master_port={mp}", f"realtime.netem_master_port={nmp}", f"realtime.netem_slave_port={nsp}",
            f"realtime.slave_port={sp}", *NETEM]
    run_dir = tmp_path / "netem"
    netem = _popen([sys.executable, "-m", "netem", "S3", "--duration", "6", "--run-dir", str(run_dir),
                    *where["netem_args"], *[a for s in sets for a in ("--set", s)]], prefix=where["netem"])
    listener = _popen([sys.executable, "-m", "teleop", "survey", "--listen", "--port", str(sp),
                       "--data-to", f"{where['to_slave']}:{nsp}"], prefix=where["listener"])
    try:
        _wait_ready(netem, "netem")
        _wait_ready(listener, "listener")
        out = tmp_path / "survey"
        client = subprocess.run([*where["client"], sys.executable, "-m", "teleop", "survey", where["listener_host"],
                                 "S3", "--port", str(sp), "--data-port", str(mp), "--data-to",
                                 f"{where['to_master']}:{nmp}", *where["distance"], "--duration", str(DURATION_S),
                                 "--out", str(out), "--json"],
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
    assert summary["measurements"][0]["d_m"] == 30 and "error" in summary["fit"]  # one distance: no n, sigma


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
        # the peer must vanish mid-way: killed once it says its traffic is under way
        while "under way" not in (line := listener.stdout.readline()):
            assert line, f"the listener stopped: {listener.stderr.read()}"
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


class Namespaces:
    """Three network namespaces the test makes and removes: A (10.77.1.1) - N (10.77.1.2, 10.77.2.2)
    - B (10.77.2.1), two veth pairs, N forwarding between them (the survey's TCP control link); the
    data goes to the netem in N, which relays it. Traffic only between them."""

    def __init__(self) -> None:
        tag = f"tsv{os.getpid() % 100000}"
        self.a, self.n, self.b = f"{tag}a", f"{tag}n", f"{tag}b"
        self.made: list[str] = []

    def make(self) -> None:
        a, n, b = self.a, self.n, self.b
        cmds = [["ip", "link", "add", f"{a}0", "type", "veth", "peer", "name", f"{n}1"],
                ["ip", "link", "add", f"{b}0", "type", "veth", "peer", "name", f"{n}2"],
                ["ip", "link", "set", f"{a}0", "netns", a], ["ip", "link", "set", f"{n}1", "netns", n],
                ["ip", "link", "set", f"{n}2", "netns", n], ["ip", "link", "set", f"{b}0", "netns", b],
                ["ip", "-n", a, "addr", "add", "10.77.1.1/24", "dev", f"{a}0"],
                ["ip", "-n", n, "addr", "add", "10.77.1.2/24", "dev", f"{n}1"],
                ["ip", "-n", n, "addr", "add", "10.77.2.2/24", "dev", f"{n}2"],
                ["ip", "-n", b, "addr", "add", "10.77.2.1/24", "dev", f"{b}0"],
                *[["ip", "-n", ns, "link", "set", dev, "up"]
                  for ns, dev in ((a, "lo"), (n, "lo"), (b, "lo"), (a, f"{a}0"), (n, f"{n}1"), (n, f"{n}2"),
                                  (b, f"{b}0"))],
                ["ip", "-n", a, "route", "add", "10.77.2.0/24", "via", "10.77.1.2"],
                ["ip", "-n", b, "route", "add", "10.77.1.0/24", "via", "10.77.2.2"],
                ["ip", "netns", "exec", n, "sysctl", "-qw", "net.ipv4.ip_forward=1"]]
        for ns in (a, n, b):
            self._run(["ip", "netns", "add", ns])
            self.made.append(ns)
        for c in cmds:
            self._run(c)

    @staticmethod
    def _run(c: list[str]) -> None:
        r = subprocess.run(c, capture_output=True, text=True)
        if r.returncode != 0:
            pytest.skip(f"cannot make the namespaces: {' '.join(c)}: {r.stderr.strip()}")

    def remove(self) -> None:
        for ns in self.made:  # removing a namespace removes its end of each veth pair, and so the pair
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)

    def exec(self, ns: str) -> list[str]:
        return ["ip", "netns", "exec", ns]


@pytest.mark.slow
@pytest.mark.skipif(not _netns_available(), reason="ip netns is not available (needs root and iproute2)")
def test_a_survey_across_network_namespaces_through_the_netem_finds_its_fates_packet_for_packet(tmp_path):
    """Survey A in one namespace, the project's netem (burst) in a second with a veth to each side
    (``--bind 0.0.0.0 --master-host A --slave-host B``), survey B in a third: the survey's fates
    equal the netem's recorded ones packet for packet both ways, and the clock offset (truly 0: one
    kernel, one CLOCK_MONOTONIC) is estimated within 50 us."""
    mp, nmp, nsp, sp = 47401, 47402, 47403, 47404  # fresh namespaces: nobody else holds them
    ns = Namespaces()
    try:
        ns.make()
        where = {"netem": ns.exec(ns.n), "listener": ns.exec(ns.b), "client": ns.exec(ns.a),
                 "netem_args": ["--bind", "0.0.0.0", "--master-host", "10.77.1.1", "--slave-host", "10.77.2.1"],
                 "to_master": "10.77.1.2", "to_slave": "10.77.2.2", "listener_host": "10.77.2.1", "distance": []}
        _check_same_fates(*_survey_through_netem(tmp_path, (mp, nmp, nsp, sp), where))
    finally:
        ns.remove()


def test_the_survey_summary_fits_n_and_sigma_where_its_distances_move_the_loss(tmp_path):
    """A survey's measurements.csv (loss per distance of its schedule) fitted as `teleop fit` fits
    it: the fates here are the phy model's (Eq. 5, S3's radio) along the same distance schedule, in
    virtual time, so n and sigma must come out near the model's."""
    from netem.channel_sim import run_channel
    from netem.propagation import distance_for_loss
    from teleop.cmd_survey import survey_fit
    from testbed.scenario import load_scenario
    from testbed.survey import measurements

    base = load_scenario("S3")
    r = base.channel.radio
    near, far = (distance_for_loss(p, r.pt_mW, r.gt_dBi, r.gr_dBi, r.freq_Hz, r.L, r.d0_m, r.n, r.pmin_dBm,
                                   r.sigma_dB) for p in (0.05, 0.95))
    walk = [(0.0, round(near, 3)), (20.0, round(far, 3))]  # --distance-m 0:NEAR,20:FAR
    scn = load_scenario("S3", ["channel.model=phy", f"channel.schedule.radio.d_m={[list(p) for p in walk]!r}"],
                        duration_s=20.0)
    cols = run_channel(scn.channel, scn.traffic, 3, 20.0).model.fates.to_arrays()
    path = tmp_path / "measurements.csv"
    path.write_text("d_m,sent,received\n" + "".join(f"{d:g},{s},{k}\n" for d, s, k in measurements(cols, walk)))
    fit = survey_fit(path, r)
    assert fit["points"] > 1000 and fit["held_fixed"] == "pr0_dBm"
    for name, true in (("n", r.n), ("sigma_dB", r.sigma_dB)):
        est, se = fit[name]["estimate"], fit[name]["se"]
        assert abs(est - true) < 4 * se and se < 0.1 * true, (name, est, se, true)
