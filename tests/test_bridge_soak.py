"""Both device bridges for 20 s against ``teleop run omni`` on the wall clock, their HD library the
stub with a real 1 kHz scheduler thread (bench/bench_bridge_soak.py, bench/hd_stub.py). Asserts the
accounting, not the timing (this host's gaps are its own): the servo ran at ~1 kHz, its states
reached the master and its forces the device, no HD error, memory sampled, the run exited 0.
And the master's side of the bug the first hour soak found (a master behind its schedule re-read
its whole backlog of held states at every tick and never caught up). One timing test does assert:
the Python bridge's servo against a main thread busy in Python (bench/bench_bridge_gil.py), where
the GIL, not the host, would be the cause."""

from __future__ import annotations

import shutil

import pytest
from conftest import free_udp_ports

from bench.bench_bridge_soak import soak

DURATION_S = 20.0
MS = 1_000_000


def test_a_master_behind_its_schedule_visits_each_held_state_once(tmp_path):
    """2 s of states (one per ms) arrive while the master is 2 s behind; it then runs its owed
    ticks back to back. Each tick takes exactly the states due by its instant, and each state is
    converted once (it was once per held state per tick: ~2e6 here, 0.5 s per tick after an hour)."""
    from common.bridge.device import BridgePort, DeviceSource, DeviceSourceParams
    from common.bridge.protocol import DeviceState, encode_state

    src = DeviceSource(DeviceSourceParams(), scale=2.0, offset_m=0.30)
    port = BridgePort(src, "127.0.0.1", 0, 1 << 20, tmp_path)
    n, dev = 2000, ("127.0.0.1", 47111)
    backlog = [(encode_state(DeviceState(k, k * MS, (0.01, 0.0, 0.0), (0.0, 0.0, 0.0), 0, 1)), dev, k * MS)
               for k in range(1, n + 1)]

    class Rx:  # the kernel's queue, stamps one per ms
        def recv_all(self):
            out, backlog[:] = list(backlog), []
            return out

    port.rx = Rx()  # type: ignore[assignment]
    calls = [0]

    def of_ns(t_ns: int) -> float:
        calls[0] += 1
        return t_ns * 1e-9

    try:
        for k in range(1, n + 1):
            port.drain(of_ns, k * 1e-3 + 1e-6)  # each tick 1 us after its state
            assert src.last is not None and src.last.seq == k  # this tick's state, not a later one
    finally:
        port.close()
    assert calls[0] == n and src.counters["accepted"] == n and src.counters.get("stale", 0) == 0


@pytest.mark.slow
@pytest.mark.parametrize("bridge", ["c", "py"])
def test_a_bridge_serves_at_1khz_against_teleop_run_omni(tmp_path, bridge):
    if bridge == "c" and shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    r = soak(bridge, DURATION_S, tmp_path / bridge, ports=free_udp_ports(5), sample_s=5.0)
    servo = r["servo"]
    print(f"\n{bridge}: servo interval {r['servo_interval_us']}, > 2 ms: {r['servo_over_2ms']}, "
          f"callbacks/s {r['servo_callbacks_per_s']:.0f}, rss {r['rss_kB']}, bridge {r['bridge_counts']}, "
          f"master {r['master_bridge']['counters']}")
    assert r["run_exit_code"] == 0 and r["bridge_exit_code"] == 0 and not r["bridge_exited_early"]
    assert r["summary"]["records_complete"]
    # The servo: at most one callback per tick (none once it returned DONE), ~1 kHz, the run's length.
    assert servo["ticks"] - 200 <= servo["callbacks"] <= servo["ticks"]
    assert 800 <= r["servo_callbacks_per_s"] <= 1200
    assert 800 <= servo["interval_us"]["mean"] <= 1200
    assert servo["callbacks"] >= 0.8 * 1000 * DURATION_S
    # Its states reached the master, which answered them, and the forces reached the device.
    m = r["master_bridge"]["counters"]
    assert m["accepted"] >= 0.8 * 1000 * DURATION_S and m["replies"] == m["accepted"] - m.get("superseded", 0)
    assert r["bridge_counts"]["sent"] >= m["accepted"] and r["bridge_counts"]["answered"] >= 0.8 * m["replies"]
    assert servo["force_nonzero"] > 0 and 0 < servo["force_max_N"] <= 3.3 + 1e-9
    # No HD error: none returned by the stub, none reported by the bridge; force output enabled once
    # and disabled once, at the end.
    assert servo["errors_returned"] == 0 and r["bridge_hd_error_lines"] == []
    assert servo["force_enables"] == 1 and servo["force_disables"] == 1
    # Memory sampled while it ran.
    assert r["rss_kB"] is not None and r["rss_kB"]["samples"] >= 3 and r["rss_kB"]["first"] > 100


def _gil_run(tmp_path, servo: str):
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    from bench.bench_bridge_gil import run_one

    r = run_one(servo, "busy", 2.5, tmp_path)
    cb = r["callback_us"]
    print(f"\n{servo} tick, main thread busy in Python: callback p50/p99/p99.9/max {cb['p50']:.0f}/{cb['p99']:.0f}/"
          f"{cb['p999']:.0f}/{cb['max']:.0f} us, intervals > 2 ms {r['over_2ms']} of {r['intervals']}, "
          f"answered {r['bridge']['answered']}")
    assert r["bridge"]["failed"] is None and r["bridge"]["answered"] >= 0.8 * r["intervals"] > 0
    return r


@pytest.mark.slow  # timing, not accounting: make test-all (make test holds the C tick to the Python one)
def test_a_main_thread_busy_in_python_does_not_delay_the_servo(tmp_path):
    """tools/omni_bridge.py's servo under the stub's real 1 kHz scheduler thread while its main
    thread spins in pure Python, holding the GIL but for the switch interval (0.5 ms, main()'s).
    The C tick (the default) takes no GIL: its callbacks stay as short as the C bridge's (p99.9
    92 us in the hour on a loaded host, 32 us here idle), far from a GIL wait; the Python tick
    waits a switch interval at nearly every tick here (p50 ~590 us, up to 5 ms, and gaps over 2 ms:
    the slow test below). Asserted on the stub's own stamps, with room for this host's noise."""
    r = _gil_run(tmp_path, "c")
    assert r["callback_us"]["p99"] < 250 and r["callback_us"]["p999"] < 1000
    assert r["over_2ms"] <= 5  # the host's own gaps: ~0.1 a second under the soak's load


@pytest.mark.slow
def test_the_python_tick_does_wait_for_a_busy_main_thread(tmp_path):
    """The control: the same with ``--servo python`` fails the bound above (so it can fail)."""
    r = _gil_run(tmp_path, "python")
    assert r["callback_us"]["p50"] > 400  # it waited for the GIL a switch interval (500 us) at most ticks
    assert not (r["callback_us"]["p99"] < 250 and r["callback_us"]["p999"] < 1000)
