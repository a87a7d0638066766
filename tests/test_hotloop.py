"""The real-time shells' machinery: the hot loop, its scheduling, where the processes run, the epoch."""

from __future__ import annotations

import errno
import os
import socket
import threading
import time

import pytest

from common.clock import RunClock
from common.errors import ConfigError
from common.rt.loop import KERNEL_TICK_LCM_NS, NICE_FALLBACK, HotLoop, quiet_tick_epoch_ns, sched_policy
from common.rt.params import RealtimeParams
from netem.channel_sim import releases_on_arrival
from testbed.placement import placement_cpus, placement_warning, wakeups_per_s
from testbed.scenario import load_scenario


def _tick_phase(t0_ns: int, period_s: float) -> float:
    """Where a kernel tick (a multiple of every HZ period) falls in the run's control period."""
    P = int(round(period_s * 1e9))
    return ((KERNEL_TICK_LCM_NS - t0_ns) % P) / P


@pytest.mark.parametrize("period_s, slave_phase, quiet", [
    (1e-3, 0.5, 0.35),  # two equal gaps, (0.2, 0.5) and (0.7, 1.0): the first one's middle
    (200e-6, 0.5, 0.35),
    (1e-3, 0.0, 0.6),  # both send at once: the one gap (0.2, 1.0)
    (1e-3, 0.3, 0.75),  # gaps (0.2, 0.3) and (0.5, 1.0): the larger
])
def test_the_kernel_tick_lands_in_the_quiet_part_of_the_period(period_s, slave_phase, quiet):
    for not_before in (0, 123_456_789, 5 * KERNEL_TICK_LCM_NS + 1):
        t0 = quiet_tick_epoch_ns(not_before, period_s, slave_phase)
        assert not_before <= t0 < not_before + KERNEL_TICK_LCM_NS + int(period_s * 1e9)
        assert _tick_phase(t0, period_s) == pytest.approx(quiet, abs=1e-6)


def test_wakeup_budget_decides_whether_the_three_share_a_vcpu(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {2, 5})
    rt = RealtimeParams()
    assert wakeups_per_s(5000, True) == 20_000 and wakeups_per_s(5000, False) == 30_000
    shared = {r: {5} for r in ("master", "netem", "slave")}
    spread = {"master": {2}, "slave": {2}, "netem": {5}}
    assert placement_cpus(rt, 5000, on_arrival=True) == spread  # 20 000 wake-ups/s
    assert placement_cpus(rt, 2500, on_arrival=True) == shared  # 10 000
    assert placement_cpus(rt, 2000, on_arrival=False) == spread  # the netem wakes twice per packet: 12 000
    assert placement_cpus(rt, 1000, on_arrival=False) == shared
    assert placement_cpus(RealtimeParams(placement="spread"), 1000, True) == spread
    assert placement_cpus(RealtimeParams(placement="shared"), 10_000, False) == shared
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {3})  # a user's taskset to one vCPU
    assert placement_cpus(rt, 5000, on_arrival=False) == {r: {3} for r in ("master", "netem", "slave")}


@pytest.mark.parametrize("overrides, expected", [
    (["channel.model=ideal"], True),
    ([], True),  # S3: phy with no delay
    (["channel.model=delay", "channel.delay_s=0.002"], False),
    (["channel.jitter_s=0.001"], False),
    (["channel.model=dcf"], False),  # airtime
    (["channel.model=retry"], False),
])
def test_which_channels_release_a_frame_the_moment_it_arrives(overrides, expected):
    assert releases_on_arrival(load_scenario("S3", overrides).channel) is expected


def test_a_delay_schedule_also_holds_frames():
    scn = load_scenario("fig8-ramp")
    has_delay_ramp = scn.channel.schedule.get("delay_s") is not None
    assert releases_on_arrival(scn.channel) is (not has_delay_ramp and scn.channel.delay_s == 0)


def _refuse(*args, **kwargs):
    raise PermissionError(errno.EPERM, "Operation not permitted")


def test_fifo_refused_is_a_one_line_config_error(monkeypatch):
    monkeypatch.setattr(os, "sched_setscheduler", _refuse)
    with pytest.raises(ConfigError, match="realtime.priority"):
        sched_policy("netem", "fifo")()


def test_auto_without_fifo_lowers_master_and_slave_only(monkeypatch):
    monkeypatch.setattr(os, "sched_setscheduler", _refuse)
    niced: list[tuple[int, int]] = []
    monkeypatch.setattr(os, "setpriority", lambda which, who, prio: niced.append((who, prio)))
    assert sched_policy("master", "auto")() == f"nice:{NICE_FALLBACK}"
    assert niced == [(threading.get_native_id(), NICE_FALLBACK)]  # this thread, not the process
    assert sched_policy("netem", "auto")() == "normal" and len(niced) == 1


