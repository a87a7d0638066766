"""External roles: `teleop run --external slave` with the stdlib slave in tools/, and the handshake."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from common.records import read_columns_csv
from common.wire import WIRE_VERSION
from netem.trace import read_trace
from testbed.external_session import _External, external_run_line
from testbed.scenario import load_scenario
from testbed.twin import build_cores, run_cores

ROOT = Path(__file__).resolve().parents[1]


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_with_outside(role: str, seed: int, tmp_path: Path, port_overrides: list[str], more: tuple[str, ...] = ()):
    """`teleop run S3 --external ROLE` with tools/external_<role>.py, started as a user would start it
    (a plain interpreter, no project on its path). Checks the run completed with 3000 datagrams from
    the outside process, all of the run's payload_B and none refused at the netem, and that its
    packet fates are the twin's frame for frame (the netem decides them by seq and intended tick).
    Returns the summary, the twin's cores and its fate arrays."""
    ext_port = free_tcp_port()
    overrides = [*port_overrides, *more, f"realtime.external_port={ext_port}"]
    cmd = [sys.executable, "-m", "teleop", "run", "S3", "--external", role, "--duration", "3", "--seed", str(seed),
           "--out", str(tmp_path), "--quiet", "--json", *sum((["--set", o] for o in overrides), [])]
    run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    ext = subprocess.run([sys.executable, "-I", str(ROOT / "tools" / f"external_{role}.py"), "--port", str(ext_port),
                          "--wait", "60"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    out, err = run.communicate(timeout=120)
    assert run.returncode == 0, err
    assert ext.returncode == 0, ext.stderr
    s = json.loads(out)
    assert s["complete"], s.get("validity")
    assert s["external"]["role"] == role and s["external"]["datagrams"] == 3000
    scn = load_scenario("S3", overrides, seed, 3.0)
    netem = json.loads((tmp_path / "netem.json").read_text())
    assert netem["datagram_B"] == scn.traffic.payload_B
    assert not [k for k in netem["counters"] if k.startswith("bad_")], netem["counters"]  # none refused
    # and the outside role, which takes only datagrams of RUN's payload_B, took every one the netem released to it
    words = ext.stderr.strip().splitlines()[-1].split(":", 1)[1].split()
    counts = dict(zip(words[::2], map(int, words[1::2]), strict=True))
    to_it = "m2s" if role == "slave" else "s2m"
    assert counts["refused"] == 0 and counts["received"] == netem["directions"][to_it]["delivered"] > 2000, counts
    cores = build_cores(scn, seed, record=False, record_fates=True)
    run_cores(cores, scn.duration_s)
    twin = cores.channel.fates.to_arrays()  # type: ignore[attr-defined]
    wall = read_trace(tmp_path / "fates.npz")
    for d in (0, 1):
        tw, wl = twin["direction"] == d, wall.direction == d
        assert wl.sum() == tw.sum() == 3000
        np.testing.assert_array_equal(wall.seq[wl], twin["seq"][tw])
        np.testing.assert_array_equal(wall.outcome[wl], twin["outcome"][tw])
        np.testing.assert_array_equal(wall.t_deliver_s[wl], twin["t_deliver_s"][tw])
    return s, cores, twin


def test_an_outside_slave_written_from_the_wire_doc_gets_the_twins_fates_and_a_complete_summary(
        tmp_path, port_overrides):
    s, cores, twin = run_with_outside("slave", 4, tmp_path, port_overrides)
    assert s["external"]["missing_seqs"] == 0
    assert json.loads((tmp_path / "slave.json").read_text())["external"] is True
    for d, label in ((0, "m2s"), (1, "s2m")):
        tw = twin["direction"] == d
        lost = int((twin["outcome"][tw] != 0).sum())
        assert 0 < lost < 3000  # S3 loses ~16 %: the comparison is not vacuous
        # and so is the loss the summary reports: every frame the channel delivered was received
        twin_loss = cores.channel.stats[d].loss_ratio  # type: ignore[attr-defined]
        assert s["packets"][label]["modelled"] == pytest.approx(twin_loss, abs=1e-12)
        assert s["loss"][label] == pytest.approx(twin_loss, abs=1e-12)
        assert s["packets"][label]["unexplained"] == 0

    # The external slave's data enter the summary as its own: slave.csv is what the netem recorded.
    rec = read_columns_csv(tmp_path / "netem_in_s2m.csv")
    sl = read_columns_csv(tmp_path / "slave.csv")
    np.testing.assert_array_equal(sl["xs_m"], rec["xs_m"])
    assert np.ptp(sl["xs_m"]) > 1e-3  # the outside actuator followed the operator
    assert "indices" in s and s["reference"]["available"]
    # The reference replays the outside slave against the testbed's master: with no host-late packet
    # the two masters saw the same packets at the same ticks, and the indices agree to the traces'
    # 9 digits (1e-9 m on x ~ 0.3 m is 1e-6 mm of MMO_x).
    if s["host_late"]["s2m"]["packets"] == 0:
        wall, ref = s["indices"], s["reference"]["indices"]
        for k in ("ise_x", "iae_x", "ise_F", "iae_F", "mmo_F"):
            assert wall[k] == pytest.approx(ref[k], rel=1e-6), k
        assert wall["mmo_x"] == pytest.approx(ref["mmo_x"], abs=2e-6)


def _client(port: int, hello: str, replies: list[str], ready: bool = True) -> None:
    with socket.create_connection(("127.0.0.1", port), timeout=10) as c:
        fh = c.makefile("rw", newline="\n")
        fh.write(hello + "\n")
        fh.flush()
        replies.append(fh.readline().strip())
        if ready and replies[-1].startswith("RUN"):
            fh.write("READY\n")
            fh.flush()
            replies.append(fh.readline().strip())


def test_the_handshake_refuses_a_wrong_hello_and_hands_the_right_one_its_run_and_epoch():
    port = free_tcp_port()
    scn = load_scenario("S3", ["realtime.external=slave", f"realtime.external_port={port}", "traffic.rate_hz=5000"])
    ext = _External(scn, lambda msg: None)
    got: dict[str, list[str]] = {"wrong": [], "right": []}
    from testbed.realtime import _Stop

    waiter = threading.Thread(target=ext.wait_ready, args=({}, _Stop()))
    waiter.start()
    _client(port, f"HELLO master {WIRE_VERSION}", got["wrong"])
    _client(port, "HELLO slave 2", got["wrong"])  # a version-2 peer would send 48-byte datagrams
    t = threading.Thread(target=_client, args=(port, f"HELLO slave {WIRE_VERSION}", got["right"]))
    t.start()
    waiter.join(timeout=20)
    ext.start(123456789)
    t.join(timeout=10)
    ext.close(False)
    assert got["wrong"][0].startswith(f"ERROR expected HELLO slave {WIRE_VERSION}")
    assert got["wrong"][1].startswith("ERROR")
    run_line, start = got["right"]
    words = dict(w.split("=", 1) for w in run_line.split()[1:])
    assert run_line == external_run_line(scn, "slave")
    # the floats round-trip: t0_s + k * period_s are the testbed's own tick instants
    assert float(words["period_s"]) == scn.traffic.period_s == 2e-4
    assert float(words["t0_s"]) == scn.traffic.slave_t0_s
    assert int(words["port"]) == scn.realtime.slave_port and int(words["netem_port"]) == scn.realtime.netem_slave_port
    assert int(words["payload_B"]) == scn.traffic.payload_B == 50  # every state datagram's length
    assert start == "START 123456789"


def test_external_settings_are_checked():
    from common.errors import TeleopError

    with pytest.raises(TeleopError, match="expected none, master or slave"):
        load_scenario("S3", ["realtime.external=actuator"])


def test_an_external_master_cannot_take_the_device(capsys):
    from teleop.cli import main

    assert main(["run", "omni", "--external", "master", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "realtime.external" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("payload_B", [50, 200])
def test_an_outside_master_gets_the_twins_fates_and_a_complete_summary(tmp_path, port_overrides, payload_B):
    """`--external master` with the stdlib master in tools/: the netem decides fates by seq and
    intended tick, so they are the twin's; the testbed renders the master's force (Eq. 16). At a
    packet size other than the default too: the outside master learns it from RUN and pads."""
    s, cores, _twin = run_with_outside("master", 5, tmp_path, port_overrides, (f"traffic.payload_B={payload_B}",))
    for d, label in ((0, "m2s"), (1, "s2m")):
        assert s["loss"][label] == pytest.approx(cores.channel.stats[d].loss_ratio, abs=1e-12)  # type: ignore[attr-defined]
    m = read_columns_csv(tmp_path / "master.csv")
    assert np.ptp(m["xm_m"]) > 0.03  # the outside operator's stroke, as the netem recorded it
    assert "indices" in s and s["reference"]["available"]
