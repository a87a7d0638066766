"""The real-time testbed against its timing targets, next to the machine's own noise.

Baselines measured in the same run: the host's scheduling noise (a thread that only spins on the
clock, and how often it loses more than 1 ms), the wake-up lateness of a bare precise timer on
the same event loop, the one-way latency of a bare UDP hop between two processes, and the
testbed's own three-process chain with nothing in it (bench/chain_floor.py: the floor of its
ticks a period late, what no implementation of the design could beat on this host).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from bench.chain_floor import LATE_RATIO_MAX, LATE_RUN_S, LATE_RUNS, LATE_SLACK, chain_floor, late_share_criterion
from bench.loopback import blocking_rtt_us, start_echo, stop_echo
from bench.report import Row

SPIN_S = 2.0
WORK_US = (10.0, 20.0)  # work per tick and per datagram put back in the bare chain


def spin_gap_baseline() -> dict[str, float]:
    """Fraction of time lost to host stalls and gaps > 1 ms per second, spinning on the clock."""
    t_end = time.perf_counter_ns() + int(SPIN_S * 1e9)
    last = time.perf_counter_ns()
    lost = 0
    gaps = 0
    while last < t_end:
        now = time.perf_counter_ns()
        if now - last > 50_000:
            lost += now - last
            if now - last > 1_000_000:
                gaps += 1
        last = now
    return {"lost_fraction": lost / (SPIN_S * 1e9), "gaps_over_1ms_per_s": gaps / SPIN_S}


def timer_baseline(period_s: float = 200e-6, n: int = 5000) -> float:
    """p50 lateness (us) of the hot loop's timer alone: what any release can do at best here."""
    from common.clock import RunClock
    from common.rt.loop import HotLoop

    clock = RunClock(time.monotonic_ns() + 10_000_000)
    late: list[float] = []

    def fire() -> None:
        late.append(clock.now_s() - len(late) * period_s)

    HotLoop(clock, 40e-6, n * period_s, lambda: len(late) * period_s, fire).run()
    return float(np.percentile(np.array(late) * 1e6, 50))


def udp_hop_baseline(n: int = 3000) -> float:
    """p50 one-way latency (us) of a bare loopback UDP hop: half a blocking ping-pong round trip."""
    p, port = start_echo()
    try:
        return blocking_rtt_us(port, n) / 2
    finally:
        stop_echo(p, port)


def chain_rate(f: dict, duration_s: float) -> float:
    """The bare chain's send rate over the wall time its ticks took (as the testbed's summary
    counts it): 1 when it kept real time."""
    return min(duration_s / f["wall_s"], 1.0) if f.get("wall_s") else 0.0


def late_share(summary: dict, rate_hz: float, duration_s: float) -> float:
    """A testbed run's share of ticks a period late, on its worse side (as the bare chain's)."""
    t = summary["timing"]
    return max(t[r]["late_ticks"] for r in ("master", "slave")) / (rate_hz * duration_s)


def late_tick_row(wait: bool, runs: int = LATE_RUNS, run_s: float = LATE_RUN_S) -> Row:
    """The 5 kHz late-tick target: ``runs`` short runs of the bare chain and of the testbed,
    alternated, judged by bench.chain_floor.late_share_criterion (the testbed's median at most
    LATE_RATIO_MAX times the chain's, plus LATE_SLACK): relative to the host, which sets as much
    of the figure as the testbed does."""
    extra = () if wait else ("realtime.wait_budget_ms=0",)
    floor, bed = [], []
    for _ in range(runs):
        floor.append(chain_floor(5000.0, run_s, wait=wait)["late_share"])
        bed.append(late_share(testbed(5000.0, run_s, extra=extra), 5000.0, run_s))
    c = late_share_criterion(bed, floor)
    tag = "5 kHz" + ("" if wait else ", no fate waits")
    spread = f"{min(bed) * 100:.2f}-{max(bed) * 100:.2f} %, the chain {min(floor) * 100:.2f}-{max(floor) * 100:.2f} %"
    return Row(f"{tag}: ticks a period late (worse side), median of {runs} x {run_s:g} s ({spread})",
               c["testbed"] * 100, "%", "the bare chain, same runs", c["floor"] * 100,
               target=f"<= {LATE_RATIO_MAX:g}x + {LATE_SLACK * 100:g} %", ok=c["ok"])


def testbed(rate_hz: float, duration_s: float, delay_s: float = 0.0, extra: tuple[str, ...] = ()) -> dict:
    from testbed.realtime import run_realtime

    model = ["channel.model=delay", f"channel.delay_s={delay_s}"] if delay_s else ["channel.model=ideal"]
    with tempfile.TemporaryDirectory() as d:
        return run_realtime("S3", [*model, *extra, f"traffic.rate_hz={rate_hz}",
                                   "realtime.master_port=47301", "realtime.netem_master_port=47302",
                                   "realtime.netem_slave_port=47303", "realtime.slave_port=47304"],
                            duration_s=duration_s, out_dir=Path(d))