def test_with_fifo_only_the_netem_takes_it(monkeypatch):
    # Master and slave under SCHED_FIFO too would put 95 % of a vCPU in the real-time class at
    # 5 kHz, and the kernel throttles that: 50 ms of every second with all three stopped.
    calls: list[tuple[int, int]] = []

    def setscheduler(pid, policy, param):
        calls.append((policy, param.sched_priority))

    monkeypatch.setattr(os, "sched_setscheduler", setscheduler)
    monkeypatch.setattr(os, "sched_getscheduler", lambda pid: os.SCHED_OTHER)
    monkeypatch.setattr(os, "sched_getparam", lambda pid: os.sched_param(0))
    monkeypatch.setattr(os, "setpriority", lambda *a: pytest.fail("no nice when SCHED_FIFO is there"))
    assert sched_policy("netem", "auto")() == "fifo:3"
    assert calls == [(os.SCHED_FIFO, 3)]
    calls.clear()
    assert sched_policy("master", "auto")() == "normal" and sched_policy("slave", "fifo")() == "normal"
    assert all(policy != os.SCHED_FIFO or prio == 1 for policy, prio in calls)  # only the permission probe


def test_normal_leaves_the_scheduler_alone(monkeypatch):
    monkeypatch.setattr(os, "sched_setscheduler", lambda *a: pytest.fail("must not be called"))
    assert sched_policy("slave", "normal")() == "normal"


def test_run_clock_keeps_bound_methods_right_across_the_epoch_change():
    # The netem binds clock.now_s into its socket callbacks before START moves the epoch.
    clock = RunClock(time.monotonic_ns() - 10_000_000_000)
    now_s = clock.now_s
    assert now_s() > 9.0
    clock.set_epoch(time.monotonic_ns())
    assert abs(now_s()) < 1.0


def test_hot_loop_calls_each_deadline_once_in_order_and_ends_at_end_s():
    clock = RunClock(time.monotonic_ns())
    period = 1e-3
    fired: list[float] = []
    hot = HotLoop(clock, 50e-6, 0.02, lambda: len(fired) * period if len(fired) < 10 else None,
                  lambda: fired.append(clock.now_s()))
    flushes: list[float] = []
    hot.every(0.005, lambda: flushes.append(clock.now_s()))
    hot.run()
    assert len(fired) == 10
    # never early: the last stretch is spun, so each call is at or after its deadline
    assert all(t >= k * period for k, t in enumerate(fired))
    assert clock.now_s() >= 0.02  # it waited for end_s with nothing left to do
    assert 3 <= len(flushes) <= 4  # at 5, 10, 15 (and 20) ms


def test_a_loop_behind_its_schedule_still_flushes_and_reports():
    """Each tick takes two periods, so a deadline is always due: housekeeping (the traces' flush,
    the status line) must still run, once it is a whole period overdue -- it waited for the loop
    to catch up, which a host that cannot carry the rate never does."""
    clock = RunClock(time.monotonic_ns())
    period = 1e-3
    ticks: list[int] = []

    def slow_tick() -> None:
        ticks.append(1)
        time.sleep(2 * period)

    hot = HotLoop(clock, 0.0, 0.3, lambda: len(ticks) * period, slow_tick)
    flushes: list[float] = []
    hot.every(0.05, lambda: flushes.append(clock.now_s()))
    hot.run()
    assert len(ticks) * period < 0.2  # behind the clock the whole run
    assert len(flushes) >= 2 and flushes[0] < 0.2  # about every 0.05 s once 0.05 s overdue


def test_hot_loop_reads_a_socket_and_stops_from_another_thread():
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    a.setblocking(False)
    got: list[bytes] = []
    clock = RunClock(time.monotonic_ns())
    hot = HotLoop(clock, 0.0, 30.0, lambda: None, lambda: None)
    hot.add_reader(a, lambda: got.append(a.recv(64)))
    stopped = threading.Event()
    hot.start(on_exit=stopped.set)
    b.send(b"one")
    b.send(b"two")
    deadline = time.monotonic() + 5
    while len(got) < 2 and time.monotonic() < deadline:
        time.sleep(0.001)
    hot.stop()
    assert stopped.wait(5), "stop() must wake the loop out of its wait"
    hot.join()
    assert got == [b"one", b"two"]
    a.close()
    b.close()


def test_what_the_hot_thread_dies_of_is_raised_by_join():
    clock = RunClock(time.monotonic_ns())

    def boom() -> None:
        raise RuntimeError("core bug")

    hot = HotLoop(clock, 0.0, 1.0, lambda: 0.0, boom)
    done = threading.Event()
    hot.start(on_exit=done.set)
    assert done.wait(5)
    with pytest.raises(RuntimeError, match="core bug"):
        hot.join()


def test_a_deadline_that_never_moves_fails_instead_of_spinning():
    clock = RunClock(time.monotonic_ns())
    calls: list[int] = []
    hot = HotLoop(clock, 0.0, 5.0, lambda: 0.0, lambda: calls.append(1))  # served, but still due
    with pytest.raises(RuntimeError, match="stays due"):
        hot.run()
    assert len(calls) == 1001


def test_forcing_one_vcpu_past_the_budget_is_warned_about():
    def warning(overrides: list[str]) -> str | None:
        scn = load_scenario("S3", overrides)
        return placement_warning(scn.realtime, scn.traffic.rate_hz, releases_on_arrival(scn.channel))

    assert "30000 wake-ups/s" in warning(["traffic.rate_hz=5000", "channel.model=delay", "channel.delay_s=0.002",
                                          "realtime.placement=shared"])
    assert "20000 wake-ups/s" in warning(["traffic.rate_hz=5000", "realtime.placement=shared"])
    assert warning(["traffic.rate_hz=2500", "realtime.placement=shared"]) is None
    assert warning(["traffic.rate_hz=5000", "channel.model=delay", "channel.delay_s=0.002"]) is None  # auto spreads
