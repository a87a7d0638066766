"""Bad input on every UDP port of the real processes, on 127.0.0.1, for a bounded time.

The fuzzer takes the place of the processes' peers (so its datagrams come from the addresses they
trust) and mixes valid traffic with every kind of bad datagram; afterwards each process must have
exited cleanly, counted each kind, and kept non-finite or absurd values away from the plant.
"""

from __future__ import annotations

import json
import math
import random
import socket
import struct
import subprocess
import sys
import time

import numpy as np

from common.messages import MasterState, SlaveState
from common.records import read_columns_csv
from common.wire import encode_master, encode_slave

RUN_S = 2.5
SIZE_B = 50  # S3's traffic.payload_B: the length of every state datagram of the run (common/wire.py)


def _bad_datagrams(good: bytes, rng: random.Random) -> list[tuple[str, bytes]]:
    return [
        ("short", good[: rng.randrange(0, len(good))]),
        ("oversized", good + bytes(rng.randrange(1, 1400))),
        ("magic", b"XX" + good[2:]),
        ("version", good[:2] + bytes([rng.choice([0, 1, 9, 255])]) + good[3:]),
        ("type", good[:3] + bytes([rng.choice([0, 3, 77])]) + good[4:]),
        ("nonfinite", good[:32] + struct.pack("<d", rng.choice([math.nan, math.inf, -math.inf])) + good[40:]),
        ("range", good[:40] + struct.pack("<d", rng.choice([1e30, -1e12])) + good[48:]),
        ("random", bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))),
    ]


def _spawn(role: str, run_dir, overrides: list[str]) -> subprocess.Popen:
    """The role as the orchestrator starts it: it says READY once bound and warm, and runs from the
    epoch it is given (`_start`), so a loaded host's slow start-up costs no part of the run."""
    args = [sys.executable, "-m", role, "S3", "--duration", str(RUN_S), "--run-dir", str(run_dir), "--orchestrated"]
    for o in overrides:
        args += ["--set", o]
    proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()  # blocks until READY (or EOF if the process failed)
    assert line.startswith("READY"), (line, proc.stderr.read() if proc.stderr else "")
    return proc


def _start(*procs: subprocess.Popen) -> None:
    t0_ns = time.monotonic_ns() + 50_000_000
    for p in procs:
        assert p.stdin is not None
        p.stdin.write(f"START {t0_ns}\n")
        p.stdin.flush()
    time.sleep(0.05)  # until the epoch: the processes ignore datagrams before it


def _finish(proc: subprocess.Popen) -> str:
    """Wait for the end of the run; stdout carries STAT lines, drained so the child never blocks."""
    out, err = proc.communicate(timeout=30)
    return err


def _wait_until_forwarding(master: socket.socket, slave: socket.socket, netem_port: int) -> int:
    """Send valid master packets until one comes out at the slave side; return how many were sent."""
    deadline = time.monotonic() + 15
    n = 0
    while time.monotonic() < deadline:
        n += 1
        master.sendto(encode_master(MasterState(0, 0.0, 0.3, 0.0), 0, SIZE_B), ("127.0.0.1", netem_port))
        time.sleep(0.01)
        try:
            slave.recv(2048)
            return n
        except BlockingIOError:
            continue
    raise AssertionError("the netem never started forwarding")


