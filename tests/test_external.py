"""External roles: `teleop run --external slave` with the stdlib slave in tools/, and the handshake."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import threading
import time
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


def outside_run(role: str, seed: int, tmp_path: Path, port_overrides: list[str], more: tuple[str, ...] = (),
                tool_args: tuple[str, ...] = (), watch_epoch: list | None = None):
    """`teleop run S3 --external ROLE --duration 3` with tools/external_<role>.py (``tool_args``: its
    faults), started as a user would start it (a plain interpreter, no project on its path); both
    exit 0. Returns the summary, the tool's process and the run's overrides. ``watch_epoch``: gets
    (epoch.json, monotonic ns when first seen) from a thread that polls the run directory."""
    ext_port = free_tcp_port()
    overrides = [*port_overrides, *more, f"realtime.external_port={ext_port}"]
    cmd = [sys.executable, "-m", "teleop", "run", "S3", "--external", role, "--duration", "3", "--seed", str(seed),
           "--out", str(tmp_path), "--quiet", "--json", *sum((["--set", o] for o in overrides), [])]
    run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    watcher = None
    if watch_epoch is not None:
        def watch() -> None:
            while run.poll() is None:
                try:
                    watch_epoch.append((json.loads((tmp_path / "epoch.json").read_text()), time.monotonic_ns()))
                    return
                except (OSError, ValueError):
                    time.sleep(0.02)
        watcher = threading.Thread(target=watch)
        watcher.start()
    ext = subprocess.run([sys.executable, "-I", str(ROOT / "tools" / f"external_{role}.py"), "--port", str(ext_port),
                          "--wait", "60", *tool_args], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    out, err = run.communicate(timeout=120)
    if watcher is not None:
        watcher.join(timeout=10)
    assert run.returncode == 0, err
    assert ext.returncode == 0, ext.stderr
    return json.loads(out), ext, overrides


def run_with_outside(role: str, seed: int, tmp_path: Path, port_overrides: list[str], more: tuple[str, ...] = ()):
    """`teleop run S3 --external ROLE` with tools/external_<role>.py, started as a user would start it
    (a plain interpreter, no project on its path). Checks the run completed with 3000 datagrams from
    the outside process, all of the run's payload_B and none refused at the netem, and that its
    packet fates are the twin's frame for frame (the netem decides them by seq and intended tick).
    Returns the summary, the twin's cores and its fate arrays."""
    s, ext, overrides = outside_run(role, seed, tmp_path, port_overrides, more)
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


@pytest.mark.parametrize("payload_B", [50, pytest.param(200, marks=pytest.mark.slow)])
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


def test_the_run_line_tells_both_roles_the_runs_own_limits_per_field_and_where_the_slave_starts():
    """An outside process cannot learn the run's limits (far tighter than the generic 100 m / 1 km/s /
    10 MN) but from RUN: one JSON word, per payload field, from WireLimits.fields (issue 27)."""
    from testbed.nodes import wire_limits

    for role in ("slave", "master"):
        scn = load_scenario("S3", [f"realtime.external={role}"])
        words = dict(w.split("=", 1) for w in external_run_line(scn, role).split()[1:])
        limits = json.loads(words["limits"])
        assert limits == wire_limits(scn).fields()
        assert set(limits) == {"xm_m", "vm_m_per_s", "xs_m", "fs_N"} and limits["xs_m"] < 100.0
        assert float(words["x0_m"]) == scn.plant.x0_m  # an external master is told it too
        assert float(words["end_s"]) == scn.duration_s + 0.3


def test_a_client_that_says_nothing_is_told_why_it_is_dropped(monkeypatch):
    """It was disconnected at 10 s with no line; now ``ERROR`` says what was expected, before HELLO
    and between RUN and READY alike, and the orchestrator goes on waiting for another client."""
    import testbed.external_session as es
    from testbed.realtime import _Stop

    monkeypatch.setattr(es, "EXTERNAL_LINE_TIMEOUT_S", 0.3)
    port = free_tcp_port()
    scn = load_scenario("S3", ["realtime.external=slave", f"realtime.external_port={port}"])
    ext = _External(scn, lambda msg: None)
    waiter = threading.Thread(target=ext.wait_ready, args=({}, _Stop()))
    waiter.start()
    got: list[str] = []
    with socket.create_connection(("127.0.0.1", port), timeout=10) as c:  # says nothing at all
        got.append(c.makefile("r", newline="\n").readline().strip())
    with socket.create_connection(("127.0.0.1", port), timeout=10) as c:  # HELLO, then no READY
        fh = c.makefile("rw", newline="\n")
        fh.write(f"HELLO slave {WIRE_VERSION}\n")
        fh.flush()
        got += [fh.readline().strip(), fh.readline().strip()]
    right: list[str] = []
    t = threading.Thread(target=_client, args=(port, f"HELLO slave {WIRE_VERSION}", right))
    t.start()
    waiter.join(timeout=20)
    ext.start(1)
    t.join(timeout=10)
    ext.close(False)
    assert got[0] == f"ERROR expected HELLO slave {WIRE_VERSION} within 0.3 s of connecting"
    assert got[1].startswith("RUN ") and got[2] == "ERROR expected READY within 0.3 s of RUN"
    assert right[-1] == "START 1"


