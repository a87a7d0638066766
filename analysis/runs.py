"""A run directory read back for plots and comparisons: `teleop run`'s or `teleop sim --out`'s.

Two layouts, one `RunTrace`:

* ``teleop run``: master.csv (t_s, xm_m, fm_N, ...), slave.csv (t_s, xs_m, fs_N, ...; the slave
  ticks half a period later, so its columns are interpolated onto the master's times, as the
  indices are), fates.npz (every packet's fate and received power), scenario.json, summary.json.
* ``teleop sim --out``: trace.csv (one row per master tick, slave columns already on it),
  summary.json and, from this version on, scenario.json.

Loss over time is counted in fixed, non-overlapping windows (`WINDOW_S`, 100 ms): each window's
loss is lost / offered *of the packets in that window*, so the first and last windows are as
honest as the middle ones (a moving average padded with zeros invents loss at both ends). With a
fate trace the packets are counted by the time they were offered; without one (sim directories)
by the arrivals per tick against one packet sent per tick, which a channel delay shifts by that
delay.

The channel's state: the received power per window (the mean over the window's DATA transmissions,
both directions, from the fate trace) next to Eq. 4's mean power for the scenario's radio and
schedule, and the distance when it is scheduled. Models without a radio have no channel state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import InputFileError
from common.records import read_columns_csv, read_json_object

WINDOW_S = 0.1
RADIO_MODELS = ("phy", "retry", "dcf")
INDEX_LABELS = {"ise_x": "ISE$_x$", "iae_x": "IAE$_x$", "mmo_x": "MMO$_x$",
                "ise_F": "ISE$_F$", "iae_F": "IAE$_F$", "mmo_F": "MMO$_F$"}


@dataclass
class RunTrace:
    path: Path
    kind: str  # "run" (teleop run) or "sim" (teleop sim --out)
    summary: dict[str, Any]
    scenario: dict[str, Any] | None  # the resolved scenario (scenario.json), if the directory has one
    H: float
    t_s: np.ndarray
    xm_m: np.ndarray
    xs_m: np.ndarray
    fm_N: np.ndarray
    fs_N: np.ndarray
    loss_t_s: np.ndarray  # window starts
    loss: dict[str, np.ndarray]  # "m2s", "s2m": fraction lost per window
    loss_source: str
    window_s: float = WINDOW_S
    power_t_s: np.ndarray | None = None  # window starts with at least one transmission
    power_dBm: np.ndarray | None = None  # measured mean received power per window
    eq5_t_s: np.ndarray | None = None
    eq5_dBm: np.ndarray | None = None  # Eq. 4's mean received power (radio + schedule)
    pmin_dBm: float | None = None
    distance_m: np.ndarray | None = None  # on eq5_t_s, when the distance is scheduled
    notes: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return str(self.summary.get("scenario", self.path.name))

    @property
    def label(self) -> str:
        return f"{self.path.name} ({self.kind}, {self.name}, seed {self.summary.get('seed', '?')})"

    @property
    def x_err_m(self) -> np.ndarray:
        return self.xm_m - self.xs_m

    @property
    def f_err_N(self) -> np.ndarray:
        return self.fm_N / self.H - self.fs_N

    def radio(self) -> dict[str, Any] | None:
        ch = (self.scenario or {}).get("channel") or {}
        if ch.get("model") not in RADIO_MODELS:
            return None
        return ch.get("radio")




def _columns(path: Path, need: tuple[str, ...]) -> dict[str, np.ndarray]:
    try:
        cols = read_columns_csv(path)
    except (OSError, ValueError, StopIteration) as e:
        raise InputFileError(f"{path}: cannot read the trace ({e})") from None
    missing = [c for c in need if c not in cols]
    if missing:
        raise InputFileError(f"{path}: no column {', '.join(missing)}")
    if len(cols[need[0]]) < 2:
        raise InputFileError(f"{path}: fewer than two rows")
    return cols


def run_kind(run_dir: Path) -> str:
    """``run`` or ``sim``; a directory that is neither is a one-line InputFileError."""
    if not run_dir.is_dir():
        raise InputFileError(f"{run_dir}: not a directory")
    if not (run_dir / "summary.json").is_file():
        raise InputFileError(f"{run_dir}: no summary.json (not a `teleop run` or `teleop sim --out` directory)")
    if (run_dir / "master.csv").is_file() and (run_dir / "slave.csv").is_file():
        return "run"
    if (run_dir / "trace.csv").is_file():
        return "sim"
    raise InputFileError(f"{run_dir}: neither master.csv + slave.csv (teleop run) nor trace.csv (teleop sim --out)")


def load_run(run_dir: str | Path, window_s: float = WINDOW_S) -> RunTrace:
    run_dir = Path(run_dir)
    kind = run_kind(run_dir)
    summary = read_json_object(run_dir / "summary.json")
    scn = read_json_object(run_dir / "scenario.json") if (run_dir / "scenario.json").is_file() else None
    notes = []
    H = ((scn or {}).get("control") or {}).get("H")
    if H is None:
        H = _scenario_H(summary)
        notes.append("no scenario.json: H taken from the named scenario")
    if kind == "run":
        m = _columns(run_dir / "master.csv", ("t_s", "xm_m", "fm_N"))
        s = _columns(run_dir / "slave.csv", ("t_s", "xs_m", "fs_N"))
        t = m["t_s"]
        xm, fm = m["xm_m"], m["fm_N"]
        xs = np.interp(t, s["t_s"], s["xs_m"])
        fs = np.interp(t, s["t_s"], s["fs_N"])
    else:
        tr = _columns(run_dir / "trace.csv", ("t_s", "xm_m", "xs_m", "fm_N", "fs_N"))
        t, xm, xs, fm, fs = (tr[c] for c in ("t_s", "xm_m", "xs_m", "fm_N", "fs_N"))
        m = tr
    duration = float(summary.get("duration_s") or (t[-1] - t[0]))
    rt = RunTrace(run_dir, kind, summary, scn, float(H), t, xm, xs, fm, fs, np.zeros(0), {}, "", window_s,
                  notes=notes)
    fates_path = run_dir / "fates.npz"
    if fates_path.is_file():
        _loss_from_fates(rt, fates_path, duration)
    else:
        _loss_from_arrivals(rt, m, duration)
    _channel_state(rt, duration)
    return rt


def _scenario_H(summary: dict[str, Any]) -> float:
    from testbed.scenario import load_scenario

    try:
        return load_scenario(str(summary.get("scenario", "defaults"))).control.H
    except Exception:  # noqa: BLE001 - any failure: the default scenario's H
        return load_scenario("defaults").control.H


def window_edges(duration_s: float, window_s: float) -> np.ndarray:
    n = max(1, math.ceil(duration_s / window_s - 1e-9))
    return np.minimum(np.arange(n + 1) * window_s, duration_s)


def window_index(t_s: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Which window each time falls in. By division, with a nanosecond of slack: a tick at 0.3 s
    read from a CSV is 0.3, while 3 * 0.1 is 0.30000000000000004, and the tick must not slip into
    the window before."""
    w = float(edges[1] - edges[0]) if len(edges) > 1 else 1.0
    return np.clip(np.floor((np.asarray(t_s) + 1e-9) / w).astype(np.int64), 0, len(edges) - 2)


