"""The maximum allowable mean packet losses F_M and F_U of a system (paper Sections II-D, IV-C).

Theory of operation (docs/charts.md has the full text):

* **The system** is a scenario's plant, gains, operator and indices; its channel is replaced by a
  loss we control (`LossApplication`): Bernoulli loss in both directions by default, or a
  Gilbert-Elliott burst loss, or the ``phy`` shadowing channel with the distance that gives the
  loss (Eq. 5 inverted). The base scenario's delay and jitter stay; its channel schedules are
  cleared (a loss schedule would override the loss we set).
* **Index curves.** Two ways to get each index as a function of the mean loss:
  (a) *ramp* (Fig. 8's ramp, slowed down): one long trial per seed whose configured loss rises
  linearly in time; the indices over a sliding window (default 10 s, step 0.5 s) are set against
  the window's mean configured loss; (b) *stepped*: constant loss levels, one trial of
  ``trial_s`` (default 10 s) per level and seed.
* **Crossing.** For one trial's curve (x increasing), an index's crossing is the first x at which
  it exceeds its threshold, linearly interpolated between the last point within and the first
  point over (`first_crossing`). F_M (F_U) of the trial is the smallest crossing over the six
  indices against their lower (upper) thresholds: the largest loss up to which *every* index
  stays within, the paper's definition; the index that crosses first *binds*.
* **Over trials.** F is reported as the mean of the per-trial crossings with a Student-t
  confidence interval (default 95 %); the crossing of the mean curve is reported alongside. A trial
  whose index never crosses inside the tested range is *censored*: it enters at the range's end,
  and the result says how many did (the estimate is then a lower bound).
* (c) *paper*: the paper's own procedure, as Fig. 8 describes it (analysis/fig8.py): trials of
  10 s, each a ramp 0 -> 50 %, the indices evaluated during the trial (cumulative from its start),
  F at the first crossing; a trial with no crossing is reported as "no crossing up to 50 %", with
  the mean over the trials that crossed and an exact interval for the share that did.

Everything here is pure except `find_thresholds`, which runs trials on the executor it is given.
The loss application is in analysis/loss_application.py, the ramp method's trials in analysis/ramp.py.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import KW_ONLY, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis.executors import SOURCE_REFERENCE, SOURCE_WALL, Executor, SerialExecutor
from analysis.fig8 import Fig8Spec, analyse_fig8, on_common_time, run_fig8, run_fig8_wall
from analysis.loss_application import LossApplication
from analysis.ramp import RampSpec, on_common_axis, run_ramp, run_ramp_wall
from analysis.sweep import TrialSpec, run_spec
from common.errors import ConfigError, InputFileError
from testbed.indices import INDEX_NAMES, Thresholds
from testbed.repetitions import Repetition, Repetitions, repetitions

BOUNDS = ("lower", "upper")
F_NAME = {"lower": "F_M", "upper": "F_U"}


# --- Statistics ----------------------------------------------------------------------------------

def mean_ci(values: Sequence[float], confidence: float = 0.95) -> dict[str, Any]:
    """Mean, sample sd and the Student-t interval mean +- t_{(1+c)/2, n-1} sd / sqrt(n)."""
    x = np.asarray(values, dtype=float)
    n = int(x.size)
    if n == 0:
        return {"mean": None, "sd": None, "ci": [None, None], "n": 0}
    mean = float(x.mean())
    if n == 1:
        return {"mean": mean, "sd": None, "ci": [None, None], "n": 1}
    from scipy import stats  # here, not at the top: `teleop charts` imports this module for read_result only

    sd = float(x.std(ddof=1))
    half = float(stats.t.ppf(0.5 + confidence / 2.0, n - 1)) * sd / math.sqrt(n)
    return {"mean": mean, "sd": sd, "ci": [mean - half, mean + half], "n": n}


# --- Crossings ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Crossing:
    """Where a curve first exceeds a threshold. ``status``: crossed | at_start | not_reached."""

    x: float | None
    status: str


def first_crossing(x: Sequence[float], y: Sequence[float], threshold: float) -> Crossing:
    """The first x at which y exceeds ``threshold`` (y == threshold is still within).

    Between the last point within (x0, y0) and the first point over (x1, y1) the curve is taken
    as linear: x0 + (threshold - y0) / (y1 - y0) * (x1 - x0). A curve already over at its first
    point gives that point (``at_start``: F is at most x[0]); one that never exceeds gives None
    (``not_reached``: F is beyond x[-1]). ``x`` must be strictly increasing.
    """
    xa = np.asarray(x, dtype=float)
    ya = np.asarray(y, dtype=float)
    if xa.shape != ya.shape or xa.ndim != 1 or xa.size == 0:
        raise InputFileError(f"crossing: x and y must be 1-D of one length, got {xa.shape} and {ya.shape}")
    if np.any(np.diff(xa) <= 0):
        raise InputFileError("crossing: x must be strictly increasing")
    over = np.flatnonzero(~(ya <= threshold))  # NaN counts as over: a trial that blew up
    if over.size == 0:
        return Crossing(None, "not_reached")
    k = int(over[0])
    if k == 0:
        return Crossing(float(xa[0]), "at_start")
    x0, x1, y0, y1 = xa[k - 1], xa[k], ya[k - 1], ya[k]
    if not np.isfinite(y1):
        return Crossing(float(x1), "crossed")
    return Crossing(float(x0 + (threshold - y0) / (y1 - y0) * (x1 - x0)), "crossed")


def identify(x: Sequence[float], curves: Mapping[str, Sequence[float]], thresholds: Thresholds) -> dict[str, Any]:
    """F_M and F_U of one curve set: per-index crossings, the smallest, the index that binds.

    Returns {"lower": {...}, "upper": {...}}, each with ``F`` (None if no index crossed),
    ``status``, ``binding`` (list of the indices whose crossing equals F) and ``per_index``.
    """
    out: dict[str, Any] = {}
    for j, bound in enumerate(BOUNDS):
        per = {n: first_crossing(x, curves[n], thresholds.for_index(n)[j]) for n in INDEX_NAMES}
        crossed = {n: c.x for n, c in per.items() if c.x is not None}
        if crossed:
            f = min(crossed.values())
            binding = [n for n, v in crossed.items() if v == f]
            status = per[binding[0]].status
        else:
            f, binding, status = None, [], "not_reached"
        out[bound] = {"F": f, "status": status, "binding": binding,
                      "per_index": {n: {"x": c.x, "status": c.status} for n, c in per.items()}}
    return out


def summarise_trials(per_trial: list[dict[str, Any]], x_max: float, confidence: float,
                     x_range: tuple[float, float] = (0.0, 1.0)) -> dict[str, Any]:
    """F over trials for each bound: mean and t-interval of the per-trial F, binding counts.

    A censored trial (no index crossed inside the range) enters as ``x_max``. The interval is cut
    to ``x_range``, where x can be (a loss: [0, 1]; a distance: [0, inf)).
    """
    out: dict[str, Any] = {}
    for bound in BOUNDS:
        rows = [t[bound] for t in per_trial]
        vals = [x_max if r["F"] is None else r["F"] for r in rows]
        censored = sum(r["F"] is None for r in rows)
        counts = Counter(r["binding"][0] for r in rows if r["binding"])
        per_index = {}
        for n in INDEX_NAMES:
            xs = [r["per_index"][n]["x"] for r in rows]
            per_index[n] = {**mean_ci([x_max if v is None else v for v in xs], confidence),
                            "censored": sum(v is None for v in xs)}
        stats = mean_ci(vals, confidence)
        if stats["ci"][0] is not None:  # a loss lives in [0, 1]; with few trials t can overshoot it
            stats["ci"] = [max(x_range[0], stats["ci"][0]), min(x_range[1], stats["ci"][1])]
        out[F_NAME[bound]] = {
            **stats,
            "confidence": confidence,
            "censored": censored,
            "lower_bound_only": censored > 0,
            "at_start": sum(r["status"] == "at_start" for r in rows),
            "min": min(vals) if vals else None,
            "max": max(vals) if vals else None,
            "per_trial": [r["F"] for r in rows],
            "binding": counts.most_common(1)[0][0] if counts else None,
            "binding_counts": dict(counts),
            "per_index": per_index,
        }
    return out


# --- Over trials ----------------------------------------------------------------------------------

def _curve_stats(per_trial: Sequence[Sequence[float]]) -> dict[str, Any]:
    a = np.asarray(per_trial, dtype=float)
    return {"mean": a.mean(axis=0).tolist(), "sd": (a.std(axis=0, ddof=1) if len(a) > 1 else 0 * a[0]).tolist(),
            "per_trial": a.tolist()}


def analyse(method: str, x: Sequence[float], per_trial_curves: Sequence[Mapping[str, Sequence[float]]],
            thresholds: Thresholds, confidence: float = 0.95,
            measured_loss: list[list[float]] | None = None,
            x_range: tuple[float, float] = (0.0, 1.0)) -> dict[str, Any]:
    """F_M and F_U from per-trial index curves on a common, increasing axis ``x`` (a loss; or a
    distance, with ``x_range`` (0, inf): `teleop schemes`' dcf sweep)."""
    per = [identify(x, c, thresholds) for c in per_trial_curves]
    xs = [float(v) for v in x]
    curves = {n: _curve_stats([c[n] for c in per_trial_curves]) for n in INDEX_NAMES}
    mean_id = identify(xs, {n: curves[n]["mean"] for n in INDEX_NAMES}, thresholds)
    out: dict[str, Any] = {"method": method, "trials": len(per_trial_curves), "loss": xs, "curves": curves}
    if measured_loss is not None:
        out["measured_loss"] = np.asarray(measured_loss, dtype=float).mean(axis=0).tolist()
    out.update(summarise_trials(per, xs[-1], confidence, x_range))
    for bound in BOUNDS:
        out[F_NAME[bound]]["mean_curve"] = {"F": mean_id[bound]["F"], "binding": mean_id[bound]["binding"],
                                            "status": mean_id[bound]["status"]}
    return out


def stepped_levels(text: str) -> list[float]:
    """``0:0.9:0.05`` (start:stop:step, stop included) or ``0,0.1,0.2``."""
    try:
        if ":" in text:
            a, b, c = (float(v) for v in text.split(":"))
            if c <= 0 or b < a:
                raise ValueError
            n = int(math.floor((b - a) / c + 1e-9)) + 1
            levels = [round(a + i * c, 12) for i in range(n)]
        else:
            levels = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError("--levels", text, "expected start:stop:step or a comma-separated list of losses") from None
    if len(levels) < 2 or any(b <= a for a, b in zip(levels, levels[1:], strict=False)):
        raise ConfigError("--levels", text, "need at least two strictly increasing loss levels")
    return levels


@dataclass(frozen=True)
class Plan:
    """What `find_thresholds` runs. Durations in s, losses as fractions.

    Everything after the scenario is keyword-only: a dozen numbers in a row is easy to misorder.
    """

    scenario: str
    _: KW_ONLY
    overrides: tuple[str, ...] = ()
    methods: tuple[str, ...] = ("ramp", "stepped")
    trials: int = 10
    first_seed: int = 1
    loss: LossApplication = LossApplication()
    levels: tuple[float, ...] = tuple(round(0.05 * i, 2) for i in range(20))  # 0 .. 0.95
    trial_s: float = 10.0
    ramp_max: float = 1.0
    paper_max: float = 0.5  # the paper method's ramp ends here (Fig. 8: "to about 50 %")
    ramp_s: float = 200.0
    window_s: float = 10.0
    step_s: float = 0.5
    confidence: float = 0.95
    clock: str = "virtual"
    # The loaded system (testbed.scenario.Scenario), when known: on a recorded link (model trace)
    # the trials are blocks of the trace, not seeds (testbed/repetitions.py).
    system: Any = None

    def seeds(self) -> list[int]:
        return list(range(self.first_seed, self.first_seed + self.trials))

    def repetitions(self, trial_s: float) -> Repetitions:
        """The trials of a method whose trials are ``trial_s`` long: seeds, or blocks of a trace."""
        if self.system is None:
            return Repetitions(tuple(Repetition(s) for s in self.seeds()))
        return repetitions(self.system, self.first_seed, self.trials, trial_s)


@dataclass(frozen=True)
class MethodRun:
    """One method of a plan as work: ``fn`` over ``specs`` (on any executor), then ``finish`` of
    the results in spec order gives the method's result. `find_thresholds` runs one after the
    other; `teleop schemes` (analysis/compare.py) puts many plans' runs on one executor."""

    method: str
    fn: Callable[[Any], Any]
    specs: list[Any]
    finish: Callable[[list[Any]], dict[str, Any]]


def method_runs(plan: Plan, thresholds: Thresholds) -> list[MethodRun]:
    """The plan's methods as work, in the order ramp, stepped, paper (those it has)."""
    if plan.trials < 1:
        raise ConfigError("--trials", plan.trials, "must be >= 1")
    makers = {"ramp": _ramp_method, "stepped": _stepped_method, "paper": _paper_method}
    return [makers[m](plan, thresholds) for m in ("ramp", "stepped", "paper") if m in plan.methods]


def result_head(plan: Plan, thresholds: Thresholds) -> dict[str, Any]:
    """What a result says besides its methods."""
    return {"scenario": plan.scenario, "overrides": list(plan.overrides), "clock": plan.clock,
            "loss_model": {"name": plan.loss.model, "description": plan.loss.describe()},
            "thresholds": {n: list(thresholds.for_index(n)) for n in INDEX_NAMES},
            "seeds": plan.seeds(), "methods": {}}


def with_headline(out: dict[str, Any]) -> dict[str, Any]:
    """The headline F_M / F_U: the stepped method's, else the ramp's, else the paper's."""
    head = out["methods"].get("stepped") or out["methods"].get("ramp") or out["methods"].get("paper")
    if head is not None:
        out["headline_method"] = head["method"]
        out["F_M"] = head["F_M"]["mean"]
        out["F_U"] = head["F_U"]["mean"]
    return out


def find_thresholds(plan: Plan, thresholds: Thresholds, executor: Executor | None = None,
                    progress: Callable[[str, int, int], None] | None = None) -> dict[str, Any]:
    """Run the plan's trials on ``executor`` and identify F_M and F_U by each method."""
    runs = method_runs(plan, thresholds)
    ex = SerialExecutor() if plan.clock == "wall" or executor is None else executor
    out = result_head(plan, thresholds)
    for run in runs:
        prog = None if progress is None else (lambda i, n, label=run.method: progress(label, i, n))
        out["methods"][run.method] = run.finish(ex.map(run.fn, run.specs, prog))
    return with_headline(out)


def _ramp_method(plan: Plan, thresholds: Thresholds) -> MethodRun:
    """One ramp trial per seed; F from the windows' index curves against their mean loss."""
    if plan.window_s > plan.ramp_s:
        raise ConfigError("--window", plan.window_s, f"longer than the ramp ({plan.ramp_s:g} s)")
    ov = (*plan.overrides, *plan.loss.ramp_overrides(plan.ramp_max, plan.ramp_s))
    reps = plan.repetitions(plan.ramp_s)
    specs = [RampSpec(TrialSpec(plan.scenario, (*ov, *rp.overrides), rp.seed), plan.window_s, plan.step_s)
             for rp in reps.trials]

    def finish(results: list[Any]) -> dict[str, Any]:
        res = on_common_axis(results)
        r = analyse("ramp", res[0]["loss"], [t["indices"] for t in res], thresholds, plan.confidence,
                    [t["measured_loss"] for t in res])
        r["repetitions"] = reps.describe()
        r["t_end_s"] = res[0]["t_end_s"]
        if plan.clock == "wall":
            r["trial_sources"] = _sources(t["source"] for t in res)
        r["settings"] = {"ramp_max": plan.ramp_max, "ramp_s": plan.ramp_s, "window_s": plan.window_s,
                         "step_s": plan.step_s, "slope_per_s": plan.ramp_max / plan.ramp_s,
                         "loss_span_per_window": plan.ramp_max / plan.ramp_s * plan.window_s}
        return r

    return MethodRun("ramp", run_ramp_wall if plan.clock == "wall" else run_ramp, specs, finish)


def stepped_energy(res: list[dict[str, Any]], n_levels: int, n_seeds: int) -> dict[str, Any]:
    """The energy audit (testbed/energy.py) of a level-major list of trial summaries: per level,
    the mean produced energy (J per trial) over the seeds and how many trials were passive."""
    rows = [[res[i * n_seeds + k].get("energy") or {} for k in range(n_seeds)] for i in range(n_levels)]
    return {"produced_J": [float(np.mean([e.get("produced_J", np.nan) for e in lv])) for lv in rows],
            "produced_max_J": [float(np.max([e.get("produced_J", np.nan) for e in lv])) for lv in rows],
            "passive": [sum(bool(e.get("passive")) for e in lv) for lv in rows], "trials": n_seeds}


def _stepped_method(plan: Plan, thresholds: Thresholds) -> MethodRun:
    """One trial per level and seed; F from each seed's index-vs-level curves."""
    levels, reps = list(plan.levels), plan.repetitions(plan.trial_s)
    trials = reps.trials  # trial k of every level is the same seed (and block of a trace): paired curves
    specs = [TrialSpec(plan.scenario, (*plan.overrides, *plan.loss.level_overrides(lv), f"duration_s={plan.trial_s!r}",
                                       *rp.overrides), rp.seed) for lv in levels for rp in trials]
    if plan.clock == "wall":
        from analysis.executors import run_spec_wall

        fn: Callable[[Any], Any] = run_spec_wall
    else:
        fn = run_spec

    def finish(res: list[Any]) -> dict[str, Any]:
        n = len(trials)  # res is level-major: trial k at level i is res[i * n + k]
        curves = [{name: [res[i * n + k]["indices"][name] for i in range(len(levels))] for name in INDEX_NAMES}
                  for k in range(n)]
        measured = [[float(np.mean(list(res[i * n + k]["loss"].values()))) for i in range(len(levels))]
                    for k in range(n)]
        r = analyse("stepped", levels, curves, thresholds, plan.confidence, measured)
        r["repetitions"] = reps.describe()
        if plan.clock == "wall":  # the verdict's source (testbed/summary.py): "wall" or "reference"
            r["trial_sources"] = _sources(SOURCE_WALL if t["verdict"]["source"] == "wall" else SOURCE_REFERENCE
                                          for t in res)
        r["energy"] = stepped_energy(res, len(levels), n)
        r["settings"] = {"levels": levels, "trial_s": plan.trial_s}
        return r

    return MethodRun("stepped", fn, specs, finish)


def _paper_method(plan: Plan, thresholds: Thresholds) -> MethodRun:
    """Fig. 8: one trial_s ramp 0 -> paper_max per seed; F at the first crossing of the running indices."""
    ov = (*plan.overrides, *plan.loss.ramp_overrides(plan.paper_max, plan.trial_s))
    reps = plan.repetitions(plan.trial_s)
    specs = [Fig8Spec(TrialSpec(plan.scenario, (*ov, *rp.overrides), rp.seed), thresholds) for rp in reps.trials]

    def finish(results: list[Any]) -> dict[str, Any]:
        res = on_common_time(results)
        r = analyse_fig8(res, thresholds, plan.paper_max, plan.confidence)
        r["repetitions"] = reps.describe()
        if plan.clock == "wall":
            r["trial_sources"] = _sources(t["source"] for t in res)
        r["settings"] = {"ramp_max": plan.paper_max, "trial_s": plan.trial_s,
                         "slope_per_s": plan.paper_max / plan.trial_s,
                         "indices": "cumulative from the trial's start (testbed.indices.running_indices)"}
        return r

    return MethodRun("paper", run_fig8_wall if plan.clock == "wall" else run_fig8, specs, finish)


def _sources(sources: Iterable[str]) -> dict[str, int]:
    """How many --clock wall trials were judged on their own traces and how many on the reference
    twin's, the host having limited them (`analysis.executors.wall_traces`)."""
    n = Counter(sources)
    return {SOURCE_WALL: n[SOURCE_WALL], SOURCE_REFERENCE: n[SOURCE_REFERENCE]}


def read_result(path: Path, method: str | None = None) -> tuple[float, float, str]:
    """(F_M, F_U, label) from a `teleop thresholds --json` file."""
    import json

    from common.records import read_user_text

    try:
        data = json.loads(read_user_text(Path(path)))
    except ValueError as e:
        raise InputFileError(f"{path}: not JSON ({e})") from None
    if not isinstance(data, dict) or "methods" not in data:
        raise InputFileError(f"{path}: not a `teleop thresholds --json` result (no 'methods')")
    m = method or data.get("headline_method")
    if m not in data["methods"]:
        raise InputFileError(f"{path}: no {m!r} method in it (has: {', '.join(data['methods']) or 'none'})")
    r = data["methods"][m]
    fm, fu = r["F_M"]["mean"], r["F_U"]["mean"]
    for name, v in (("F_M", fm), ("F_U", fu)):
        if v is None and "no_crossing_up_to" in r[name]:
            raise InputFileError(f"{path}: methods.{m}.{name}: no crossing up to "
                                 f"{r[name]['no_crossing_up_to'] * 100:g} % in any trial, so no F to chart "
                                 "(a longer ramp: --ramp-max)")
        if not isinstance(v, (int, float)) or not 0.0 < v < 1.0:
            raise InputFileError(f"{path}: methods.{m}.{name}.mean = {v!r}: expected a loss in (0, 1)")
    return float(fm), float(fu), f"measured ({data.get('scenario')}, {m} method, {r['trials']} trials)"


def binds_text(f: Mapping[str, Any]) -> str:
    """Which index binds in how many trials: "mmo_F (9/10 trials), iae_x (1/10)"; or "none" (with
    the index that came nearest, when the result says)."""
    counts = f.get("binding_counts") or {}
    if not counts:
        c = f.get("closest")
        return "none" + (f" (nearest {c['index']}, {c['ratio'] * 100:.0f} % of its threshold)" if c else "")
    n = f.get("trials", len(f.get("per_trial") or []))
    ranked = sorted(counts.items(), key=lambda kv: -kv[1])
    return ", ".join(f"{name} ({k}/{n}{' trials' if i == 0 else ''})" for i, (name, k) in enumerate(ranked))


def plot_curves(result: dict[str, Any], stem: Path, formats: Sequence[str] | None = None,
                width: str | float = "page") -> list[Path]:
    """Write the index-vs-loss figure (`analysis.threshold_plot.indices_figure`) to ``stem`` +
    .png/.pdf/.svg (analysis/style.py), or the ``formats`` given."""
    from analysis import style
    from analysis.threshold_plot import indices_figure

    return style.save(indices_figure(result, width), stem, formats or style.FORMATS)