@pytest.mark.parametrize("role", ["slave", pytest.param("master", marks=pytest.mark.slow)])
def test_an_outside_role_that_goes_silent_is_said_so_and_not_judged_as_host_limited(tmp_path, port_overrides, role):
    """It stops sending at 1.5 s of 3 s, socket open, process alive (issue 27): the run said "fell
    behind the clock (ran 3.00 s)", a testbed role "descheduled for 100 ms" (its wait for the
    silent peer), wall indices over 3 s against the reference's 1.5 s ("+210173 %") and
    "host-limited". Now: which role, from when; indices over what both saw; no verdict."""
    from testbed.summary import host_limited, verdict_text

    seen: list = []
    s, _ext, _ = outside_run(role, 6, tmp_path, port_overrides, tool_args=("--stop-sending-at", "1.5"),
                             watch_epoch=seen)
    silent = s["peer_silent"]
    assert silent["role"] == role and silent["external"] and abs(silent["from_s"] - 1.5) <= 1e-3, silent
    assert silent["ticks_covered"] == 1500 and silent["ticks_expected"] == 3000
    v = s["validity"]
    assert not v["valid"] and v["peer_silent"]
    assert v["reasons"][0].startswith(f"the external {role} went silent at 1.50 s"), v["reasons"]
    assert not [r for r in v["reasons"] if "fell behind" in r], v["reasons"]
    # a stall is named only before the silence (a real one of this busy host may be): the testbed
    # role's wait for the silent peer after it is not the host's
    stalls = [float(m) for r in v["reasons"] for m in re.findall(r"(?:at|from) (\d+\.\d+) s$", r)
              if "descheduled" in r or "behind its schedule" in r]
    assert all(t < 1.5 for t in stalls), v["reasons"]
    assert s["verdict"]["source"] == "none" and s["verdict"]["host_limited"] is False
    assert not host_limited(s) and "went silent" in verdict_text(s)
    # judged over what both saw: the wall-clock indices and the reference's over the same 1.5 s
    assert s["ran_s"] == pytest.approx(1.5, abs=1e-3) and s["reference"]["duration_s"] == s["ran_s"]
    if max(h["packets"] for h in s["host_late"].values()) == 0:
        assert not [r for r in v["reasons"] if r.startswith(("ise_", "iae_", "mmo_", "region"))], v["reasons"]
    # the run's epoch was in the run directory while it ran (issue 27 item 6), as summary.json has it
    (epoch, seen_ns), = seen
    assert seen_ns < epoch["t0_monotonic_ns"] + 3e9  # before the run's end: a watcher can use it
    assert epoch["t0_unix_ns"] == s["epoch_unix_ns"] and epoch["clock"] == "CLOCK_MONOTONIC"


def test_an_outside_slaves_skipped_repeated_and_corrupt_datagrams_are_its_faults_counted_not_the_host(
        tmp_path, port_overrides):
    """One seq skipped, one sent twice, one with F_s = NaN (issue 27): the run was "not complete"
    ("the processes fell behind the clock ... covered 3.00 s of 3 s") and the skipped seq was in no
    loss. Now the run is complete, and each is counted where docs/wire.md says."""
    s, _ext, overrides = outside_run("slave", 7, tmp_path, port_overrides,
                                     tool_args=("--skip-seq", "500", "--repeat-seq", "1000", "--nan-seq", "1500"))
    assert s["complete"], s["validity"]
    assert s["peer_silent"] is None
    assert not [r for r in s["validity"]["reasons"] if "fell behind" in r or "stopped after" in r]
    p = s["packets"]["s2m"]
    assert p["sent"] == 3000  # the ticks it covered, one datagram each
    assert p["refused_at_netem"] == {"bad_replay_s2m": 1, "bad_nonfinite_s2m": 1}
    assert p["lost_outside_channel"] == p["missing_from_external"] == 2  # the skipped and the corrupt one
    assert p["unexplained"] == 0
    assert s["external"]["missing_seqs"] == 2 and s["external"]["datagrams"] == 2998
    # the outside slave's records are what it sent, exactly: its intended ticks are RUN's floats
    scn = load_scenario("S3", overrides, 7, 3.0)
    timing = read_columns_csv(tmp_path / "slave_timing.csv")
    np.testing.assert_array_equal(timing["intended_s"], scn.traffic.slave_t0_s + timing["seq"] * scn.traffic.period_s)
    sl = read_columns_csv(tmp_path / "slave.csv")
    np.testing.assert_array_equal(sl["t_s"], timing["intended_s"])