def windowed_loss(t_s: np.ndarray, lost: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Fraction lost per window of the packets offered in it (NaN for a window with none)."""
    k = window_index(t_s, edges)
    offered = np.bincount(k, minlength=len(edges) - 1).astype(float)
    n_lost = np.bincount(k, weights=lost.astype(float), minlength=len(edges) - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(offered > 0, n_lost / offered, np.nan)


def _loss_from_fates(rt: RunTrace, path: Path, duration: float) -> None:
    from netem.trace import read_trace

    tr = read_trace(path)
    edges = window_edges(duration, rt.window_s)
    delivered = list(tr.meta.get("outcomes", ["delivered"])).index("delivered")
    for d, name in ((0, "m2s"), (1, "s2m")):
        sel = tr.direction == d
        rt.loss[name] = windowed_loss(tr.t_enqueue_s[sel], tr.outcome[sel] != delivered, edges)
    rt.loss_t_s = edges[:-1]
    rt.loss_source = f"fate trace, packets offered per {rt.window_s * 1e3:g} ms window"
    if len(tr.rx_dBm):
        # each attempt's power at the time its packet was offered (attempts of one packet are < 10 ms apart)
        counts = np.diff(np.append(tr.rx_offset, len(tr.rx_dBm))).astype(int)
        t_att = np.repeat(tr.t_enqueue_s, counts)
        p = tr.rx_dBm.astype(float)
        ok = np.isfinite(p)
        k = window_index(t_att[ok], edges)
        n = np.bincount(k, minlength=len(edges) - 1)
        # mean in dBm of the powers: what a received-signal-strength log shows
        s = np.bincount(k, weights=p[ok], minlength=len(edges) - 1)
        have = n > 0
        rt.power_t_s = edges[:-1][have]
        rt.power_dBm = s[have] / n[have]


def _loss_from_arrivals(rt: RunTrace, cols: dict[str, np.ndarray], duration: float) -> None:
    """Loss per window from the arrivals per tick (sim directories: no fate trace).

    Each side sends one packet per tick; a packet sent at t arrives ``lag`` = half a period (the
    far side's tick phase) plus the channel's delay later. Arrivals are put back at their send
    time, and only packets whose arrival falls inside the trace are counted as offered: so the
    first window does not miss the packet nobody had sent yet, and the last one does not count
    the packets still in flight as lost.
    """
    edges = window_edges(duration, rt.window_s)
    t = cols["t_s"]
    period = float(np.median(np.diff(t))) if len(t) > 1 else 1e-3
    ch = (rt.scenario or {}).get("channel") or {}
    lag = 0.5 * period + float(ch.get("delay_s") or 0.0)
    seen_until = float(t[-1]) - lag  # later sends could not have arrived within the trace
    nwin = len(edges) - 1
    for name in ("m2s", "s2m"):
        col = f"{name}_rx"
        if col not in cols:
            continue
        rx = np.clip(cols[col], 0.0, None)
        sent = t <= seen_until + 1e-12
        k_sent = window_index(t[sent], edges)
        offered = np.bincount(k_sent, minlength=nwin).astype(float)
        t_back = t - lag
        ok = (t_back >= -1e-12) & (t_back <= seen_until + 1e-12)
        k_got = window_index(t_back[ok], edges)
        got = np.bincount(k_got, weights=rx[ok], minlength=nwin)
        with np.errstate(invalid="ignore", divide="ignore"):
            rt.loss[name] = np.where(offered > 0, np.clip(1.0 - got / offered, 0.0, 1.0), np.nan)
    rt.loss_t_s = edges[:-1]
    rt.loss_source = (f"arrivals per tick put back by {lag * 1e3:.3g} ms to their send time, "
                      f"{rt.window_s * 1e3:g} ms windows")


def _channel_state(rt: RunTrace, duration: float) -> None:
    radio = rt.radio()
    if radio is None:
        return
    from netem.propagation import mean_rx_dbm
    from netem.schedule import Schedule

    sched = Schedule.from_config(((rt.scenario or {}).get("channel") or {}).get("schedule") or {}, "channel.schedule")
    t = np.linspace(0.0, duration, 401)

    def follow(name: str, static: float) -> np.ndarray:
        r = sched.get(f"radio.{name}")
        return np.full_like(t, static) if r is None else r.at_many(t)

    d = follow("d_m", float(radio["d_m"]))
    if sched.get("radio.pt_dBm") is not None:
        pt = 10.0 ** (follow("pt_dBm", 0.0) / 10.0)
    else:
        pt = follow("pt_mW", float(radio["pt_mW"]))
    n = follow("n", float(radio["n"]))
    rt.eq5_t_s = t
    rt.eq5_dBm = np.array([mean_rx_dbm(p, radio["gt_dBi"], radio["gr_dBi"], radio["freq_Hz"], radio["L"],
                                       radio["d0_m"], nn, dd) for p, nn, dd in zip(pt, n, d, strict=True)])
    rt.pmin_dBm = float(radio["pmin_dBm"])
    if sched.get("radio.d_m") is not None:
        rt.distance_m = d


# --- numbers side by side (teleop compare) ---------------------------------------------------------

def compare_rows(summaries: list[dict[str, Any]]) -> list[tuple[str, list[Any]]]:
    """(label, one value per run) rows, every value taken from the run's summary.json as it is."""
    from testbed.indices import INDEX_NAMES
    from testbed.summary import host_limited

    def get(s: dict[str, Any], *keys: str) -> Any:
        for k in keys:
            if not isinstance(s, dict) or k not in s:
                return None
            s = s[k]
        return s

    rows: list[tuple[str, list[Any]]] = [
        ("scenario", [s.get("scenario") for s in summaries]),
        ("seed", [s.get("seed") for s in summaries]),
        ("duration (s)", [s.get("duration_s") for s in summaries]),
        ("channel", [s.get("channel") for s in summaries]),
        ("region", [s.get("region") for s in summaries]),
        # a wall-clock run's verdict (testbed/summary.py): its region where valid, else the reference's
        ("verdict", [get(s, "verdict", "region") if "verdict" in s else s.get("region") for s in summaries]),
        ("host-limited", [None if "validity" not in s else ("yes" if host_limited(s) else "no") for s in summaries]),
        ("binds (lower)", [", ".join(get(s, "binding", "lower") or []) or "-" for s in summaries]),
        ("binds (upper)", [", ".join(get(s, "binding", "upper") or []) or "-" for s in summaries]),
    ]
    rows += [(name, [get(s, "indices", name) for s in summaries]) for name in INDEX_NAMES]
    rows += [(f"loss {d} (%)", [None if get(s, "loss", d) is None else 100 * get(s, "loss", d) for s in summaries])
             for d in ("m2s", "s2m")]
    timing = [
        ("latency m2s p50 (us)", ("latency_us", "m2s", "p50")),
        ("latency m2s p99 (us)", ("latency_us", "m2s", "p99")),
        ("latency s2m p50 (us)", ("latency_us", "s2m", "p50")),
        ("latency s2m p99 (us)", ("latency_us", "s2m", "p99")),
        ("master late ticks", ("timing", "master", "late_ticks")),
        ("slave late ticks", ("timing", "slave", "late_ticks")),
        ("netem release error p99 (us)", ("timing", "netem", "release_error_us", "p99")),
        ("cpu (cores)", ("timing", "cpu_total_cores")),
        ("wall time (s)", ("wall_s",)),
        ("x real time", ("realtime_factor",)),
    ]
    for label, keys in timing:
        vals = [get(s, *keys) for s in summaries]
        if any(v is not None for v in vals):
            rows.append((label, vals))
    return rows
