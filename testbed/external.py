"""An external role (``realtime.external``): an outside process in place of the master or the slave.

`teleop run --external slave` starts the netem and the master only; the slave is a process the
user runs (a rig's controller PC, a ROS node, tools/external_slave.py) that speaks docs/wire.md.
Nothing is asked of it but datagrams, so its data are taken from the one witness the testbed has:
the netem records every datagram it offers to the channel from the external side, payload and
intended tick included (netem_in_<direction>.csv). From those this module writes the external
role's records in the shape the testbed's own role leaves them (``<role>.csv``, ``<role>_timing.csv``,
``<role>_rx.csv``, ``<role>.json``, marked ``"external": true``), so that testbed/summary.py computes
indices, losses and timing exactly as for its own processes, and the reference (testbed/reference.py)
replays the external role from the same records through the recorded fates.

The external role runs the run's scheme (RUN's ``scheme``, docs/wire.md). What the indices need of
it and its scheme's fields do not carry (an external slave's F_s under pp or wave, an external
master's F_m) it writes as report fields after them (common/schemes/setup.py ``report``), which the
netem records with the rest and no receiver reads.

What the netem cannot see is not invented: an external slave's velocity, valve input and pressures
are NaN in slave.csv, what it received is what the netem released to it, its latency and host-late
records are empty. An external pf master does not send its force F_m; its master.csv carries the
force pf's master law (Eq. 16, master/core.py) renders from the slave packets the netem
delivered to it, at their intended arrivals: what the testbed's master would have rendered. An
external master of another scheme reports its F_m, and what it received is known only to it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from common.control import ControlParams
from common.histogram import Samples
from common.messages import MasterState, SlaveState
from common.peer import PeerState
from common.records import CsvRecorder, read_columns_csv
from common.rt.periodic import RX_COLUMNS, TIMING_COLUMNS
from common.schemes import pf
from common.schemes.setup import field_names, report
from common.traffic import tick_times
from common.wire import SEQ_NEW
from master.core import eq16_force_N
from testbed.scenario import Scenario

SENDS = {"master": "m2s", "slave": "s2m"}  # the direction an external role sends in
_NAN = float("nan")
PF_S2M = tuple(n for n, _k in pf.S2M)  # what the testbed's own pf slave sends (its records' replay)


def sent_values(control: ControlParams, role: str) -> tuple[str, ...]:
    """What an external ``role`` puts in its datagrams, by name: its scheme's fields, then its report."""
    return field_names(control, SENDS[role]) + tuple(n for n, _k in report(control, role))  # type: ignore[arg-type]


def external_role(scn: Scenario) -> str | None:
    r = scn.realtime.external
    return None if r == "none" else r


def input_files(run_dir: Path, label: str) -> list[Path]:
    """netem_in_<label>.csv and those of a restarted netem's segments (netem_in_<label>.<k>.csv)."""
    first = run_dir / f"netem_in_{label}.csv"
    segs = sorted(run_dir.glob(f"netem_in_{label}.[0-9]*.csv"), key=lambda p: int(p.name.split(".")[1]))
    return ([first] if first.exists() else []) + segs


def read_inputs(run_dir: Path, label: str, values: tuple[str, ...]) -> dict[str, np.ndarray]:
    """What the netem received from the external side, one row per seq (the first copy), in seq
    order: the head and ``values`` (``sent_values``)."""
    cols = ("seq", "tick_s", "sent_s", "received_s", *values)
    parts = [read_columns_csv(p) for p in input_files(run_dir, label)]
    parts = [p for p in parts if len(p.get("seq", []))]
    if not parts:
        return {c: np.zeros(0) for c in cols}
    data = {c: np.concatenate([p[c] for p in parts]) for c in cols}
    _, first = np.unique(data["seq"], return_index=True)  # sorted by seq; a resent seq counts once
    return {c: v[first] for c, v in data.items()}


class ReplaySlave:
    """The slave's side of the twin, replayed from what an external slave sent: seq -> its scheme's
    fields (``fields``, in order: what the twin's master takes), and x_s, F_s for its trace (a field
    or a report field).

    Ticks on the slave's schedule like slave/core.py; a tick whose datagram the netem never saw
    sends the last values again (the replay channel loses it anyway) and leaves no trace row, as
    the wall-clock record has none."""

    def __init__(self, rec: dict[str, np.ndarray], period_s: float, t0_s: float, record: bool = True,
                 fields: tuple[str, ...] = PF_S2M) -> None:
        self.period_s, self.t0_s = period_s, t0_s
        self._vals = _by_seq(rec, fields)
        self._judged = _by_seq(rec, ("xs_m", "fs_N"))
        self._k = 0
        self._next_s = t0_s
        self._rx_seq = -1
        self._last = next(iter(self._vals.values()), (0.0,) * len(fields))
        self.watchdog_trips = 0
        self.trace: list[tuple] | None = [] if record else None

    def on_master_state(self, msg: MasterState, now_s: float) -> bool:
        if msg.seq <= self._rx_seq:
            return False
        self._rx_seq = msg.seq
        return True

    def next_deadline_s(self) -> float:
        return self._next_s

    def upcoming_ticks(self, t_end_s: float) -> tuple[np.ndarray, int]:
        return tick_times(self.t0_s, self.period_s, t_end_s, self._k), self._k

    def tick(self, now_s: float) -> SlaveState:
        k = self._k
        got = self._vals.get(k)
        if got is not None:
            self._last = got
            if self.trace is not None:
                xs, fs = self._judged[k]
                # what an outside slave does not send (its velocity, its valve, its port) is unknown
                self.trace.append((now_s, xs, _NAN, fs, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN))
        self._k = k + 1
        self._next_s = self.t0_s + self._k * self.period_s
        return SlaveState(k, now_s, *self._last)


