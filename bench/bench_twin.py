"""The virtual-time closed loop: how much faster than real time a 10 s trial at 1 kHz runs, against
the twin as it was before issue 12, in the same run.

The baseline is a verbatim copy of the loop ``testbed.twin.run_cores`` had before issue 12 (every
frame through ``offer``/``advance``, one ``Frame`` and ``Delivery`` per packet) and of its trace
conversion (``np.asarray`` on the rows), on the same cores and the same scenario -- so the ratio is
what the new stepping buys (planned fates, no per-packet channel calls, ``fromiter``); what the
cores themselves gained since is in both. The two are timed alternately (best of ``repeats``
each), so a busy neighbour slows both alike; both give the same indices (checked here).

The rows per scheme (issue 26: >= 500x for every scheme) time the twin's trial against the loop
it had when that issue was filed, the cores ticked one by one from Python (``COMPILED_LOOP``
False), in the same run; what the cores gained since is again in both.
"""

from __future__ import annotations

import contextlib
import os
import time

import numpy as np

from bench.report import Row


def _pin_one_core() -> None:
    # "on one core": the loop is single-threaded anyway; pinning keeps numba/BLAS from spreading.
    if hasattr(os, "sched_setaffinity"):
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


def rows(repeats: int = 5) -> list[Row]:
    before = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    _pin_one_core()
    try:
        return _rows(repeats)
    finally:  # the benchmarks after this one (the testbed's processes inherit it) must not be pinned
        if before is not None:
            os.sched_setaffinity(0, before)


def _baseline_run_cores(cores, t_end_s: float, payload_B: int) -> None:
    """testbed.twin.run_cores before issue 12, verbatim (less the docstring)."""
    from netem.link import Direction, Frame

    SIMULTANEOUS_S = 1e-12  # noqa: N806 - the module constant it read
    master, slave, channel = cores.master, cores.slave, cores.channel
    m2s, s2m = Direction.M2S, Direction.S2M

    def deliver(dvs) -> None:
        for dv in dvs:
            f = dv.frame
            if f.direction is m2s:
                slave.on_master_state(f.payload, dv.t_s)
            else:
                master.on_slave_state(f.payload, dv.t_s)

    def pump(t: float) -> None:
        tc = channel.next_deadline_s()
        if tc is not None and tc <= t + SIMULTANEOUS_S:
            deliver(channel.advance(t + SIMULTANEOUS_S))

    eps = SIMULTANEOUS_S
    t_stop = t_end_s - eps
    next_deadline, advance, offer = channel.next_deadline_s, channel.advance, channel.offer
    master_tick, slave_tick = master.tick, slave.tick
    while True:
        tm = master.next_deadline_s()
        ts = slave.next_deadline_s()
        tc = next_deadline()
        t = tm if tm < ts else ts
        if tc is not None and tc < t:
            t = tc
        if t >= t_stop:
            break
        te = t + eps
        if tc is not None and tc <= te:
            deliver(advance(te))
        if tm <= te:
            msg = master_tick(t)
            offer(Frame(m2s, msg.seq, t, payload_B, msg), t)
            pump(t)
        if ts <= te:
            smsg = slave_tick(t)
            offer(Frame(s2m, smsg.seq, t, payload_B, smsg), t)


def _baseline_trial(scn, seed: int):
    """run_trial(keep_traces=True) before issue 12: build, the old loop, np.asarray, indices."""
    from master.core import MASTER_TRACE_COLUMNS
    from slave.core import SLAVE_TRACE_COLUMNS
    from testbed.twin import build_cores, columns, indices_from_traces

    cores = build_cores(scn, seed)
    _baseline_run_cores(cores, scn.duration_s, scn.traffic.payload_B)

    assert cores.master.trace is not None and cores.slave.trace is not None
    return indices_from_traces(scn, columns(cores.master.trace, MASTER_TRACE_COLUMNS),
                               columns(cores.slave.trace, SLAVE_TRACE_COLUMNS))


