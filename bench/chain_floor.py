"""The floor of the testbed's timing on this host: its three-process chain with nothing in it.

A master, a netem and a slave, each a process of its own, on loopback UDP with the testbed's
sockets, datagram size, placement (testbed/placement.py), scheduling (the netem's SCHED_FIFO, or
nice for the others: common/rt/loop.py `sched_policy`), timer slack, epoch
(`quiet_tick_epoch_ns`) and tick schedule (absolute deadlines, a late tick runs at once), and the
same causal dependency and conservative wait: the slave's tick at t needs the master's packet of t,
the master's tick at t needs the slave's of t - P/2, and a tick whose packet is not there yet waits
on its socket for it. What it leaves out is everything the model does: no core, no check, no
trace, ~5 us of Python per tick. So what it measures -- ticks a period late, CPU -- is what any
implementation of this design could do at best on this host, however cheap its hot path; `make
bench` compares the testbed's own figures with it (bench/bench_realtime.py).

``work_us`` puts work back in, as CPU burnt before each send: (per tick of the master and the
slave, per datagram the relay forwards). What it stays on time with is the budget a hot path has
on this host (the testbed's adds ~20 us per tick and ~22 us per datagram: docs/realtime.md).

The relay is the zero-delay channel (`ideal`), which is what the 5 kHz rows of the bench run.

``late_share_criterion`` is the bench's 5 kHz late-tick target, relative to this chain: how often
a tick is a period late is the host's as much as the testbed's (on one quiet 2-vCPU VM the bare
chain was 1.0-1.5 % late and the testbed 0.8-1.7 %, where this one's benches had the chain at
0.2-0.65 %), so an absolute "< 1 %" judged the host.
"""

from __future__ import annotations

import json
import os
import select
import socket
import struct
import time
from collections.abc import Sequence
from statistics import median
from typing import Any

from common.rt.loop import open_udp, quiet_tick_epoch_ns, sched_policy, set_timer_slack_ns
from testbed.placement import placement_cpus
from testbed.scenario import load_scenario

HOST = "127.0.0.1"
START_DELAY_S = 0.5
WAIT_CAP_S = 0.1  # a lost datagram (none on loopback) must not hang the bench
STOP = b"stop"
PORTS = (47321, 47322, 47323, 47324)  # beside the bench testbed's 47301-47304
_HEAD = struct.Struct("<Iq")  # seq, intended tick (ns): what the chain needs of a datagram


def _burn(ns: int) -> None:
    """Spend ``ns`` of CPU (and wall time): the work of a hot path, without its objects."""
    if ns > 0:
        end = time.perf_counter_ns() + ns
        while time.perf_counter_ns() < end:
            pass


def _relay(ports: dict[str, int], rcvbuf_B: int, end_ns: int, cpus: set[int], priority: str,
           work_ns: int) -> dict[str, Any]:
    os.sched_setaffinity(0, cpus)
    set_timer_slack_ns(1)
    sched = sched_policy("netem", priority)()
    a, b = open_udp(HOST, ports["netem_master"], rcvbuf_B), open_udp(HOST, ports["netem_slave"], rcvbuf_B)
    to_slave, to_master = (HOST, ports["slave"]), (HOST, ports["master"])
    n = 0
    cpu0 = time.process_time()
    while time.monotonic_ns() < end_ns:
        ready, _, _ = select.select([a, b], [], [], 0.05)
        for s in ready:  # one datagram per readiness, as the netem's reader
            data = s.recv(65536)
            if data == STOP:
                return {"relayed": n, "cpu_s": time.process_time() - cpu0, "scheduling": sched}
            _burn(work_ns)
            (b if s is a else a).sendto(data, to_slave if s is a else to_master)
            n += 1
    return {"relayed": n, "cpu_s": time.process_time() - cpu0, "scheduling": sched}


def _ticker(role: str, port: int, peer: tuple[str, int], t0_ns: int, period_ns: int, offset_ns: int,
            needs_lag: int, n_ticks: int, size_B: int, rcvbuf_B: int, cpus: set[int], priority: str,
            wait: bool, work_ns: int) -> dict[str, Any]:
    os.sched_setaffinity(0, cpus)
    set_timer_slack_ns(1)
    sched = sched_policy(role, priority)()
    s = open_udp(HOST, port, rcvbuf_B)  # non-blocking: each tick drains what is there
    pad = bytes(size_B - _HEAD.size)
    newest, late, waits = -1, 0, 0
    ns = time.monotonic_ns
    cpu0 = time.process_time()
    for k in range(n_ticks):
        deadline = t0_ns + offset_ns + k * period_ns
        now = ns()
        if deadline > now:
            time.sleep((deadline - now) * 1e-9)
        need = k - needs_lag  # the peer's newest tick this one depends on
        while True:
            try:
                while True:
                    newest = _HEAD.unpack_from(s.recv(65536))[0]
            except BlockingIOError:
                pass
            if newest >= need or not wait:
                break
            waits += 1
            if not select.select([s], [], [], WAIT_CAP_S)[0]:
                break
        _burn(work_ns)
        s.sendto(_HEAD.pack(k, deadline) + pad, peer)
        if ns() >= deadline + period_ns:
            late += 1
    return {"ticks": n_ticks, "late_ticks": late, "waits": waits, "cpu_s": time.process_time() - cpu0,
            "scheduling": sched}