def _by_seq(rec: dict[str, np.ndarray], names: tuple[str, ...]) -> dict[int, tuple[float, ...]]:
    """seq -> the values of ``names`` in that datagram (NaN for one its role does not send)."""
    cols = [rec[n] if n in rec else np.full(len(rec["seq"]), _NAN) for n in names]
    return dict(zip(rec["seq"].astype(int).tolist(), zip(*(c.tolist() for c in cols), strict=True),
                    strict=True)) if len(rec["seq"]) else {}


class ReplayMaster:
    """The master's side of the twin, replayed from what an external master sent: seq -> its
    scheme's fields (``fields``), x_m and v_m for its trace, and its force: under pf the force the
    project's master law renders from the slave data delivered to it (Eq. 16, zero-order hold,
    stale packets refused and the watchdog, exactly as master/core.py does), under another scheme
    the F_m it reported (common/schemes/setup.py ``report``)."""

    def __init__(self, rec: dict[str, np.ndarray], control: ControlParams, period_s: float,
                 record: bool = True) -> None:
        self.c, self.period_s, self.t0_s = control, period_s, 0.0
        names = field_names(control, "m2s")
        self._vals = _by_seq(rec, names)
        self._judged = _by_seq(rec, ("xm_m", "vm_m_per_s", "fm_N"))  # NaN: not sent (v_m under wave; pf's F_m)
        rx = field_names(control, "s2m")
        self._rx_x, self._rx_f = rx.index("xs_m"), rx.index("fs_N") if "fs_N" in rx else None
        self._k = 0
        self._next_s = 0.0
        self._last = next(iter(self._vals.values()), (0.0,) * len(names))
        self._last_judged = next(iter(self._judged.values()), (0.0, _NAN, 0.0))
        self.peer = PeerState(period_s, 0.0, control.master_watchdog_s)
        self.xs_rx_m: float | None = None
        self.fs_rx_N = 0.0 if self._rx_f is not None else _NAN
        self.fm_N = 0.0
        self.trace: list[tuple] | None = [] if record else None

    def on_slave_state(self, msg: SlaveState, now_s: float) -> bool:
        if self.peer.check(msg.seq, now_s) != SEQ_NEW:
            return False
        self.xs_rx_m = msg.pay[self._rx_x]
        if self._rx_f is not None:
            self.fs_rx_N = msg.pay[self._rx_f]
        return True

    def next_deadline_s(self) -> float:
        return self._next_s

    @property
    def watchdog_trips(self) -> int:
        return self.peer.watchdog_trips

    def upcoming_ticks(self, t_end_s: float) -> tuple[np.ndarray, int]:
        return tick_times(self.t0_s, self.period_s, t_end_s, self._k), self._k

    def tick(self, now_s: float) -> MasterState:
        k = self._k
        got = self._vals.get(k)
        if got is not None:
            self._last, self._last_judged = got, self._judged[k]
        xm, vm, f_reported = self._last_judged
        c = self.c
        starved, new = self.peer.at_tick(now_s)
        xs = self.xs_rx_m
        if c.scheme == "pf":
            f = 0.0 if xs is None or starved else eq16_force_N(c, self.fs_rx_N, xm, xs)
            port = (f / c.H, vm)  # pf's master port (the audit)
        else:
            f, port = f_reported, (_NAN, _NAN)  # its own law's port is known only to it
        self.fm_N = f
        if got is not None and self.trace is not None:
            self.trace.append((now_s, xm, vm, f, _NAN if xs is None else xs, self.fs_rx_N, new,
                               1.0 if starved else 0.0, *port, _NAN))
        self._k = k + 1
        self._next_s = self._k * self.period_s
        return MasterState(k, now_s, *self._last)


def replay_external(cores: Any, scn: Scenario, run_dir: Path) -> None:
    """Put the external role's replay in place of its core in a twin's ``cores`` (the reference)."""
    role = external_role(scn)
    if role is None:
        return
    rec = read_inputs(run_dir, SENDS[role], sent_values(scn.control, role))
    tr = scn.traffic
    if role == "slave":
        cores.slave = ReplaySlave(rec, tr.period_s, tr.slave_t0_s, fields=field_names(scn.control, "s2m"))
    else:
        cores.master = ReplayMaster(rec, scn.control, tr.period_s)