def rows(duration_s: float = 30.0) -> list[Row]:
    noise = spin_gap_baseline()
    timer_p50 = timer_baseline()
    hop_p50 = udp_hop_baseline()
    out = [Row("host noise: time lost by a spinning thread", noise["lost_fraction"] * 100, "%", "none", 0.0),
           Row("host noise: stalls > 1 ms", noise["gaps_over_1ms_per_s"], "/s", "none", 0.0)]
    # What any implementation of the testbed's three-process chain could do at best here, at the
    # 5 kHz rows' rate, with and without the fate waits: the baseline of their ticks a period late.
    floor_s = min(duration_s, 10.0)
    floor = {wait: chain_floor(5000.0, floor_s, wait=wait) for wait in (True, False)}
    floor_rate = {wait: chain_rate(f, floor_s) * 100 for wait, f in floor.items()}
    for wait, f in floor.items():
        tag = "5 kHz floor, the bare chain" + ("" if wait else ", no fate waits")
        out.append(Row(f"{tag} (bench/chain_floor.py): ticks a period late", f["late_share"] * 100, "%",
                       "none", 0.0))
        out.append(Row(f"{tag}: CPU of the three processes", f["cpu_cores"], "cores", "one core", 1.0))
        out.append(Row(f"{tag}: achieved send rate", floor_rate[wait], "%", "target rate", 100.0))
    # The budget of a hot path here: the same chain with work put back in (CPU burnt before each
    # send, per tick and per relayed datagram). The testbed's hot path adds ~20 us per tick and
    # ~22 us per datagram (docs/realtime.md); where these rows stay near the bare chain's own, a cheaper
    # one would meet the late-tick target (late_tick_row).
    for work_us in WORK_US:
        f = chain_floor(5000.0, floor_s, wait=True, work_us=(work_us, work_us))
        out.append(Row(f"5 kHz, the bare chain + {work_us:g} us per tick and per datagram: ticks a period late",
                       f["late_share"] * 100, "%", "the bare chain", floor[True]["late_share"] * 100))
    # The default (receivers wait for packet fates: the run may fall behind the clock, never away
    # from the twin), and at 5 kHz the transport alone (no waits), to show which one costs the time.
    for rate, extra in ((1000.0, ()), (5000.0, ()), (5000.0, ("realtime.wait_budget_ms=0",))):
        s = testbed(rate, duration_s, extra=extra)
        t = s["timing"]
        tag = f"{rate / 1000:g} kHz" + (", no fate waits" if extra else "")
        rate_frac = min(t["master"]["achieved_rate_fraction"], t["slave"]["achieved_rate_fraction"])
        # at 5 kHz against the bare chain's: whether the host or the hot path sets the pace
        base = ("the bare chain", floor_rate[not extra]) if rate == 5000.0 else ("target rate", 100.0)
        out.append(Row(f"{tag}: achieved send rate (worse side)", rate_frac * 100, "%", *base, target=">= 99.8"))
        unexplained = sum(p["unexplained"] for p in s["packets"].values())
        out.append(Row(f"{tag}: unexplained losses", unexplained, "pkts", "packets sent",
                       sum(p["sent"] for p in s["packets"].values()), target="<= 0"))
        res = t["netem"]["residence_us"]
        out.append(Row(f"{tag}: relay residence p99 (read -> sent)", res["p99"], "us", "bare UDP hop p50", hop_p50,
                       target="<= 100"))
        kres = t["netem"]["kernel_residence_us"]
        out.append(Row(f"{tag}: relay residence p99 (kernel arrival -> sent)", kres["p99"], "us", "bare UDP hop p50",
                       hop_p50))
        lat = s["latency_us"]["m2s"]
        out.append(Row(f"{tag}: master->slave latency p50", lat["p50"], "us", "bare UDP hop p50", hop_p50,
                       target="<= 100"))
        out.append(Row(f"{tag}: CPU of the three processes", t["cpu_total_cores"], "cores", "one core", 1.0,
                       target="<= 1"))
        # No target in the issue, but what a saturated vCPU costs shows here first: ticks sent late
        # (the cores still compute at the intended instants; the packets leave late).
        err = t["master"]["send_error_us"]
        period_us = 1e6 / rate
        out.append(Row(f"{tag}: master send lateness p99", err["p99"], "us", "one period", period_us))
        late = late_share(s, rate, duration_s) * 100
        if rate == 5000.0:  # against the floor: what is the testbed's, and what is the host's
            f = floor[not extra]
            out.append(Row(f"{tag}: ticks a period late or more (worse side), this run", late, "%", "the bare chain",
                           f["late_share"] * 100))
            # the target, over several short runs of each (one stall in one long run decided it)
            out.append(late_tick_row(wait=not extra))
        else:
            out.append(Row(f"{tag}: ticks a period late or more (worse side)", late, "%", "none", 0.0))
        out.append(Row(f"{tag}: ready after launch", s["ready_s"], "s", "2 s target", 2.0, target="<= 2"))
    # Releases on the precise timer: every packet held 2 ms by the channel, 5 kHz each way.
    s = testbed(5000.0, floor_s, delay_s=2e-3)
    # in real time or not: a run behind the clock hands the netem frames already due (released at
    # once), which flatters the release error
    t = s["timing"]
    out.append(Row("5 kHz, 2 ms delay: achieved send rate (worse side)",
                   min(t[r]["achieved_rate_fraction"] for r in ("master", "slave")) * 100, "%", "target rate", 100.0))
    rel = s["timing"]["netem"]["release_error_us"]
    out.append(Row("5 kHz, 2 ms delay: netem release error p50", rel["p50"], "us", "bare timer p50", timer_p50,
                   target="<= 50"))
    out.append(Row("5 kHz, 2 ms delay: netem release error p99", rel["p99"], "us", "bare timer p50", timer_p50,
                   target="<= 1000"))
    return out