def measure(repeats: int = 5, names: tuple[str, ...] = ("S3", "bernoulli20")) -> list[dict]:
    from testbed.scenario import load_scenario
    from testbed.twin import run_trial

    out = []
    for name in names:
        scn = load_scenario(name, ["duration_s=10"])
        run_trial(scn, duration_s=0.2)  # compile / load the numba cache outside the timing
        new, old, new_cpu, old_cpu = [], [], [], []
        idx_new = idx_old = None
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            idx_old = _baseline_trial(scn, scn.seed)
            t1, c1 = time.perf_counter(), time.process_time()
            idx_new = run_trial(scn).indices
            t2, c2 = time.perf_counter(), time.process_time()
            old.append(t1 - t0)
            new.append(t2 - t1)
            old_cpu.append(c1 - c0)
            new_cpu.append(c2 - c1)
        assert idx_new is not None and idx_old is not None
        same = np.allclose(list(idx_new.as_dict().values()), list(idx_old.as_dict().values()), rtol=1e-9)
        out.append({"scenario": name, "new_s": min(new), "old_s": min(old), "new_all": new, "old_all": old,
                    "new_cpu_s": min(new_cpu), "old_cpu_s": min(old_cpu), "same_indices": bool(same)})
    return out


#: every scheme on S3's task, with what it needs of the payload (docs/schemes.md)
SCHEMES = {"pf": (), "pp": ("control.scheme=pp",),
           "wave": ("control.scheme=wave", "control.loss_handling=passive"),
           "tdpa": ("control.scheme=tdpa", "traffic.payload_B=56"),
           "4ch": ("control.scheme=4ch", "traffic.payload_B=56")}


def measure_schemes(repeats: int = 5) -> dict[str, dict[str, list[float]]]:
    """A 10 s trial of S3 per scheme, no traces kept (a study's trial), each timed with the twin's
    loop and with the loop the twin had when issue 26 was filed (`testbed.twin.COMPILED_LOOP`
    False: the cores' compiled ticks called one by one from Python, the operator asked at each
    tick; bit for bit the same trial, tests/test_twin_speed.py), the schemes and the two loops
    alternated so that a busy neighbour slows all alike: the wall times of each."""
    from testbed import twin
    from testbed.scenario import load_scenario

    scns = {k: load_scenario("S3", [*v, "duration_s=10"]) for k, v in SCHEMES.items()}
    for scn in scns.values():
        twin.run_trial(scn, duration_s=0.2, keep_traces=False)  # compiled / loaded outside the timing
    times: dict[str, dict[str, list[float]]] = {k: {"new": [], "old": []} for k in scns}
    try:
        for _ in range(repeats):
            for k, scn in scns.items():
                for loop, compiled in (("new", True), ("old", False)):
                    twin.COMPILED_LOOP = compiled
                    times[k][loop].append(twin.run_trial(scn, keep_traces=False).wall_s)
    finally:
        twin.COMPILED_LOOP = True
    return times


def _rows(repeats: int) -> list[Row]:
    out = []
    for k, ts in measure_schemes(repeats).items():
        new, old = ts["new"], ts["old"]
        spread = f"{10.0 / max(new):.0f}-{10.0 / min(new):.0f}x over {repeats}"
        out.append(Row(f"twin 10 s trial of S3, scheme {k}: x real time (best of {repeats}; {spread})",
                       10.0 / min(new), "x", "the loop at issue 26 (Python ticks), same run", 10.0 / min(old),
                       target=">= 500"))
    for r in measure(repeats):
        x_new, x_old = 10.0 / r["new_s"], 10.0 / r["old_s"]
        out.append(Row(f"twin 10 s trial, 1 kHz, {r['scenario']}: x real time (best of {repeats})", x_new, "x",
                       "pre-issue-12 loop, same run", x_old, target=">= 200"))
    return out


def main() -> int:
    _pin_one_core()
    for r in measure(7):
        spread = f"new {min(r['new_all']) * 1e3:.1f}-{max(r['new_all']) * 1e3:.1f} ms, old " \
                 f"{min(r['old_all']) * 1e3:.1f}-{max(r['old_all']) * 1e3:.1f} ms"
        print(f"{r['scenario']:12s} new {10 / r['new_s']:6.1f}x real time   pre-issue-12 loop {10 / r['old_s']:6.1f}x"
              f"   ratio {r['old_s'] / r['new_s']:.2f}   ({spread}; same indices: {r['same_indices']})")
        print(f"{'':12s} CPU time: new {10 / r['new_cpu_s']:6.1f}x, pre-issue-12 loop {10 / r['old_cpu_s']:6.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