def _netem_delivered(run_dir: Path, label: str) -> int:
    """Frames the netem released in direction ``label``, over every segment of the run."""
    n = 0
    for p in [run_dir / "netem.json", *sorted(run_dir.glob("netem.[0-9]*.json"))]:
        if p.exists():
            n += json.loads(p.read_text()).get("directions", {}).get(label, {}).get("delivered", 0)
    return n


def _write(path: Path, columns: tuple[str, ...], rows) -> None:
    # every digit (%.17g reads back as the same float64): an external role's records are what it
    # sent, exactly, as the netem recorded them (docs/wire.md section 9), not rounded to 9 digits
    rec = CsvRecorder(path, columns, fmt="%.17g")
    for r in rows:
        rec.append(tuple(r))
    rec.close()


def write_external_records(run_dir: Path, scn: Scenario) -> dict[str, Any] | None:
    """The external role's records from the netem's (module docstring); returns what was written."""
    role = external_role(scn)
    if role is None:
        return None
    # here, not at the top: the orchestrator imports this module, and the slave's core pulls in numba
    from master.core import MASTER_TRACE_COLUMNS
    from slave.core import SLAVE_TRACE_COLUMNS

    label = SENDS[role]
    rec = read_inputs(run_dir, label, sent_values(scn.control, role))
    n = len(rec["seq"])
    P = scn.traffic.period_s
    nan = np.full(n, _NAN)
    watchdog_trips = None
    if role == "slave":
        rows = zip(rec["tick_s"], rec["xs_m"], nan, rec["fs_N"], *([nan] * (len(SLAVE_TRACE_COLUMNS) - 4)), strict=True)
        _write(run_dir / "slave.csv", SLAVE_TRACE_COLUMNS, rows)
    elif scn.control.scheme != "pf":
        # its force is its report; what it received, and its law's port, are known only to it
        vm = rec.get("vm_m_per_s", nan)
        rows = zip(rec["tick_s"], rec["xm_m"], vm, rec["fm_N"], *([nan] * (len(MASTER_TRACE_COLUMNS) - 4)), strict=True)
        _write(run_dir / "master.csv", MASTER_TRACE_COLUMNS, rows)
    else:
        from testbed.reference import ReplayChannel, fate_files
        from testbed.twin import Cores, run_cores

        # F_m is not on the wire: the master law on the slave's packets, through the recorded fates
        master = ReplayMaster(rec, scn.control, P)
        slave = ReplaySlave(_real_slave(run_dir), P, scn.traffic.slave_t0_s, record=False)
        cores = Cores(master, slave, ReplayChannel.from_files(fate_files(run_dir)), scn.traffic)  # type: ignore[arg-type]
        run_cores(cores, scn.duration_s)
        assert master.trace is not None
        _write(run_dir / "master.csv", MASTER_TRACE_COLUMNS, master.trace)
        watchdog_trips = master.watchdog_trips
    _write(run_dir / f"{role}_timing.csv", TIMING_COLUMNS, zip(rec["seq"], rec["tick_s"], rec["sent_s"], strict=True))
    _write(run_dir / f"{role}_rx.csv", RX_COLUMNS, [])  # what it received is known only to it
    lateness = rec["sent_s"] - rec["tick_s"]
    err = Samples()
    err.extend(lateness)
    err.fold()
    # sent: the ticks it covered, seq 0 to its newest, one datagram each (docs/wire.md section 5):
    # a seq it skipped, or one the netem refused, is then lost outside the channel, and said so
    covered = int(rec["seq"].max()) + 1 if n else 0
    stats = {"role": role, "external": True, "source": f"netem_in_{label}.csv",
             "counters": {"sent": covered, "taken_by_netem": n,
                          "received": _netem_delivered(run_dir, "s2m" if label == "m2s" else "m2s")},
             "late_ticks": int((lateness >= P).sum()), "send_error_us": err.summary_us(),
             "watchdog_trips": watchdog_trips, "socket_drops": 0, "cpu_fraction": None, "scheduling": "external",
             "waits": None, "intended_rate_hz": scn.traffic.rate_hz,
             "ran_s": float(rec["tick_s"].max()) + P if n else 0.0}
    (run_dir / f"{role}.json").write_text(json.dumps(stats, indent=2, default=float) + "\n")
    return {"role": role, "datagrams": n, "first_seq": int(rec["seq"][0]) if n else None,
            "missing_seqs": int(rec["seq"].max() + 1 - n) if n else None}


def _real_slave(run_dir: Path) -> dict[str, np.ndarray]:
    """The testbed's own slave's trace as a ReplaySlave record (row k is its tick k)."""
    s = read_columns_csv(run_dir / "slave.csv")
    return {"seq": np.arange(len(s["t_s"])), "xs_m": s["xs_m"], "fs_N": s["fs_N"]}
