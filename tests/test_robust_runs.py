"""Any role dying at any phase, and a stop at any phase (issue 13, items 2-7 and 9): the run stops
everything, leaves summary.json with what was recorded and the reason in plain words, and exits
0 (done), 1 (a runtime failure: one line naming the record and the log) or 128 + the signal's number
(interrupted: 130 after SIGINT, 143 after SIGTERM).

Integration tests on 127.0.0.1 with free ports. They assert on accounting and on the record, not on
timing: a loaded host may make a phase slow, never make the record wrong."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import pid_of, when_under_way

from common.errors import RunFailedError
from common.records import block_path
from testbed.realtime import run_realtime

ROLES = ("master", "netem", "slave")




def _teleop_run(run_dir: Path, port_overrides: list[str], *extra: str, session: bool = False) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "teleop", "run", "S3", "--out", str(run_dir), "--quiet", *extra,
           *sum((["--set", o] for o in port_overrides), [])]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=session)


def _wait_for(cond, what: str, proc: subprocess.Popen | None = None, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: teleop exited first: {proc.communicate()[1]}")
        assert time.monotonic() < deadline, what
        time.sleep(0.02)


def _gone(run_dir: Path) -> bool:
    return all(pid_of(r, run_dir) is None for r in ROLES)


def test_sigterm_during_start_up_stops_everything_and_leaves_a_summary(tmp_path, port_overrides):
    p = _teleop_run(tmp_path, port_overrides, "--duration", "30")
    # all three children exist, and none can be past its start-up yet (imports alone take longer)
    _wait_for(lambda: all(pid_of(r, tmp_path) for r in ROLES), "children started", p)
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 143, err  # 128 + 15, the shell's convention (issue 27, item 8: it was 130)
    assert _gone(tmp_path)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["interrupted"] and not s["complete"] and s["exit_code"] == 143
    assert s["reason"].startswith("interrupted (SIGTERM) during start-up"), s["reason"]
    # every child saw the stop (SIGTERM in its setup, or STOP/EOF at its handshake): none was killed
    assert s["killed_after_grace"] == []
    assert s["packets"]["m2s"]["sent"] == 0 and s["ran_s"] == 0.0


@pytest.mark.parametrize("as_json", [False, True], ids=["table", "json"])
def test_a_failed_run_shows_the_summary_it_wrote_then_the_one_line_error(tmp_path, port_overrides, as_json):
    # issue 27 item 9b: exit 1 printed the error line only, not the table of the summary.json it wrote
    cmd = [sys.executable, "-m", "teleop", "run", "S3", "--duration", "30", "--out", str(tmp_path),
           *(["--json"] if as_json else []), *sum((["--set", o] for o in port_overrides), [])]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: pid_of("master", tmp_path), "the master started", p)
    _kill(pid_of("master", tmp_path))  # in its start-up: the run fails (exit 1) with a summary
    out, err = p.communicate(timeout=60)
    assert p.returncode == 1, err
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["exit_code"] == 1 and s["reason"].startswith("the master ")
    last = err.strip().splitlines()[-1]
    assert last.startswith("teleop run: error: the master ") and "summary.json" in last
    if as_json:
        assert json.loads(out) == s
        return
    lines = out.splitlines()
    assert lines[0].startswith("S3 real time, 30 s at 1000 Hz") and lines[0].endswith(f"-> {tmp_path}")
    assert s["reason"] in lines
    for d in ("m2s", "s2m"):
        row = next(ln for ln in lines if ln.startswith(f"{d}: "))
        assert f"sent {s['packets'][d]['sent']}  received {s['packets'][d]['received']}" in row
    assert any(ln.startswith("verdict: host-limited") for ln in lines)


@pytest.mark.slow
def test_sigterm_during_the_run_stops_everything_with_records_and_reason(tmp_path, port_overrides):
    p = _teleop_run(tmp_path, port_overrides, "--duration", "30")
    m = block_path(tmp_path / "master.csv")  # the trace as the run writes it
    _wait_for(lambda: m.exists() and m.stat().st_size > 32_000, "the run under way", p)
    p.send_signal(signal.SIGTERM)
    p.communicate(timeout=60)
    assert p.returncode == 143
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["interrupted"] and s["records_complete"] and s["killed_after_grace"] == [] and s["exit_code"] == 143
    assert s["reason"].startswith("interrupted (SIGTERM) at t = "), s["reason"]
    for d in ("m2s", "s2m"):
        pk = s["packets"][d]
        assert pk["sent"] > 100 and pk["lost_in_channel"] + pk["received"] + pk["lost_outside_channel"] == pk["sent"]


# What a role's log must never hold after a stop: a signal written to asyncio's closed wakeup socket
# ("Exception ignored when trying to write to the signal wakeup fd ... Bad file descriptor"), a
# KeyboardInterrupt's traceback.
NOISE = ("Exception ignored", "Traceback", "Error:")


# A bare node's whole life, with a SIGTERM at the worst instant of its end: inside loop.close(),
# after asyncio closed its self-pipe and before it unset the wakeup fd (where the orchestrator's
# SIGTERM to a child that said DONE used to land). Placed there by wrapping the loop's private
# step: a real run meets that instant only by chance.
_LATE_STOP = """
import os, signal, sys
from pathlib import Path
from common.rt.node import Node, NodeRun
from common.rt.params import RealtimeParams
from common.traffic import TrafficParams
node = Node(NodeRun("late-stop", 1, 0.05, TrafficParams(), RealtimeParams(start_delay_s=0.0, priority="normal"),
                    Path(sys.argv[1])))