@pytest.mark.parametrize("role", ["slave", pytest.param("master", marks=pytest.mark.slow)])
def test_an_outside_wave_role_from_the_docs_runs_and_its_reference_agrees(tmp_path, port_overrides, role):
    """The stdlib tools speak `wave` from docs/schemes.md and RUN's params alone, and write their
    report field (a slave's F_s, a master's F_m): the run completes with the twin's fates, the
    records carry the report as sent, and the reference (the testbed's own role against the replayed
    outside one, through the recorded fates) gives the wall clock's indices."""
    s, _cores, _twin = run_with_outside(role, 6, tmp_path, port_overrides,
                                        ("control.scheme=wave", "traffic.payload_B=56"))
    label = "s2m" if role == "slave" else "m2s"
    rec = read_columns_csv(tmp_path / f"netem_in_{label}.csv")
    mine = read_columns_csv(tmp_path / f"{role}.csv")
    if role == "slave":
        assert list(rec)[4:] == ["ws_sqrtW", "xs_m", "fs_N"]
        np.testing.assert_array_equal(mine["fs_N"], rec["fs_N"])
        assert np.ptp(mine["xs_m"]) > 1e-3 and np.ptp(rec["fs_N"]) > 0.1  # it moved, and reported its load
    else:
        assert list(rec)[4:] == ["um_sqrtW", "xm_m", "fm_N"]
        np.testing.assert_array_equal(mine["fm_N"], rec["fm_N"])
        assert np.isnan(mine["vm_m_per_s"]).all()  # a wave master does not send v_m: not invented
        assert np.count_nonzero(rec["fm_N"]) > 1000  # it rendered the slave's waves
    assert s["reference"]["available"]
    if s["host_late"][label]["packets"] == 0 and s["host_late"]["m2s" if role == "slave" else "s2m"]["packets"] == 0:
        wall, ref = s["indices"], s["reference"]["indices"]
        for k in ("ise_x", "iae_x", "ise_F", "iae_F", "mmo_F"):
            assert wall[k] == pytest.approx(ref[k], rel=1e-6, abs=1e-9), k
        assert wall["mmo_x"] == pytest.approx(ref["mmo_x"], abs=2e-6)


@pytest.mark.parametrize(("scheme", "role", "report"), [
    ("pf", "slave", ""), ("pf", "master", ""), ("wave", "slave", "fs_N"), ("wave", "master", "fm_N"),
    ("pp", "slave", "fs_N"), ("4ch", "slave", ""), ("4ch", "master", "fm_N")])
def test_the_run_line_tells_an_outside_role_its_schemes_params_and_what_it_reports(scheme, role, report):
    """RUN carries the settings the scheme's laws read and the report fields: what the indices need
    of the outside role that its scheme's fields do not carry (docs/wire.md, "Report fields"); the
    limits cover the report too, as the netem checks it."""
    scn = load_scenario("S3", [f"realtime.external={role}", f"control.scheme={scheme}", "traffic.payload_B=64"])
    words = dict(w.split("=", 1) for w in external_run_line(scn, role).split()[1:])
    assert words["report"] == report
    params = json.loads(words["params"])
    assert params["K_V_per_m"] == scn.control.K_V_per_m and params["H"] == scn.control.H
    if scheme == "wave":
        assert params["wave"]["b_Ns_per_m"] == scn.control.wave.b_Ns_per_m
    assert ("wave" in params) == (scheme == "wave") and ("G_N_per_m" in params) == (scheme == "pf")
    assert set(report.split(",") if report else []) <= set(json.loads(words["limits"]))


def test_a_packet_too_small_for_the_outside_roles_report_is_one_line(capsys):
    from teleop.cli import main

    assert main(["run", "S3", "--external", "slave", "--duration", "1", "--set", "control.scheme=wave"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "traffic.payload_B" in err and "fs_N" in err and "56" in err, err


def test_an_outside_role_under_the_deadband_is_one_line(capsys):
    """Silent ticks are the testbed's own roles' (common/wire.py SILENT_TICK): an outside process sends
    every tick (docs/wire.md), so the combination is refused before anything starts."""
    from teleop.cli import main

    assert main(["run", "S3", "--external", "slave", "--duration", "1", "--set", "control.send=deadband"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "control.send" in err and "external slave" in err, err
