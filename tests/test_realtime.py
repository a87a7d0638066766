"""Integration: the three real processes on 127.0.0.1 for a few seconds (bounded), and their records."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import when_under_way

from common.records import block_path, read_columns_csv
from master.core import MASTER_TRACE_COLUMNS
from netem.channel_sim import run_channel
from netem.trace import read_trace
from testbed.realtime import run_realtime
from testbed.scenario import load_scenario

RUN_FILES = ("master.csv", "slave.csv", "master_timing.csv", "slave_timing.csv", "master_rx.csv", "slave_rx.csv",
             "netem_releases.csv", "fates.npz", "master.json", "slave.json", "netem.json", "summary.json",
             "scenario.json", "master.log", "netem.log", "slave.log")


def test_three_processes_run_a_lossy_trial_and_leave_a_complete_run_dir(tmp_path, port_overrides):
    overrides = [*port_overrides, "channel.model=bernoulli", "channel.loss=0.2"]
    s = run_realtime("S3", overrides, seed=3, duration_s=2.0, out_dir=tmp_path)
    for f in RUN_FILES:
        assert (tmp_path / f).exists(), f
    assert s["complete"] and not s["interrupted"] and s["ran_s"] == pytest.approx(2.0)
    assert set(s["logs"]) == {"master", "netem", "slave"}
    # The reference verdict: the twin on the same seed with the recorded fates. The netem offers at
    # intended instants, so the recorded fates are the twin's own draws: the reference is `teleop sim`.
    from testbed.twin import run_trial

    twin = run_trial(load_scenario("S3", overrides, seed=3, duration_s=2.0))
    assert s["reference"]["available"] and s["reference"]["indices"] == twin.indices.as_dict()
    assert s["reference"]["region"] == twin.region
    # the energy audit and the delay-aligned indices are the twin's too (the same cores, the same fates)
    assert s["reference"]["energy"] == twin.energy.as_dict()
    assert s["reference"]["indices_aligned"] == twin.summary()["indices_aligned"]
    if v_ok := s["validity"]["valid"]:  # a valid run's own numbers are the reference's, to the traces' 9 digits
        assert s["energy"]["in_J"] == pytest.approx(s["reference"]["energy"]["in_J"], rel=1e-6, abs=1e-9)
        assert s["indices_aligned"]["ise_x"] == pytest.approx(s["reference"]["indices_aligned"]["ise_x"], rel=1e-6)
    assert v_ok == (not s["validity"]["reasons"])
    v = s["validity"]
    assert set(v) >= {"valid", "reasons", "host_late_packets", "late_ticks_share", "stall_windows"}
    # Accounting, not timing: whatever the host did, a run is valid exactly when nothing is listed
    # against it, and an invalid run's verdict is the reference's.
    assert v["valid"] == (not v["reasons"])
    assert s["verdict"]["region"] == (s["region"] if v["valid"] else twin.region)
    hl = s["host_late"]
    assert all(hl[d]["applied"] <= s["packets"][d]["received"] for d in ("m2s", "s2m"))
    rx = read_columns_csv(tmp_path / "slave_rx.csv")
    applied = np.isfinite(rx["applied_s"])
    assert np.all(rx["applied_s"][applied] >= rx["due_s"][applied] - 1e-12)  # never before its intended arrival
    assert int(rx["host_late"].sum()) == hl["m2s"]["packets"] == v["host_late_packets"]["m2s"]
    for d in ("m2s", "s2m"):
        p = s["packets"][d]
        assert p["sent"] == 2000  # every tick of the 1 kHz schedule went out
        # Loss seen end to end vs the model's 20 %: binomial 5-sigma band on 2000 packets is +-4.5 %.
        assert abs(p["measured"] - 0.2) < 0.045
        assert p["unexplained"] == 0
        assert p["lost_in_channel"] + p["received"] + p["lost_outside_channel"] == p["sent"]
    assert set(s["indices"]) == {"ise_x", "iae_x", "mmo_x", "ise_F", "iae_F", "mmo_F"}
    assert s["region"] in ("acceptable", "marginal", "unacceptable")
    # 1 kHz through a zero-delay channel is well within one vCPU's wake-up budget: all three share one.
    if s["cpus"] is not None:
        assert len({tuple(c) for c in s["cpus"].values()}) == 1
    sched = s["timing"]["scheduling"]
    assert sched["netem"] in ("fifo:3", "normal") and sched["master"] in ("normal", "nice:10")
    assert (sched["netem"] == "fifo:3") == (sched["master"] == "normal")  # the fallback is one or the other
    # The traces are parseable and cover the run.
    m = read_columns_csv(tmp_path / "master.csv")
    assert len(m["t_s"]) == 2000 and m["t_s"][-1] == pytest.approx(1.999)


@pytest.mark.parametrize("sets", [["control.scheme=wave", "control.loss_handling=passive"],
                                  ["control.scheme=tdpa", "traffic.payload_B=56"],
                                  ["control.scheme=4ch", "traffic.payload_B=56"],
                                  ["control.scheme=pp", "control.loss_handling=kalman"]],
                         ids=["wave", "tdpa", "4ch", "pp"])
def test_every_scheme_gets_the_twins_verdict_on_the_testbed(tmp_path, port_overrides, sets):
    """The schemes live in the cores the twin and the testbed share: the reference (the twin on the
    run's fates) is `teleop sim` of the same seed, and a valid run's numbers are the reference's."""
    from testbed.twin import run_trial

    overrides = [*port_overrides, "channel.model=bernoulli", "channel.loss=0.2", *sets]
    s = run_realtime("S3", overrides, seed=5, duration_s=1.5, out_dir=tmp_path)
    twin = run_trial(load_scenario("S3", overrides, seed=5, duration_s=1.5))
    assert s["reference"]["indices"] == twin.indices.as_dict() and s["reference"]["energy"] == twin.energy.as_dict()
    assert s["packets"]["m2s"]["unexplained"] == 0 and s["packets"]["s2m"]["unexplained"] == 0
    assert s["validity"]["valid"] == (not s["validity"]["reasons"])
    if s["validity"]["valid"]:
        assert s["region"] == twin.region
    assert s["verdict"]["region"] == (s["region"] if s["validity"]["valid"] else twin.region)


@pytest.mark.parametrize("channel", [["channel.model=bernoulli", "channel.loss=0.2"],
                                     pytest.param(["channel.model=delay", "channel.delay_s=0.02"],
                                                  marks=pytest.mark.slow)], ids=["loss", "delay"])
def test_the_deadband_on_the_testbed_sends_what_the_twin_sends_and_gets_its_verdict(tmp_path, port_overrides,
                                                                                     channel):
    """A tick the codec keeps home is a silent tick to the netem (common/wire.py SILENT_TICK): the
    netem offers nothing for it, as the twin's channel sees nothing, and tells the receiver, whose
    conservative wait then has evidence of every tick. So the packets put on the air, their fates and
    the reference are the twin's, number for number; through a delay too (held frames and silent ticks
    interleave on the notices' socket)."""
    from testbed.twin import build_cores, run_cores, run_trial

    overrides = [*port_overrides, *channel, "control.send=deadband"]
    s = run_realtime("S3", overrides, seed=3, duration_s=2.0, out_dir=tmp_path)
    scn = load_scenario("S3", overrides, seed=3, duration_s=2.0)
    twin = run_trial(scn)
    assert s["send"] == twin.extra["send"]  # the same ticks kept home, each way
    assert s["send"]["m2s"]["saved"] > 0.5 and s["send"]["s2m"]["saved"] > 0.5
    wall = read_trace(tmp_path / "fates.npz")
    cores = build_cores(scn, 3, record=False, record_fates=True)
    run_cores(cores, scn.duration_s)
    tw = cores.channel.fates.to_arrays()  # type: ignore[attr-defined]
    for d, label in ((0, "m2s"), (1, "s2m")):
        w, t = wall.direction == d, tw["direction"] == d
        np.testing.assert_array_equal(wall.seq[w], tw["seq"][t])  # only what was sent, seq for seq
        np.testing.assert_array_equal(wall.outcome[w], tw["outcome"][t])
        np.testing.assert_array_equal(wall.t_deliver_s[w], tw["t_deliver_s"][t])
        p = s["packets"][label]
        assert p["sent"] == s["send"][label]["sent"] and p["unexplained"] == 0
    assert s["complete"] and s["timing"]["master"]["achieved_rate_fraction"] > 0.9  # silent ticks are ticks
    assert s["reference"]["indices"] == twin.indices.as_dict()
    assert s["validity"]["valid"] == (not s["validity"]["reasons"])
    if s["validity"]["valid"]:
        assert s["region"] == twin.region


def test_wall_clock_run_draws_the_twins_packet_fates(tmp_path, port_overrides):
    overrides = [*port_overrides, "duration_s=1.5"]  # S3: the phy model, ~16 % loss
    run_realtime("S3", overrides, seed=11, out_dir=tmp_path)
    wall = read_trace(tmp_path / "fates.npz")
    scn = load_scenario("S3", overrides)
    twin = run_channel(scn.channel, scn.traffic, 11, scn.duration_s).fates.to_arrays()
    for d in (0, 1):
        w = dict(zip(wall.seq[wall.direction == d].tolist(), wall.outcome[wall.direction == d].tolist(), strict=True))
        t = dict(zip(twin["seq"][twin["direction"] == d].tolist(), twin["outcome"][twin["direction"] == d].tolist(),
                     strict=True))
        assert len(w) >= 1490
        assert all(w[k] == t[k] for k in w), "the real-time netem decided a fate the twin did not"


def test_a_run_with_one_direction_is_complete_and_its_silent_station_has_no_send_rate(tmp_path, port_overrides):
    # the silent slave's timing trace is empty: the run was "not complete" after 1.5 s of 1.5 s
    s = run_realtime("S3", [*port_overrides, "traffic.directions=m2s"], seed=2, duration_s=1.5, out_dir=tmp_path)
    assert s["complete"] and s["ran_s"] == pytest.approx(1.5)
    assert not any("fell behind" in r for r in s["validity"]["reasons"])
    assert s["timing"]["slave"]["achieved_rate_fraction"] is None and s["packets"]["s2m"]["sent"] == 0
    assert 0 < s["timing"]["master"]["achieved_rate_fraction"] <= 1  # a rate; how close to 1 is the host's
    assert s["packets"]["m2s"]["sent"] == 1500 and s["packets"]["m2s"]["unexplained"] == 0


def test_a_model_offered_frame_by_frame_sends_its_fate_notices(tmp_path, port_overrides):
    # retry spends airtime: the netem holds every frame it delivers and notifies each one it holds or
    # drops, through the offer / advance path (the per-packet models take the fate table instead)
    s = run_realtime("S3", [*port_overrides, "channel.model=retry"], seed=2, duration_s=1.5, out_dir=tmp_path)
    net = json.loads((tmp_path / "netem.json").read_text())
    for d in ("m2s", "s2m"):
        lost, offered = sum(net["directions"][d]["lost"].values()), net["directions"][d]["offered"]
        # every dropped frame is notified whatever the host did; a held one unless its sender ran so
        # late that it was due already when read
        assert 0 < lost <= net["counters"][f"notices_{d}"] <= offered
        assert s["packets"][d]["unexplained"] == 0
    assert s["reference"]["available"]


def test_sigint_stops_everything_within_two_seconds_with_complete_records(tmp_path, port_overrides):
    cmd = [sys.executable, "-m", "teleop", "run", "S3", "--duration", "30", "--out", str(tmp_path), "--quiet",
           *sum((["--set", o] for o in port_overrides), [])]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120  # generous: on a loaded host the start-up alone took 7 s and more
    blocks = block_path(tmp_path / "master.csv")  # the trace as the run writes it (common/records.py)
    while not blocks.exists() or blocks.stat().st_size < 8 * len(MASTER_TRACE_COLUMNS) * 1000:  # ~1 s of rows
        assert time.monotonic() < deadline and p.poll() is None, p.communicate()[1] if p.poll() is not None else ""
        time.sleep(0.1)
    t_sig = time.time()
    p.send_signal(signal.SIGINT)
    p.communicate(timeout=30)
    # The processes wrote their last records within 2 s; the summary (with the reference twin, whose
    # first use in a process loads numba's cache) comes after.
    for role in ("master", "netem", "slave"):
        assert (tmp_path / f"{role}.json").stat().st_mtime - t_sig < 2.0, role
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["interrupted"] and s["records_complete"] and not s["complete"]
    m = read_columns_csv(tmp_path / "master.csv")
    assert 100 < len(m["t_s"]) < 30000 and np.all(np.isfinite(m["xm_m"]))
    # stopped early: said so, rates over the time it ran, the reference over that time too
    # ran_s is what both sides covered: the earlier of their last intended ticks, plus a period (on a
    # loaded host one side can stop ~0.1 s before the other; accounting, not timing)
    last = min(float(read_columns_csv(tmp_path / f"{r}_timing.csv")["intended_s"].max()) for r in ("master", "slave"))
    assert s["ran_s"] == pytest.approx(last + 1e-3, abs=1e-9)
    assert s["ran_s"] <= len(m["t_s"]) / 1000 + 1e-9
    assert s["timing"]["master"]["achieved_rate_fraction"] > 0.9
    assert not s["validity"]["valid"] and any("stopped after" in r for r in s["validity"]["reasons"])
    assert s["reference"]["available"] and s["reference"]["duration_s"] == s["ran_s"]
    assert not math.isnan(s["indices"]["ise_x"])




def test_a_killed_netem_is_restarted_and_master_and_slave_ride_through(tmp_path, port_overrides):
    import os

    th = when_under_way("netem", tmp_path, lambda pid: os.kill(pid, signal.SIGKILL))  # ~1.5 s in
    s = run_realtime("S3", [*port_overrides, "channel.model=ideal"], seed=1, duration_s=5.0, out_dir=tmp_path)
    th.join()
    assert len(s["netem_restarts_at_s"]) == 1 and s["netem_segments"] == 2 and s["complete"]
    for d in ("m2s", "s2m"):
        p = s["packets"][d]
        assert p["sent"] == 5000  # master and slave kept their schedule through the outage
        # What was sent while no netem ran is lost and counted as such, exactly. How much that is
        # depends on the host (~0.5 s of packets on a quiet one; none if a loaded host held the
        # senders back until the new netem was up), so the gap itself is not asserted.
        assert p["lost_while_netem_down"] == p["sent"] - p["received"]
        assert p["received"] > 2000  # packets flowed again after it (killed ~1.5 s into 5 s)
    assert (tmp_path / "netem.1.json").exists() and (tmp_path / "fates.1.npz").exists()