def _fork(fn: Any, *args: Any) -> tuple[int, int]:
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: run, write the result, and leave without the parent's atexit
        os.close(r)
        try:
            out = fn(*args)
        except BaseException as e:  # noqa: BLE001 -- said to the parent, which raises it
            out = {"error": f"{type(e).__name__}: {e}"}
        os.write(w, json.dumps(out).encode())
        os._exit(0)
    os.close(w)
    return pid, r


def chain_floor(rate_hz: float, duration_s: float, wait: bool = True,
                ports_: tuple[int, ...] = PORTS, work_us: tuple[float, float] = (0.0, 0.0)) -> dict[str, Any]:
    """Run the bare chain at ``rate_hz`` for ``duration_s``; the three processes' figures, and the
    worse side's share of ticks a period late (``late_share``) and the three's CPU in cores.
    ``ports_``: the master's, the netem's two (master side, slave side), the slave's. ``work_us``:
    CPU spent per tick and per relayed datagram (module docstring)."""
    tick_ns, relay_ns = (int(round(w * 1e3)) for w in work_us)
    scn = load_scenario("S3", [f"traffic.rate_hz={rate_hz}", "channel.model=ideal"])
    rt, traffic = scn.realtime, scn.traffic
    period_ns = int(round(traffic.period_s * 1e9))
    n = int(round(duration_s * rate_hz))
    cpus = placement_cpus(rt, rate_hz, on_arrival=True) or {r: set(os.sched_getaffinity(0)) for r in
                                                              ("master", "netem", "slave")}
    ports = dict(zip(("master", "netem_master", "netem_slave", "slave"), ports_, strict=True))
    t0_ns = quiet_tick_epoch_ns(time.monotonic_ns() + int(START_DELAY_S * 1e9), traffic.period_s,
                                traffic.slave_t0_s / traffic.period_s)
    slave_offset_ns = int(round(traffic.slave_t0_s * 1e9))
    end_ns = t0_ns + n * period_ns + int(5 * duration_s * 1e9) + 10**9  # a stop datagram ends it first
    size, buf = traffic.payload_B, rt.rcvbuf_B
    children = [
        ("netem", _fork(_relay, ports, buf, end_ns, cpus["netem"], rt.priority, relay_ns)),
        ("slave", _fork(_ticker, "slave", ports["slave"], (HOST, ports["netem_slave"]), t0_ns, period_ns,
                        slave_offset_ns, 0, n, size, buf, cpus["slave"], rt.priority, wait, tick_ns)),
        ("master", _fork(_ticker, "master", ports["master"], (HOST, ports["netem_master"]), t0_ns, period_ns,
                         0, 1, n, size, buf, cpus["master"], rt.priority, wait, tick_ns)),
    ]
    out: dict[str, Any] = {}
    wall0 = time.monotonic_ns()
    for role, (pid, r) in (children[2], children[1], children[0]):
        if role == "netem":  # both tickers are done: the relay has nothing more to carry
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.sendto(STOP, (HOST, ports["netem_master"]))
        with os.fdopen(r) as fh:
            text = fh.read()
        os.waitpid(pid, 0)
        out[role] = json.loads(text) if text else {"error": "no result"}
        if role == "master":
            out["wall_s"] = (time.monotonic_ns() - max(wall0, t0_ns)) * 1e-9
    errors = [f"{r}: {v['error']}" for r, v in out.items() if isinstance(v, dict) and "error" in v]
    if errors:
        raise RuntimeError("; ".join(errors))
    span = max(out["wall_s"], duration_s)
    out["late_share"] = max(out[r]["late_ticks"] for r in ("master", "slave")) / n
    out["cpu_cores"] = sum(out[r]["cpu_s"] for r in ("master", "slave", "netem")) / span
    return out


# The 5 kHz late-tick target (bench/bench_realtime.py, docs/realtime.md "Timing targets"): over
# LATE_RUNS short runs, each of the bare chain and of the testbed, alternated so that the host's
# minute weighs on both alike, the testbed's median share of ticks a period late is at most
# LATE_RATIO_MAX times the bare chain's median, plus LATE_SLACK.
LATE_RUNS = 5
LATE_RUN_S = 4.0
LATE_RATIO_MAX = 1.5  # the testbed then costs at most half as much again as the design does here
# A share of the ticks below which two small counts' ratio is noise: one 4 ms host stall in a 4 s
# run at 5 kHz makes 20 ticks (0.1 %) late, in whichever of the two it falls; without it a floor of
# 0 % (a quiet host) would ask the testbed for no late tick at all.
LATE_SLACK = 0.001


def late_share_criterion(testbed: Sequence[float], floor: Sequence[float], max_ratio: float = LATE_RATIO_MAX,
                         slack: float = LATE_SLACK) -> dict[str, Any]:
    """The testbed's shares of ticks a period late (fractions, one per run) against the bare
    chain's from the same session: the median of each (one stall in one run moves neither), their
    ratio (None where the chain had none late), the bound ``max_ratio * floor + slack`` on the
    testbed's median, and whether it holds (``ok``)."""
    if not testbed or not floor:
        raise ValueError("late_share_criterion: needs at least one run of each")
    t, f = median(testbed), median(floor)
    bound = max_ratio * f + slack
    return {"testbed": t, "floor": f, "ratio": t / f if f > 0 else None, "bound": bound, "ok": t <= bound,
            "runs": (len(testbed), len(floor))}