close_pipe = node.loop._close_self_pipe
def close_then_stop():
    close_pipe()
    os.kill(os.getpid(), signal.SIGTERM)
node.loop._close_self_pipe = close_then_stop
sys.exit(node.run())
"""


def test_a_stop_that_comes_while_a_node_closes_is_ignored_and_writes_nothing(tmp_path):
    p = subprocess.run([sys.executable, "-c", _LATE_STOP, str(tmp_path)], capture_output=True, text=True,
                       timeout=60)
    assert not any(w in p.stderr for w in NOISE), p.stderr
    assert p.returncode == 0, p.stderr  # not killed by it either: the run was over, its files written
    assert json.loads((tmp_path / "node.json").read_text())["role"] == "node"
    assert p.stdout.splitlines()[-1].startswith("DONE ")


@pytest.mark.slow
def test_ctrl_c_to_the_process_group_stops_the_run_cleanly_every_time(tmp_path, port_overrides):
    """What a terminal's Ctrl-C does: SIGINT to every process of ``teleop run``, so each child gets it
    and, on its heels, the orchestrator's SIGTERM, and then another from the orchestrator's stop
    once it said DONE -- while it closed its asyncio loop, 4 runs in 5 (issue 27, item 8). Three
    runs, stopped at different moments (just after start-up, early, under way): bounded, and the
    old race shows in at least one of them ~99 times in 100."""
    for i, after_B in enumerate((0, 8_000, 32_000)):
        run_dir = tmp_path / f"run{i}"
        run_dir.mkdir()
        # a session of its own: a process group like a terminal's foreground job, the test's apart
        p = _teleop_run(run_dir, port_overrides, "--duration", "30", session=True)
        m = block_path(run_dir / "master.csv")
        _wait_for(lambda m=m, b=after_B: m.exists() and m.stat().st_size > b, f"run {i}: the trace past {after_B} B", p)
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)
        assert p.returncode == 130, err
        assert _gone(run_dir)
        s = json.loads((run_dir / "summary.json").read_text())
        assert s["interrupted"] and s["exit_code"] == 130 and s["killed_after_grace"] == []
        assert s["reason"].startswith("interrupted (SIGINT)"), s["reason"]
        for role in ROLES:
            log = (run_dir / f"{role}.log").read_text()
            assert not any(w in log for w in NOISE), f"run {i}, {role}.log:\n{log}"
        assert not any(w in err for w in NOISE), err


def _kill(pid: int) -> None:
    os.kill(pid, signal.SIGKILL)


@pytest.mark.slow
@pytest.mark.parametrize("role", ["master", "slave"])
def test_a_sigkilled_master_or_slave_stops_the_run_with_the_survivors_records(tmp_path, port_overrides, role):
    th = when_under_way(role, tmp_path, _kill)
    with pytest.raises(RunFailedError) as e:
        run_realtime("S3", [*port_overrides, "channel.model=ideal"], seed=1, duration_s=8.0, out_dir=tmp_path)
    th.join()
    msg = str(e.value)
    assert e.value.exit_code == 1 and "\n" not in msg
    assert f"the {role} died (SIGKILL) at t = " in msg and f"{role}.log" in msg and "summary.json" in msg
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["reason"].startswith(f"the {role} died (SIGKILL) at t = ") and s["exit_code"] == 1
    assert not s["complete"] and s["killed_after_grace"] == []
    survivors = [r for r in ROLES if r != role]
    for r in survivors:  # told to stop, they wrote their records
        assert (tmp_path / f"{r}.json").exists(), r
    assert not (tmp_path / f"{role}.json").exists()
    assert (tmp_path / "fates.npz").exists()
    # the run stopped soon after the death, not at its end
    assert s["packets"]["m2s"]["sent"] < 7000 and s["packets"]["s2m"]["sent"] < 7000


@pytest.mark.slow
def test_a_sigkilled_netem_is_restarted_at_most_three_times_then_the_run_fails_with_its_record(
        tmp_path, port_overrides):
    stop = threading.Event()

    def killer():  # kill every netem incarnation once it relays
        killed: set[int] = set()
        while not stop.is_set():
            pid = pid_of("netem", tmp_path)
            m = block_path(tmp_path / "master.csv")
            if pid and pid not in killed and m.exists() and m.stat().st_size > 48_000:
                time.sleep(0.3)
                os.kill(pid, signal.SIGKILL)
                killed.add(pid)
            time.sleep(0.02)

    th = threading.Thread(target=killer)
    th.start()
    try:
        with pytest.raises(RunFailedError) as e:
            run_realtime("S3", [*port_overrides, "channel.model=ideal"], seed=1, duration_s=20.0, out_dir=tmp_path)
    finally:
        stop.set()
        th.join()
    assert "the netem died (SIGKILL)" in str(e.value) and "netem.3.log" in str(e.value)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert len(s["netem_restarts_at_s"]) == 3 and s["exit_code"] == 1
    assert "after 3 restarts" in s["reason"]
    for r in ("master", "slave"):
        assert (tmp_path / f"{r}.json").exists()


@pytest.mark.slow
def test_nobody_can_take_the_netems_ports_while_it_restarts(tmp_path, port_overrides, testbed_ports):
    import errno
    import socket

    taken: list[int] = []
    refused: list[int] = []

    def kill_then_squat(pid: int) -> None:
        os.kill(pid, signal.SIGKILL)
        t_end = time.monotonic() + 1.0  # the restart takes ~0.5 s: try all through it
        while time.monotonic() < t_end:
            for port in testbed_ports[1:3]:  # the netem's master side and slave side
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                try:
                    s.bind(("127.0.0.1", port))
                    taken.append(port)
                except OSError as e:
                    assert e.errno == errno.EADDRINUSE
                    refused.append(port)
                finally:
                    s.close()
            time.sleep(0.01)

    th = when_under_way("netem", tmp_path, kill_then_squat)
    s = run_realtime("S3", [*port_overrides, "channel.model=ideal"], seed=1, duration_s=5.0, out_dir=tmp_path)
    th.join()
    assert taken == [] and len(refused) > 20
    assert len(s["netem_restarts_at_s"]) == 1 and s["exit_code"] == 0 and s["reason"] == "the run ended normally"
    for d in ("m2s", "s2m"):
        p = s["packets"][d]
        assert p["sent"] == 5000 and 2000 < p["received"] < 5000
        assert p["lost_while_netem_down"] == p["sent"] - p["received"]


@pytest.mark.slow
def test_a_netem_that_dies_after_the_traffic_stopped_is_accounted_and_the_summary_written(tmp_path, port_overrides):
    def freeze_then_kill(pid: int) -> None:
        os.kill(pid, signal.SIGSTOP)  # frozen mid-run: it can only die after the traffic stopped
        deadline = time.monotonic() + 60
        while not ((tmp_path / "master.json").exists() and (tmp_path / "slave.json").exists()):
            assert time.monotonic() < deadline
            time.sleep(0.02)
        os.kill(pid, signal.SIGKILL)

    # ~0.5 s into the 3 s of traffic: well before its end
    th = when_under_way("netem", tmp_path, freeze_then_kill, after_B=32_000)
    s = run_realtime("S3", [*port_overrides, "channel.model=ideal"], seed=1, duration_s=3.0, out_dir=tmp_path)
    th.join()
    assert s["exit_code"] == 0 and len(s["netem_restarts_at_s"]) == 1 and s["netem_restarts_at_s"][0] >= 3.0
    assert any("after the traffic stopped" in e for e in s["events"]), s["events"]
    assert (tmp_path / "summary.json").exists() and (tmp_path / "netem.1.json").exists()
    for d in ("m2s", "s2m"):
        p = s["packets"][d]
        assert p["sent"] == 3000 and p["received"] < 3000
        assert p["lost_while_netem_down"] == p["sent"] - p["received"] == p["lost_outside_channel"]


def test_a_loopback_host_name_is_resolved_once_when_the_scenario_is_loaded():
    from common.errors import ConfigError
    from testbed.scenario import load_scenario

    # the source check compares addresses: the kernel reports 127.0.0.1, never "localhost"
    assert load_scenario("S3", ["realtime.host=localhost"]).realtime.host == "127.0.0.1"
    assert load_scenario("S3", ["realtime.host=::1"]).realtime.host == "::1"
    with pytest.raises(ConfigError, match="loopback"):
        load_scenario("S3", ["realtime.host=10.0.0.1"])


@pytest.mark.slow
def test_a_run_with_host_localhost_relays_every_packet(tmp_path, port_overrides):
    s = run_realtime("S3", [*port_overrides, "channel.model=ideal", "realtime.host=localhost"], seed=1,
                     duration_s=1.0, out_dir=tmp_path)
    assert json.loads((tmp_path / "scenario.json").read_text())["realtime"]["host"] == "127.0.0.1"
    for d in ("m2s", "s2m"):
        assert s["packets"][d]["sent"] == s["packets"][d]["received"] == 1000


@pytest.mark.slow
def test_no_packet_through_in_either_direction_still_gives_a_summary_and_a_verdict(tmp_path, port_overrides):
    p = _teleop_run(tmp_path, port_overrides, "--duration", "2", "--set", "channel.model=bernoulli",
                    "--set", "channel.loss=1.0")
    out, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    s = json.loads((tmp_path / "summary.json").read_text())
    for d in ("m2s", "s2m"):
        pk = s["packets"][d]
        assert pk["received"] == 0 and pk["lost_in_channel"] == pk["sent"] == 2000 and pk["longest_gap_s"] is None
    assert s["reference"]["available"] and s["verdict"]["region"] == s["reference"]["region"]
