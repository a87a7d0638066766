"""The paper's own procedure for F_M and F_U (Sec. IV-C, Fig. 8): `teleop thresholds --method paper`.

Theory of operation (docs/charts.md, "Method (c), paper"):

* **A trial** is ``trial_s`` (10 s) of the system with its channel's loss rising linearly in time
  from 0 to ``ramp_max`` (50 %), the same in both directions, applied with the chosen loss model
  (`LossApplication.ramp_overrides`; Bernoulli by default: each packet dropped when a uniform
  draw falls below the current ratio, as NS2 was set to do). No delay unless the scenario has one.
* **The indices during the trial** (`testbed.indices.running_indices`): at every master sample,
  each index over [trial start, that sample]. Integrals are scaled by normalise_to_s / trial
  length, one constant (1 for a 10 s trial), so each curve rises monotonically to the trial's own
  index; MMO is the running maximum. "Comparing the performance indices at each time (which
  corresponds to a specific packet loss)" is then exact: the curves are functions of time, and
  time maps one-to-one to the ramp's loss.
* **F of a trial**: the first instant t* at which an index exceeds its lower (upper) threshold,
  linearly interpolated between samples (`thresholds.first_crossing`, on the time axis), mapped
  to the ramp's configured loss at t* (`configured_loss`). The index that crosses first binds. A
  trial in which no index crosses is *censored*: "no crossing up to ramp_max".
* **Over trials** (`summarise_censored`): the mean and Student-t interval of F over the trials
  that crossed, the number censored, and the share of trials that crossed with its exact
  (Clopper-Pearson) interval -- with 0 of 10 crossing, the 95 % interval of that share is
  [0, 30.8 %]: "no crossing" in ten trials does not exclude a crossing in three of ten more.

The loss the packets actually saw around t* (a 200 ms window, Fig. 8's "around 1000 packets in
every 200 ms" at 5 kHz) is reported next to each F (``measured_at_F``).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from analysis.executors import wall_traces
from analysis.loss_application import configured_loss
from analysis.sweep import TrialSpec
from testbed.indices import INDEX_NAMES, Thresholds, running_indices

BOUNDS = ("lower", "upper")
F_NAME = {"lower": "F_M", "upper": "F_U"}
GRID_S = 0.1  # resolution of the reported curves; crossings are found on every sample
MEASURE_S = 0.2  # window of the measured loss around a crossing (Fig. 8's 200 ms)


@dataclass(frozen=True)
class Fig8Spec:
    trial: TrialSpec
    thresholds: Thresholds


def _crossings(t: np.ndarray, loss: np.ndarray, curves: Mapping[str, np.ndarray], thresholds: Thresholds,
               measured: Any) -> dict[str, Any]:
    """Per bound: F (the ramp's loss at the first crossing), its time, status, binding, per index."""
    from analysis.thresholds import identify

    ident = identify(t.tolist(), {n: np.asarray(v).tolist() for n, v in curves.items()}, thresholds)
    out: dict[str, Any] = {}
    for bound in BOUNDS:
        r = ident[bound]
        per = {}
        for n, c in r["per_index"].items():
            per[n] = {"x": None if c["x"] is None else float(np.interp(c["x"], t, loss)), "t_s": c["x"],
                      "status": c["status"]}
        t_f = r["F"]
        out[bound] = {"F": None if t_f is None else float(np.interp(t_f, t, loss)), "t_s": t_f,
                      "status": r["status"], "binding": r["binding"], "per_index": per,
                      "measured_at_F": None if t_f is None else measured(t_f)}
    return out


def fig8_curves(scn: Any, master: dict[str, np.ndarray], slave: dict[str, np.ndarray],
                thresholds: Thresholds) -> dict[str, Any]:
    """One trial's running indices (on a GRID_S grid), its crossings (on every sample), its loss."""
    t = master["t_s"]
    xs = np.interp(t, slave["t_s"], slave["xs_m"])
    fs = np.interp(t, slave["t_s"], slave["fs_N"])
    tw, run = running_indices(t, master["xm_m"], xs, master["fm_N"], fs, scn.control.H, scn.indices)
    loss = configured_loss(scn.channel, tw)
    lost = 1.0 - (np.clip(master["s2m_rx"], 0, 1) + np.clip(np.interp(t, slave["t_s"], slave["m2s_rx"]), 0, 1)) / 2

    def measured(tc: float) -> float:
        m = np.abs(t - tc) <= MEASURE_S / 2
        return float(lost[m].mean()) if m.any() else float("nan")

    cross = _crossings(tw, loss, run, thresholds, measured)
    n = int(math.floor((tw[-1] - tw[0]) / GRID_S + 1e-9))
    grid = np.minimum(tw[0] + GRID_S * np.arange(n + 2), tw[-1])[: n + 2]
    grid = np.unique(grid)  # the last step is clipped to the trial's end (and merged if it lands there)
    return {"t_s": grid.tolist(), "loss": np.interp(grid, tw, loss).tolist(),
            "measured_loss": [measured(float(g)) for g in grid],
            "indices": {k: np.interp(grid, tw, run[k]).tolist() for k in INDEX_NAMES},
            "crossings": cross}


def run_fig8(spec: Fig8Spec) -> dict[str, Any]:
    """One Fig. 8 trial in virtual time (picklable, for any executor)."""
    from testbed.scenario import load_scenario
    from testbed.twin import run_trial

    scn = load_scenario(spec.trial.scenario, spec.trial.overrides)
    res = run_trial(scn, seed=spec.trial.seed)
    return {"seed": spec.trial.seed, **fig8_curves(scn, res.master, res.slave, spec.thresholds)}


def run_fig8_wall(spec: Fig8Spec) -> dict[str, Any]:
    """One Fig. 8 trial through the real-time testbed; the curves from the traces it wrote where the
    run is valid, else from the reference twin's for the same packet fates (``source`` says which:
    `analysis.executors.wall_traces`)."""
    from testbed.scenario import load_scenario

    scn = load_scenario(spec.trial.scenario, spec.trial.overrides, spec.trial.seed)
    m, s, source = wall_traces(spec.trial, scn, "teleop-fig8-")
    return {"seed": spec.trial.seed, "source": source, **fig8_curves(scn, m, s, spec.thresholds)}


def on_common_time(trials: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Put every trial's curves on the first trial's time grid.

    In virtual time every trial has the same grid, so this changes nothing; wall-clock traces have
    their own stamps. (Time, not loss, is the common axis: a control run without loss has a flat
    loss axis.) The crossings were found on each trial's own samples and are kept as they are.
    """
    t0 = np.asarray(trials[0]["t_s"], dtype=float)
    out = [trials[0]]
    for tr in trials[1:]:
        t = np.asarray(tr["t_s"], dtype=float)
        if t.shape == t0.shape and np.allclose(t, t0, rtol=0, atol=1e-12):
            out.append(tr)
            continue
        out.append({**tr, "t_s": t0.tolist(), "loss": trials[0]["loss"],
                    "measured_loss": np.interp(t0, t, tr["measured_loss"]).tolist(),
                    "indices": {n: np.interp(t0, t, tr["indices"][n]).tolist() for n in INDEX_NAMES}})
    return out


def share_ci(k: int, n: int, confidence: float) -> list[float]:
    """Exact (Clopper-Pearson) interval of a binomial share k / n."""
    from scipy import stats

    ci = stats.binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    return [float(ci.low), float(ci.high)]


def summarise_censored(rows: Sequence[Mapping[str, Any]], ramp_max: float, confidence: float) -> dict[str, Any]:
    """F over trials for one bound: crossing trials' mean and t-interval, censored count, share CI."""
    from analysis.thresholds import mean_ci

    vals = [r["F"] for r in rows if r["F"] is not None]
    n, k = len(rows), len(vals)
    stats = mean_ci(vals, confidence)
    if stats["ci"][0] is not None:  # a loss lives in [0, 1]; with few trials t can overshoot it
        stats["ci"] = [max(0.0, stats["ci"][0]), min(1.0, stats["ci"][1])]
    counts = Counter(r["binding"][0] for r in rows if r["binding"])
    per_index = {}
    for name in INDEX_NAMES:
        xs = [r["per_index"][name]["x"] for r in rows]
        got = [x for x in xs if x is not None]
        per_index[name] = {**mean_ci(got, confidence), "censored": n - len(got)}
    return {
        **stats,  # mean, sd, ci, n: over the k trials that crossed
        "trials": n,
        "confidence": confidence,
        "censored": n - k,
        "no_crossing_up_to": ramp_max,
        "crossed": {"k": k, "n": n, "share": k / n if n else None,
                    "ci": share_ci(k, n, confidence) if n else [None, None], "method": "Clopper-Pearson"},
        "at_start": sum(r["status"] == "at_start" for r in rows),
        "min": min(vals) if vals else None,
        "max": max(vals) if vals else None,
        "per_trial": [r["F"] for r in rows],
        "per_trial_t_s": [r["t_s"] for r in rows],
        "measured_at_F": [r["measured_at_F"] for r in rows],
        "binding": counts.most_common(1)[0][0] if counts else None,
        "binding_counts": dict(counts),
        "per_index": per_index,
    }


def analyse_fig8(trials: Sequence[Mapping[str, Any]], thresholds: Thresholds, ramp_max: float,
                 confidence: float) -> dict[str, Any]:
    """F_M and F_U by the paper's procedure from the trials' `fig8_curves` (on one common grid)."""
    from analysis.thresholds import identify

    x = [float(v) for v in trials[0]["loss"]]
    curves = {}
    for name in INDEX_NAMES:
        a = np.asarray([t["indices"][name] for t in trials], dtype=float)
        curves[name] = {"mean": a.mean(axis=0).tolist(),
                        "sd": (a.std(axis=0, ddof=1) if len(a) > 1 else 0 * a[0]).tolist(), "per_trial": a.tolist()}
    out: dict[str, Any] = {"method": "paper", "trials": len(trials), "loss": x, "t_s": trials[0]["t_s"],
                           "curves": curves,
                           "measured_loss": np.nanmean([t["measured_loss"] for t in trials], axis=0).tolist(),
                           "x_label": "loss of the ramp at that time (%)"}
    # The mean curve's crossing, on the grid's time axis (x itself may repeat where the ramp is flat).
    t = np.asarray(trials[0]["t_s"], dtype=float)
    mean_id = identify(t.tolist(), {n: curves[n]["mean"] for n in INDEX_NAMES}, thresholds)
    for bound in BOUNDS:
        f = summarise_censored([tr["crossings"][bound] for tr in trials], ramp_max, confidence)
        tf = mean_id[bound]["F"]
        f["mean_curve"] = {"F": None if tf is None else float(np.interp(tf, t, x)),
                           "binding": mean_id[bound]["binding"], "status": mean_id[bound]["status"]}
        # How near each index came: its mean value at the trial's end over its threshold. The
        # largest names the index that would bind with a longer ramp, when none crossed.
        j = BOUNDS.index(bound)
        ratios = {n: curves[n]["mean"][-1] / thresholds.for_index(n)[j] if thresholds.for_index(n)[j] > 0
                  else math.inf for n in INDEX_NAMES}
        top = max(ratios, key=lambda n: ratios[n])
        f["end_over_threshold"] = ratios
        f["closest"] = {"index": top, "ratio": ratios[top]}
        out[F_NAME[bound]] = f
    return out


def describe(f: Mapping[str, Any]) -> str:
    """One line for a bound: "23.4 % [20.1, 26.7] (10/10 crossed)" or "no crossing up to 50 % ..."."""
    c = f["crossed"]
    conf = int(round(f["confidence"] * 100))
    share = (f"share crossing {c['k']}/{c['n']}, {conf} % CI [{c['ci'][0] * 100:.1f}, {c['ci'][1] * 100:.1f}] % "
             "(Clopper-Pearson)")
    top = f"{f['no_crossing_up_to'] * 100:g} %"
    if c["k"] == 0:
        return f"no crossing up to {top} in {c['n']}/{c['n']} trials ({share})"
    s = f"{f['mean'] * 100:.1f} %"
    if f["ci"][0] is not None:
        s += f" [{f['ci'][0] * 100:.1f}, {f['ci'][1] * 100:.1f}]"
    if f["censored"]:
        return f"{s} over the {c['k']} crossing trials; {f['censored']}/{c['n']}: no crossing up to {top} ({share})"
    return f"{s} ({c['k']}/{c['n']} crossed)"


def short(f: Mapping[str, Any]) -> str:
    """A table cell: "23.4 %", "> 50 %" (all censored) or "31.0 % (3/10 > 50 %)"."""
    top = f"{f['no_crossing_up_to'] * 100:g} %"
    if f["mean"] is None:
        return f"> {top}"
    s = f"{f['mean'] * 100:.1f} %"
    return s if not f["censored"] else f"{s} ({f['censored']}/{f['trials']} > {top})"
