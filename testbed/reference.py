"""The reference verdict of a wall-clock run: the twin, on the run's seed, fed the run's own packet fates.

`teleop run` calls `reference_for_run` after the processes stop. The twin's cores are the very
objects the processes ran; what differs is only the channel: instead of drawing, `ReplayChannel`
gives each frame the fate the real-time netem recorded for it (fates.npz, every segment of a
restarted netem), and a frame the netem never saw (a kernel overflow, the netem down) is lost.
With causal time (docs/realtime.md) the netem decides on the intended offer instants, so for every
model but ``dcf`` the recorded fates are the twin's own draws and the reference equals ``teleop sim``
on the same seed; for ``dcf`` it is the twin's response to the fates the wall clock produced.

An external role (``realtime.external``) is replayed from the datagrams the netem recorded from it
(testbed/external.py), so the reference is the testbed's own other role against the very data the
outside process sent, through the same fates.

Stimulus: a scripted or replayed operator is a pure function of time and seed, so the scenario
itself reproduces it; a device is replayed from the run's operator.csv as a stimulus (x_m is the
recording), which is what the device did.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from common.records import read_columns_csv
from common.schema import to_plain
from master.core import MASTER_TRACE_COLUMNS
from master.recording import OPERATOR_FILE, replay_overrides
from netem.fates import DELIVERED, OUTCOMES
from netem.link import Direction
from netem.link_trace import from_fate_files, from_fates
from netem.models.trace import NOT_OFFERED, TraceChannel
from netem.trace import fate_files
from slave.core import SLAVE_TRACE_COLUMNS
from testbed.energy import audit, judged
from testbed.external import replay_external
from testbed.scenario import Scenario, apply_override, scenario_from_plain
from testbed.twin import aligned_indices, build_cores, columns, indices_from_traces, one_way_delays_s, run_cores

_DELIVERED = OUTCOMES.index(DELIVERED)


class ReplayChannel(TraceChannel):
    """The recorded fates replayed exactly: ``fates[(direction, seq)] = (outcome, t_deliver_s)``,
    each frame delivered at its recorded instant; a frame with no record is lost as ``not_offered``
    (the channel model ``trace``'s own class, netem/models/trace.py, in its exact mode)."""

    def __init__(self, fates: dict[tuple[int, int], tuple[int, float]]) -> None:
        super().__init__(from_fates(fates), 0.0, None)

    @classmethod
    def from_files(cls, paths: list[Path]) -> ReplayChannel:
        self = cls.__new__(cls)
        TraceChannel.__init__(self, from_fate_files(str(paths[0]) if paths else "fates", "run", paths), 0.0, None)
        return self


def reference_scenario(scn: Scenario, run_dir: Path) -> Scenario:
    """The scenario the reference twin runs: the run's, with a device replaced by its recording."""
    if scn.operator.source != "device":
        return scn
    data = to_plain(scn)
    for a in replay_overrides(run_dir / OPERATOR_FILE, "stimulus"):
        apply_override(data, a)
    return scenario_from_plain(data)


def run_reference(scn: Scenario, run_dir: Path, duration_s: float | None = None) -> dict[str, Any]:
    """The twin on the run's seed and recorded fates: {indices, region, binding, loss, wall_s, ...}.

    ``duration_s``: how long the wall-clock run actually ran (a run stopped early is compared over
    the time it covered)."""
    files = fate_files(run_dir)
    if not files:
        return {"available": False, "why": "no fate trace (fates.npz) in the run directory"}
    ref = reference_scenario(scn, run_dir)
    T = scn.duration_s if duration_s is None else duration_s
    cores = build_cores(ref, scn.seed)
    channel = ReplayChannel.from_files(files)
    cores.channel = channel
    # An external role (testbed/external.py) cannot be re-run: it is replayed from what it sent.
    replay_external(cores, scn, run_dir)
    w0 = time.perf_counter()
    run_cores(cores, T)
    wall = time.perf_counter() - w0
    assert cores.master.trace is not None and cores.slave.trace is not None
    m = columns(cores.master.trace, MASTER_TRACE_COLUMNS)
    s = columns(cores.slave.trace, SLAVE_TRACE_COLUMNS)
    if len(m["t_s"]) < 3 or len(s["t_s"]) < 3:
        return {"available": False, "why": f"the run covered only {T:.3g} s"}
    idx = indices_from_traces(ref, m, s)
    th = ref.indices.thresholds
    shift = one_way_delays_s(channel.stats)
    en = audit(m, s, ref.traffic.period_s) if "fport_N" in m else None
    region, binding = judged(idx.region(th), idx.binding(th), en, th, ref.indices, T)
    return {"available": True, "indices": idx.as_dict(), "region": region, "binding": binding,
            "indices_aligned": {**aligned_indices(ref, m, s, shift["m2s"], shift["s2m"], paper=idx).as_dict(),
                                "shift_s": shift},
            "energy": en.as_dict() if en is not None else None,
            "duration_s": T, "stimulus": "operator.csv" if ref is not scn else ref.operator.source,
            "loss": {d.label: st.loss_ratio for d, st in channel.stats.items()},
            "not_offered": {d.label: st.lost.get(NOT_OFFERED, 0) for d, st in channel.stats.items()},
            "wall_s": wall, "_traces": (m, s)}


def run_as_applied(scn: Scenario, run_dir: Path) -> dict[str, float]:
    """The twin fed the wall-clock run's own application schedule: each packet delivered at the
    intended tick that applied it (<role>_rx.csv ``applied_s``), every other one lost.

    Nothing but that schedule differs from the reference, so this reproduces the wall-clock indices
    (to the traces' 9 digits) exactly when the accounting is complete: every departure from the
    reference is then a host-late packet, and none is unaccounted (tests/test_stall.py)."""
    fates: dict[tuple[int, int], tuple[int, float]] = {}
    due: tuple[dict[int, float], dict[int, float]] = ({}, {})
    P = scn.traffic.period_s
    for d, role, t0 in ((Direction.M2S, "slave", scn.traffic.slave_t0_s), (Direction.S2M, "master", 0.0)):
        rx = read_columns_csv(run_dir / f"{role}_rx.csv")
        for seq, t, t_due in zip(rx["seq"].astype(np.int64).tolist(), rx["applied_s"].tolist(),
                                 rx["due_s"].tolist(), strict=True):
            if t == t:  # NaN: after the last tick, never applied
                # the tick's own float (t0 + k * P, as the cores compute it), not its 9-digit print
                fates[(int(d), seq)] = (_DELIVERED, t0 + round((t - t0) / P) * P)
                due[d][seq] = t_due
    ref = reference_scenario(scn, run_dir)
    cores = build_cores(ref, scn.seed)
    cores.channel = ReplayChannel(fates)
    # The wall-clock cores are handed the intended arrival (their watchdogs count from it), not the
    # tick that applied the packet: so are these.
    on_m, on_s = cores.slave.on_master_state, cores.master.on_slave_state
    cores.slave.on_master_state = lambda msg, now_s: on_m(msg, due[0][msg.seq])  # type: ignore[method-assign]
    cores.master.on_slave_state = lambda msg, now_s: on_s(msg, due[1][msg.seq])  # type: ignore[method-assign]
    run_cores(cores, scn.duration_s)
    assert cores.master.trace is not None and cores.slave.trace is not None
    m = columns(cores.master.trace, MASTER_TRACE_COLUMNS)
    s = columns(cores.slave.trace, SLAVE_TRACE_COLUMNS)
    return indices_from_traces(ref, m, s).as_dict()
