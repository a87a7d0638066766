"""Model ``trace``: a recorded link replayed packet for packet (a run's fates, NS2's trace, a CSV)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from netem.channel_sim import run_channel
from netem.link import Direction
from netem.ns2.runner import find_ns
from netem.trace import read_trace
from testbed.scenario import load_scenario
from testbed.twin import run_trial


def _channel(tmp_path, *sets, duration_s=2.0, name="defaults"):
    scn = load_scenario(name, list(sets), duration_s=duration_s)
    return scn, run_channel(scn.channel, scn.traffic, scn.seed, duration_s, name=scn.name)


def _teleop(*argv, cwd):
    return subprocess.run([sys.executable, "-m", "teleop", *argv], cwd=cwd, capture_output=True, text=True,
                          timeout=60)


def test_a_fate_trace_is_replayed_packet_for_packet(tmp_path):
    from netem.trace import write_trace

    sets = ["channel.model=burst", "channel.delay_s=0.003", "channel.jitter_s=0.002"]
    scn, run = _channel(tmp_path, *sets)
    path = write_trace(tmp_path / "b.npz", run.model.fates, {})
    _, rep = _channel(tmp_path, "channel.model=trace", f"channel.trace.path={path}")
    a, b = read_trace(path), rep.model.fates.to_arrays()
    for col in ("direction", "seq", "t_enqueue_s", "outcome"):
        assert np.array_equal(getattr(a, col), b[col]), col
    assert np.array_equal(a.t_deliver_s, b["t_deliver_s"], equal_nan=True)  # the same floats, to the last bit


def test_the_twin_on_a_trace_of_its_own_fates_gives_its_indices_exactly(tmp_path):
    from netem.trace import write_trace
    from testbed.twin import build_cores, run_cores

    scn = load_scenario("S3", ["channel.model=burst", "channel.delay_s=0.004"], seed=4, duration_s=2.0)
    cores = build_cores(scn, 4, record_fates=True)
    run_cores(cores, 2.0)
    path = write_trace(tmp_path / "own.npz", cores.channel.fates, {})  # type: ignore[attr-defined]
    rep = run_trial(load_scenario("S3", ["channel.model=trace", f"channel.trace.path={path}"], seed=4,
                                  duration_s=2.0))
    assert rep.indices.as_dict() == run_trial(scn).indices.as_dict()


def test_the_twin_on_the_trace_of_a_teleop_run_gives_the_runs_reference_indices(tmp_path, port_overrides):
    from testbed.realtime import run_realtime

    run_dir = tmp_path / "run"
    sets = [*port_overrides, "channel.model=burst", "channel.delay_s=0.003"]
    s = run_realtime("S3", sets, seed=7, duration_s=1.5, out_dir=run_dir)
    assert s["reference"]["available"]
    # the netem may have seen the last frames or not: past the recorded ones the link stops
    rep = run_trial(load_scenario("S3", ["channel.model=trace", f"channel.trace.path={run_dir}",
                                         "channel.trace.end=stop"], seed=7, duration_s=1.5))
    assert rep.indices.as_dict() == s["reference"]["indices"]
    assert rep.loss() == pytest.approx(s["reference"]["loss"], abs=0)


@pytest.mark.skipif(find_ns() is None, reason="ns (NS2 2.35) not installed")
def test_the_trace_of_an_ns2_case_gives_ns2s_loss_and_delay_per_direction(tmp_path):
    from netem.ns2.trace import parse_trace

    script = _teleop("ns2", "script", "paper-2w-500-45m", "--duration", "2", cwd=tmp_path)
    assert script.returncode == 0, script.stderr
    (tmp_path / "run.tcl").write_text(script.stdout)
    subprocess.run(["ns", "run.tcl"], cwd=tmp_path, capture_output=True, check=True, timeout=120)
    tr = tmp_path / "out.tr"
    flows = parse_trace(str(tr))
    sets = ["channel.model=trace", f"channel.trace.path={tr}", "traffic.rate_hz=500", "traffic.directions=both",
            "traffic.slave_phase=0.5"]
    scn = load_scenario("S5", sets, duration_s=2.0)
    run = run_channel(scn.channel, scn.traffic, scn.seed, 2.0, drain_s=10.0)  # every NS2 delivery is in
    for d in Direction:
        ft, st = flows[d.label], run.model.stats[d]
        assert st.offered == ft.sent
        assert st.delivered == ft.delivered and st.lost_total == ft.sent - ft.delivered
        assert st.lost.get("queue", 0) == ft.queue_drops
        assert np.sort(st.delay_s) == pytest.approx(np.sort(ft.delays_s()), abs=1e-12)


def _csv(path, rows, header="seq,t_send_s,t_recv_s"):
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


def test_a_csv_trace_is_replayed_in_both_directions_with_its_losses_and_delays(tmp_path):
    rows = [f"{k},{k / 1000:.6f},{'lost' if k % 5 == 0 else f'{k / 1000 + 0.002:.6f}'}" for k in range(3000)]
    p = _csv(tmp_path / "link.csv", rows)
    _, run = _channel(tmp_path, "channel.model=trace", f"channel.trace.path={p}", duration_s=2.0)
    for d in Direction:
        st = run.model.stats[d]
        assert st.lost == {"phy": 400} and st.offered == 2000
        assert np.allclose(st.delay_s, 0.002, atol=1e-9)


def test_a_trace_of_another_rate_is_resampled_by_time_and_a_short_one_loops(tmp_path):
    rows = [f"{k},{k / 500:.6f},{'' if (k // 10) % 2 else f'{k / 500 + 0.001:.6f}'}" for k in range(500)]
    p = _csv(tmp_path / "slow.csv", rows)
    _, run = _channel(tmp_path, "channel.model=trace", f"channel.trace.path={p}", "channel.trace.other_rate=resample",
                      "channel.trace.end=loop", duration_s=2.0)
    st = run.model.stats[Direction.M2S]
    assert st.offered == 2000 and st.lost_total == 1000  # 20 ms on, 20 ms off, at any rate, twice round


@pytest.mark.parametrize("rows, header, sets, says", [
    (["0,0.0,0.001", "1,0.001,x"], "seq,t_send_s,t_recv_s", [], "line 3: t_recv_s = 'x' is not a number"),
    (["0,0.0,0.001"], "seq,t_send,t_recv_s", [], "no column t_send_s"),
    ([f"{k},{k / 1000},{k / 1000}" for k in range(100)], "seq,t_send_s,t_recv_s", [], "too short"),
    ([f"{k},{k / 250},{k / 250}" for k in range(5000)], "seq,t_send_s,t_recv_s", [], "recorded at 250 packets/s"),
    (["0,0.0,0.001", "1,0.001,0.0"], "seq,t_send_s,t_recv_s", [], "received (0.0 s) before it was sent"),
])
def test_a_bad_trace_is_one_line_naming_the_file_and_exit_2(tmp_path, rows, header, sets, says):
    p = _csv(tmp_path / "bad.csv", rows, header)
    r = _teleop("sim", "defaults", "--duration", "1", "--set", "channel.model=trace", "--set",
                f"channel.trace.path={p}", *sets, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert str(p) in r.stderr and says in r.stderr


def test_an_unknown_trace_format_is_refused_in_one_line(tmp_path):
    p = tmp_path / "link.bin"
    p.write_bytes(b"\x00\x01garbage")
    r = _teleop("channel", "defaults", "--duration", "1", "--set", "channel.model=trace", "--set",
                f"channel.trace.path={p}", cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "unknown trace format" in r.stderr, r.stderr
