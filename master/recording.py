"""Operator trajectories: recorded by every run, replayed as a stimulus or as an operator.

Recording. Every run writes ``operator.csv`` (``teleop run`` into its run directory, ``teleop sim
--out DIR`` into DIR), one row per master tick, units in the column names:

    t_s, xm_m, vm_m_per_s    the master position and velocity (slave frame) that were sent
    xint_m, vint_m_per_s     the operator's intention (= x_m, v_m with a rigid hand)
    fm_N                     the master force rendered at that tick (Eq. 16)
    driver                   what drove it: script | stimulus | operator-replay | device | hold | wait
                             (hold: the device's watchdog tripped, x_m held; wait: no device state yet)

Replay (``operator.source: replay``, or ``--replay FILE`` on ``teleop run`` / ``teleop sim``): the
recording's ``column`` (default xm_m) is read against ``t_s`` and linearly interpolated at
``t_first + start_s + rate * t`` -- on the master's own tick instants, which are absolute deadlines
t0 + k/rate_hz, so a late tick still gets the value of its own instant and nothing drifts.
- ``mode: stimulus`` (master.hand = rigid): x_m *is* the recording, whatever the slave does;
- ``mode: operator`` (master.hand = impedance): the recording is the intention of the Eq. 2 hand,
  so the force fed back (and so the channel) changes the motion.
At the recording's own instants the replay gives the recorded values exactly; between them the
error of linear interpolation is at most h^2/8 * max|x''| for a recording step h (docs/replay.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from common.errors import ConfigError, InputFileError
from common.records import CsvRecorder, csv_rows
from master.operator import OperatorParams, OperatorSource, ReplayedTrajectory, ReplayParams, read_trajectory_csv

OPERATOR_COLUMNS = ("t_s", "xm_m", "vm_m_per_s", "xint_m", "vint_m_per_s", "fm_N", "driver")
DRIVERS = ("script", "stimulus", "operator-replay", "device", "hold", "wait")  # the driver column's words
OPERATOR_FILE = "operator.csv"
_ROW_FMT = "%.9g," * (len(OPERATOR_COLUMNS) - 1) + "%s\n"
MODES = ("stimulus", "operator")
HAND_OF_MODE = {"stimulus": "rigid", "operator": "impedance"}
VELOCITY_OF = {"xm_m": "vm_m_per_s", "xint_m": "vint_m_per_s"}  # the recorded velocity of a position column


# --- replay --------------------------------------------------------------------------------------
def resolve_replay_file(file: str | Path) -> Path:
    """A run directory means its operator.csv; a relative path is looked up in the current
    directory, then in scenarios/ (so a shipped scenario can name ``data/...``)."""
    from common.paths import SCENARIO_DIR

    p = Path(file)
    for cand in (p, SCENARIO_DIR / p) if not p.is_absolute() else (p,):
        if cand.is_dir():
            cand = cand / OPERATOR_FILE
        if cand.is_file():
            return cand
    if p.is_dir():
        raise InputFileError(f"{p}: a run directory without {OPERATOR_FILE}")
    raise InputFileError(f"{p}: no such trajectory file")


class Playback:
    """A recording on a run's clock: ``x(t) = rec(t_first + start_s + rate * t)``, v scaled by rate.

    The velocity is the recorded one (``v_m``, linearly interpolated) when the file has it -- the
    Eq. 2 hand's damping acts on it, and a finite difference lags by half a sample -- else the slope
    of the segment.
    """

    def __init__(self, rec: ReplayedTrajectory, rate: float = 1.0, start_s: float = 0.0,
                 vm_m_per_s: np.ndarray | None = None) -> None:
        self.rec = rec
        self.rate = rate
        self.t_first = float(rec.t[0]) + start_s
        self._v = None if vm_m_per_s is None else np.asarray(vm_m_per_s, dtype=float).tolist()

    def intention(self, t_s: float) -> tuple[float, float]:
        tr = self.t_first + self.rate * t_s
        x, v = self.rec.intention(tr)
        if self._v is not None:
            tr = self.rec.wrap(tr)
            if self.rec.t[0] <= tr <= self.rec.t[-1]:  # outside: held at an end, still
                i, a = self.rec.segment(tr)
                v = self._v[i] + a * (self._v[i + 1] - self._v[i])
        return x, v * self.rate


def make_replay(p: ReplayParams) -> OperatorSource:
    if not p.file:
        raise ConfigError("operator.replay.file", p.file, "source 'replay' needs a trajectory file")
    path = resolve_replay_file(p.file)
    t, x = read_trajectory_csv(path, x_col=p.column)
    if p.start_s >= t[-1] - t[0]:
        raise ConfigError("operator.replay.start_s", p.start_s, f"{path} lasts only {t[-1] - t[0]:g} s")
    v_col = VELOCITY_OF.get(p.column)
    v = read_trajectory_csv(path, x_col=v_col)[1] if v_col and v_col in _header(path) else None
    return Playback(ReplayedTrajectory(t, x, p.loop), p.rate, p.start_s, v)


def _header(path: Path) -> list[str]:
    with csv_rows(path) as (header, _rows):
        return header


def replay_overrides(file: str | Path, mode: str = "stimulus", rate: float = 1.0, loop: bool = False,
                     start_s: float = 0.0, column: str | None = None) -> list[str]:
    """The scenario settings behind ``--replay FILE`` (the mode decides the hand)."""
    if mode not in MODES:
        raise ConfigError("--replay-mode", mode, f"expected one of {', '.join(MODES)}")
    path = str(resolve_replay_file(file).resolve()).replace("'", "''")
    out = ["operator.source=replay", f"operator.replay.file='{path}'", f"operator.replay.mode={mode}",
           f"operator.replay.rate={rate!r}", f"operator.replay.loop={'true' if loop else 'false'}",
           f"operator.replay.start_s={start_s!r}", f"master.hand={HAND_OF_MODE[mode]}"]
    if column is not None:
        out.append(f"operator.replay.column={column}")
    return out


def check_operator_drive(op: OperatorParams, hand: str, rt: Any = None) -> None:
    """The rules that span blocks (operator, master.hand, realtime ports), one line each; call
    before a run (``rt``: the realtime block, when the run is on the testbed)."""
    if op.source == "replay":
        want = HAND_OF_MODE[op.replay.mode]
        if hand != want:
            raise ConfigError("master.hand", hand, f"operator.replay.mode={op.replay.mode} needs master.hand={want}")
        make_replay(op.replay)  # the file is read here, so a bad one fails before any process starts
    if op.source == "device":
        if hand != "rigid":
            raise ConfigError("master.hand", hand, "operator.source=device: the real hand holds the device, use rigid")
        if rt is None:
            return
        if getattr(rt, "external", "none") == "master":
            raise ConfigError("realtime.external", "master", "operator.source=device drives the testbed's own master; "
                              "an external master brings its own device")
        others = {"master_port": rt.master_port, "netem_master_port": rt.netem_master_port,
                  "netem_slave_port": rt.netem_slave_port, "slave_port": rt.slave_port}
        for name, port in others.items():
            if rt.bridge_port and port == rt.bridge_port:
                raise ConfigError("realtime.bridge_port", rt.bridge_port, f"same port as realtime.{name}")


def driver_label(op: OperatorParams) -> str:
    if op.source == "replay":
        return "stimulus" if op.replay.mode == "stimulus" else "operator-replay"
    return op.source


# --- recording -----------------------------------------------------------------------------------
class TappedSource:
    """Passes an operator source through, keeping what drove x_m at each tick (``codes``, indices
    of DRIVERS) where ``log``: a device's driver changes from tick to tick (device, hold, wait)."""

    def __init__(self, inner: OperatorSource, label: str, log: bool = False) -> None:
        self.inner = inner
        self.label = label
        self.codes: list[int] | None = [] if log else None

    def intention(self, t_s: float) -> tuple[float, float]:
        got = self.inner.intention(t_s)
        if self.codes is not None:
            self.codes.append(DRIVERS.index(self.driver))
        return got

    @property
    def driver(self) -> str:
        return getattr(self.inner, "driver", self.label)


class OperatorRecorder(CsvRecorder):
    """``operator.csv`` written as the run goes; its last column (what drove x_m) is text."""

    def __init__(self, path: Path) -> None:
        super().__init__(path, OPERATOR_COLUMNS, row_fmt=_ROW_FMT)


def write_operator_csv(path: Path, cols: dict[str, Any]) -> None:
    rec = OperatorRecorder(path)
    n = len(cols["t_s"])
    drv = cols["driver"]
    names = OPERATOR_COLUMNS[:-1]
    arrays = [np.asarray(cols[c], dtype=float).tolist() for c in names]
    drivers = [drv] * n if isinstance(drv, str) else list(drv)
    for i in range(n):
        rec.append((*(a[i] for a in arrays), drivers[i]))
    rec.close()
