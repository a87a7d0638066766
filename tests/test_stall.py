"""A host stall injected into a real run (SIGSTOP of the slave for 30 ms): with causal time and
conservative sync the wall-clock run still gives the twin's values for its packet fates, and the
stall is in summary.json. Accounting, not timing: these pass on a loaded host too."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest
from conftest import when_under_way

from testbed.realtime import run_realtime

STOP_S = 0.030




def _stop_once(role: str, run_dir: Path, after_rows_B: int = 64_000) -> threading.Thread:
    """SIGSTOP ``role`` for STOP_S once the master's trace has grown past ~1 s of rows."""

    def stop(pid: int) -> None:
        os.kill(pid, signal.SIGSTOP)
        time.sleep(STOP_S)
        os.kill(pid, signal.SIGCONT)

    return when_under_way(role, run_dir, stop, after_B=after_rows_B)


def _longest(s: dict, role: str) -> float:
    return max((w["duration_s"] for w in s["stall_windows"]["longest"] if w["role"] == role), default=0.0)


@pytest.mark.slow
def test_a_stopped_slave_changes_nothing_the_twin_would_see(tmp_path, port_overrides):
    th = _stop_once("slave", tmp_path)
    s = run_realtime("S3", port_overrides, seed=5, duration_s=3.0, out_dir=tmp_path)
    th.join()
    assert _longest(s, "slave") >= 0.8 * STOP_S  # the stall is listed, with about its length
    assert s["complete"]
    ref = s["reference"]["indices"]
    for k, v in s["indices"].items():
        # the traces are written with 9 significant digits: that is the only difference left
        assert v == pytest.approx(ref[k], rel=1e-5, abs=1e-9), k
    assert s["region"] == s["reference"]["region"]
    # the master waited for the slave's packets instead of missing them
    assert s["waits"]["master"]["waited_us"]["max"] >= 0.5 * STOP_S * 1e6
    assert s["host_late"]["s2m"]["packets"] == 0 and s["host_late"]["m2s"]["packets"] == 0
    assert s["validity"]["valid"], s["validity"]["reasons"]


@pytest.mark.slow
def test_without_waiting_the_stall_is_accounted_packet_by_packet(tmp_path, port_overrides):
    th = _stop_once("slave", tmp_path)
    s = run_realtime("S3", [*port_overrides, "realtime.wait_budget_ms=0"], seed=5, duration_s=3.0, out_dir=tmp_path)
    th.join()
    assert _longest(s, "slave") >= 0.8 * STOP_S
    # The master, on time, missed the packets the stopped slave could not send: each is counted.
    assert s["host_late"]["s2m"]["packets"] >= 10
    assert s["waits"]["master"]["waits"] == 0
    v = s["validity"]
    assert v["host_late_packets"]["s2m"] == s["host_late"]["s2m"]["packets"]
    if not v["valid"]:
        assert s["verdict"]["region"] == s["reference"]["region"] and v["reasons"]
    # Every departure from the reference is a counted host-late packet: the twin fed the run's own
    # application schedule gives the wall-clock indices.
    from testbed.reference import run_as_applied
    from testbed.scenario import load_scenario

    replayed = run_as_applied(load_scenario(str(tmp_path / "scenario.json")), tmp_path)
    for k, x in s["indices"].items():
        assert x == pytest.approx(replayed[k], rel=1e-4, abs=1e-9), k