def _udp(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.setblocking(False)
    return s


def test_netem_counts_every_bad_datagram_and_forwards_only_the_good(tmp_path, port_overrides, testbed_ports):
    overrides, (pm, pnm, pns, ps) = [*port_overrides, "channel.model=ideal"], testbed_ports
    proc = _spawn("netem", tmp_path, overrides)
    _start(proc)
    master, slave, stranger = _udp(pm), _udp(ps), _udp(0)
    rng = random.Random(7)
    sent_bad: dict[str, int] = {}
    good_sent = {"m2s": 0, "s2m": 0}
    got = {"m2s": 0, "s2m": 0}
    t_end = time.monotonic() + RUN_S
    seq = 0
    probes = _wait_until_forwarding(master, slave, pnm)  # the netem is up and relaying
    t_end = time.monotonic() + RUN_S - 0.8
    while time.monotonic() < t_end:
        seq += 1
        gm = encode_master(MasterState(seq, 0.0, 0.3, 0.0), time.monotonic_ns(), SIZE_B)
        gs = encode_slave(SlaveState(seq, 0.0, 0.3, 10.0), time.monotonic_ns(), SIZE_B)
        master.sendto(gm, ("127.0.0.1", pnm))
        slave.sendto(gs, ("127.0.0.1", pns))
        good_sent["m2s"] += 1
        good_sent["s2m"] += 1
        for kind, data in _bad_datagrams(gm, rng):
            master.sendto(data, ("127.0.0.1", pnm))
            sent_bad[kind] = sent_bad.get(kind, 0) + 1
        slave.sendto(gm, ("127.0.0.1", pns))  # a master message arriving on the slave side
        stranger.sendto(gm, ("127.0.0.1", pnm))  # a valid datagram from an unconfigured address
        for sock, d in ((slave, "m2s"), (master, "s2m")):
            try:
                while True:
                    sock.recv(2048)
                    got[d] += 1
            except BlockingIOError:
                pass
        time.sleep(0.002)
    err = _finish(proc)
    for s in (master, slave, stranger):
        s.close()
    assert proc.returncode == 0, err
    c = json.loads((tmp_path / "netem.json").read_text())["counters"]
    assert c["foreign_m2s"] == seq  # strangers are counted, never forwarded
    assert c["bad_type_s2m"] == seq  # a master message on the slave's port
    # The netem decodes and checks payloads as the receivers do (issue 13): a NaN or absurd payload
    # is refused here, and so is every probe after the first (all seq 0: replays).
    passes = good_sent["m2s"]
    assert c["received_m2s"] == passes + 1 and c["received_s2m"] == good_sent["s2m"]
    assert c.get("bad_replay_m2s", 0) == probes - 1
    refused = sum(v for k, v in c.items() if k.startswith("bad_") and k.endswith("_m2s"))
    assert refused == sum(sent_bad.values()) + probes - 1
    for kind in ("oversized", "magic", "version", "type"):
        assert c[f"bad_{kind}_m2s"] >= sent_bad[kind]
    assert got["m2s"] >= passes - 5 and got["s2m"] >= good_sent["s2m"] - 5


def test_master_and_slave_survive_garbage_replays_and_absurd_values(tmp_path, port_overrides, testbed_ports):
    overrides, (pm, pnm, pns, ps) = [*port_overrides, "channel.model=ideal"], testbed_ports
    pmaster = _spawn("master", tmp_path, overrides)
    pslave = _spawn("slave", tmp_path, overrides)
    _start(pmaster, pslave)
    # The fuzzer is the netem: relay the real traffic, and inject bad datagrams both ways.
    nm, ns = _udp(pnm), _udp(pns)
    rng = random.Random(11)
    injected = 0
    replayed = 0
    relayed = {ps: 0, pm: 0}  # genuine datagrams handed on, per destination port
    history: list[bytes] = []
    t_end = time.monotonic() + RUN_S + 0.5
    while time.monotonic() < t_end:
        for src, dst, port in ((nm, ns, ps), (ns, nm, pm)):
            try:
                while True:
                    data = src.recv(2048)
                    dst.sendto(data, ("127.0.0.1", port))
                    relayed[port] += 1
                    if port == ps:
                        history.append(data)
            except BlockingIOError:
                pass
        if history and rng.random() < 0.5:
            template = history[-1]
            for _kind, data in _bad_datagrams(template, rng):
                ns.sendto(data, ("127.0.0.1", ps))
                nm.sendto(data, ("127.0.0.1", pm))
                injected += 2
            ns.sendto(history[rng.randrange(len(history))], ("127.0.0.1", ps))  # a replayed command
            replayed += 1
        time.sleep(0.001)
    for p in (pmaster, pslave):
        err = _finish(p)
        assert p.returncode == 0, err
    nm.close()
    ns.close()
    cs = json.loads((tmp_path / "slave.json").read_text())["counters"]
    cm = json.loads((tmp_path / "master.json").read_text())["counters"]
    # The loop kept working: every genuine datagram relayed while the far end ran was taken (the
    # relay goes on a little after the processes stop, and replays are refused, hence the margin).
    assert relayed[ps] > 100 and relayed[pm] > 100
    assert cs.get("received", 0) >= 0.8 * relayed[ps] and cm.get("received", 0) >= 0.8 * relayed[pm]
    assert cs.get("stale", 0) >= replayed // 2  # replays refused by sequence number
    # Every injected datagram that arrived while the slave ran was refused and counted (the fuzzer
    # goes on a little after the slave has stopped, hence the margin).
    assert sum(v for k, v in cs.items() if k.startswith("bad_")) + cs.get("stale", 0) >= 0.8 * injected / 2
    for kind in ("nonfinite", "range", "short", "magic", "version"):
        assert cs.get(f"bad_{kind}", 0) > 0 and cm.get(f"bad_{kind}", 0) > 0
    s = read_columns_csv(tmp_path / "slave.csv")
    assert np.all(np.isfinite(s["xm_rx_m"])) and np.all(np.abs(s["xm_rx_m"]) < 100)
    assert np.all(np.isfinite(s["u_V"])) and np.all(np.isfinite(s["xs_m"]))
