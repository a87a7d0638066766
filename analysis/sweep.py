"""Sweeps: one scenario, a grid of settings, N seeded trials per grid point, trials in parallel.

A trial is (scenario name, overrides, seed) -> summary dict; trials are independent, so they run
on a process pool (one per core by default) or any executor of analysis.executors (a Dask
cluster). Each grid point is the product of one value per ``--param``; its trials use seeds
``first_seed .. first_seed + trials - 1``.

Aggregation per grid point, for each index and each direction's loss: the mean, the sample
standard deviation and a two-sided Student-t confidence interval of the mean,
mean ± t_{(1+c)/2, n-1} sd / sqrt(n) (no interval from a single trial), plus the count of trials in
each region. Values keep their YAML types (``--values 0,0.1`` are numbers in the JSON and CSV).
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis.executors import Executor, LocalExecutor
from testbed.indices import INDEX_NAMES, INDEX_UNITS

REGIONS = ("acceptable", "marginal", "unacceptable")


@dataclass(frozen=True)
class TrialSpec:
    scenario: str
    overrides: tuple[str, ...]
    seed: int


def run_spec(spec: TrialSpec) -> dict:
    from testbed.scenario import load_scenario
    from testbed.twin import run_trial

    return run_trial(load_scenario(spec.scenario, spec.overrides), seed=spec.seed, keep_traces=False).summary()


def run_specs(specs: Sequence[TrialSpec], jobs: int | None = None,
              progress: Callable[[int, int], None] | None = None,
              executor: Executor | None = None,
              fn: Callable[[TrialSpec], dict] | None = None) -> list[dict]:
    """Run every spec, results in spec order.

    By default on local processes (``jobs``, default one per core; one spec or ``jobs=1`` runs
    here). ``executor`` (analysis.executors: serial, local, Dask) overrides ``jobs``; ``fn``
    replaces `run_spec` (e.g. ``analysis.executors.run_spec_wall`` for the real-time testbed).
    """
    ex = executor if executor is not None else LocalExecutor(jobs)
    return ex.map(fn or run_spec, list(specs), progress)


def sweep_specs(scenario: str, base_overrides: Sequence[str], key: str, values: Sequence[object],
                seeds: Sequence[int]) -> list[TrialSpec]:
    """One setting over values (a one-parameter `grid_specs`)."""
    return grid_specs(scenario, base_overrides, [(key, values)], seeds)


def grid_points(params: Sequence[tuple[str, Sequence[Any]]]) -> list[dict[str, Any]]:
    """Every combination of one value per parameter, the first parameter varying slowest."""
    keys = [k for k, _ in params]
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(v for _, v in params))]


def grid_specs(scenario: str, base_overrides: Sequence[str], params: Sequence[tuple[str, Sequence[Any]]],
               seeds: Sequence[int]) -> list[TrialSpec]:
    return [TrialSpec(scenario, (*base_overrides, *(f"{k}={_yaml(v)}" for k, v in point.items())), s)
            for point in grid_points(params) for s in seeds]


def _yaml(v: Any) -> str:
    """A value as it reads back from ``--set`` (YAML): repr keeps floats exact, bools lower case."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def parse_values(text: str) -> list[Any]:
    """``0,0.1,phy`` -> [0, 0.1, "phy"]: each value parsed as YAML, the way ``--set`` reads it."""
    from testbed.scenario import parse_yaml

    out = []
    for raw in (v.strip() for v in text.split(",")):
        if not raw:
            continue
        try:
            v = parse_yaml(raw)
        except Exception:  # noqa: BLE001 - not YAML: the text itself
            v = raw
        out.append(v if isinstance(v, int | float | str | bool) else raw)
    return out


def t_interval(xs: np.ndarray, confidence: float) -> tuple[float | None, float | None]:
    """Student-t interval of the mean (None, None for fewer than two values)."""
    n = len(xs)
    if n < 2:
        return None, None
    from scipy.stats import t

    half = float(t.ppf(0.5 + confidence / 2, n - 1)) * float(xs.std(ddof=1)) / math.sqrt(n)
    m = float(xs.mean())
    return m - half, m + half


def stats(xs: Sequence[float], confidence: float) -> dict[str, Any]:
    a = np.asarray(xs, dtype=float)
    lo, hi = t_interval(a, confidence)
    return {"mean": float(a.mean()), "sd": float(a.std(ddof=1)) if len(a) > 1 else None, "ci": [lo, hi],
            "n": int(len(a))}


def aggregate_grid(params: Sequence[tuple[str, Sequence[Any]]], results: list[dict], seeds: Sequence[int],
                   confidence: float = 0.95) -> list[dict[str, Any]]:
    """One row per grid point (in `grid_points` order) from the results of `grid_specs`."""
    n = len(seeds)
    rows = []
    for i, point in enumerate(grid_points(params)):
        chunk = results[i * n:(i + 1) * n]
        regions = [r["region"] for r in chunk]
        rows.append({
            "point": point,
            "trials": len(chunk),
            "confidence": confidence,
            "seeds": list(seeds),
            "indices": {name: stats([r["indices"][name] for r in chunk], confidence) for name in INDEX_NAMES},
            "loss": {d: stats([r["loss"][d] for r in chunk], confidence) for d in ("m2s", "s2m")},
            "regions": {k: regions.count(k) for k in REGIONS},
        })
    return rows


def csv_columns(keys: Sequence[str]) -> list[str]:
    cols = [*keys, "trials", "first_seed"]
    for name in (*INDEX_NAMES, "loss_m2s", "loss_s2m"):
        cols += [f"{name}_mean", f"{name}_sd", f"{name}_ci_lo", f"{name}_ci_hi"]
    return cols + [f"n_{r}" for r in REGIONS]


def write_csv(path: Path, keys: Sequence[str], rows: list[dict[str, Any]]) -> None:
    """One line per grid point, numbers as numbers (empty cell: no value, e.g. no CI from one trial)."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(csv_columns(keys))
        for r in rows:
            cells: list[Any] = [r["point"][k] for k in keys] + [r["trials"], r["seeds"][0] if r["seeds"] else ""]
            for name in (*INDEX_NAMES, "loss_m2s", "loss_s2m"):
                s = r["indices"][name] if name in r["indices"] else r["loss"][name[5:]]
                cells += [_c(s["mean"]), _c(s["sd"]), _c(s["ci"][0]), _c(s["ci"][1])]
            cells += [r["regions"][k] for k in REGIONS]
            w.writerow(cells)


def _c(x: float | None) -> Any:
    return "" if x is None else repr(float(x))


def _num(x: float) -> str:
    """3 significant digits, never an exponent for the magnitudes an index takes."""
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    digits = max(0, 2 - int(math.floor(math.log10(abs(x)))))
    return f"{x:.{digits}f}"


def pm(s: dict[str, Any]) -> str:
    """``mean ± half-width`` of the CI: the half-width to 2 significant digits, the mean to the
    same decimal place (``530 ± 86``, ``0.4130 ± 0.0036``), no exponents."""
    mean, (lo, hi) = s["mean"], s["ci"]
    if lo is None or hi is None:
        return _num(mean)
    half = (hi - lo) / 2
    if half <= 0 or not math.isfinite(half):
        return f"{_num(mean)} ± 0"
    digits = 1 - int(math.floor(math.log10(half)))
    if digits < 0:  # 12346 ± 1346 -> 12300 ± 1300
        return f"{round(mean, digits):.0f} ± {round(half, digits):.0f}"
    return f"{mean:.{digits}f} ± {half:.{digits}f}"


def markdown_table(keys: Sequence[str], rows: list[dict[str, Any]]) -> str:
    head = [*keys, "loss m2s / s2m (%)", *INDEX_NAMES, "A / M / U"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        lm, ls = r["loss"]["m2s"]["mean"], r["loss"]["s2m"]["mean"]
        cells = [str(r["point"][k]) for k in keys] + [f"{lm * 100:.1f} / {ls * 100:.1f}"]
        cells += [pm(r["indices"][n]) for n in INDEX_NAMES]
        g = r["regions"]
        cells.append(f"{g['acceptable']} / {g['marginal']} / {g['unacceptable']}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_sweep(rows: list[dict[str, Any]], keys: Sequence[str], thresholds: dict[str, tuple[float, float]],
               title: str, out: Path | None = None, width: str | float = "page",
               formats: Sequence[str] | None = None):
    """Each index against the first parameter: mean and CI band per combination of the others,
    Table III's lower and upper thresholds. Returns the Figure."""
    from analysis import style

    w = style.width_in(width)
    cols = 3 if w > 5 else 2
    fig, axes = style.subplots(6 // cols, cols, width=w, height_in=(6 // cols) * (w / cols) * 0.75 + 0.9,
                               sharex=True, squeeze=False)
    x_key, others = keys[0], list(keys[1:])
    xs_all = list(dict.fromkeys(r["point"][x_key] for r in rows))
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in xs_all)
    pos = {v: (float(v) if numeric else float(i)) for i, v in enumerate(xs_all)}
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r["point"][k] for k in others), []).append(r)
    for ax, name in zip(axes.ravel(), INDEX_NAMES, strict=True):
        for gi, (g, grs) in enumerate(groups.items()):
            c = f"C{gi % 10}"
            lab = ", ".join(f"{k} = {v}" for k, v in zip(others, g, strict=True)) or "mean over trials"
            x = np.array([pos[r["point"][x_key]] for r in grs])
            m = np.array([r["indices"][name]["mean"] for r in grs])
            ax.plot(x, m, "o-", color=c, ms=3, label=lab)
            lo = np.array([np.nan if r["indices"][name]["ci"][0] is None else r["indices"][name]["ci"][0] for r in grs])
            hi = np.array([np.nan if r["indices"][name]["ci"][1] is None else r["indices"][name]["ci"][1] for r in grs])
            if np.isfinite(lo).any():
                # a log axis cannot show a band below zero: clip at a tenth of the mean
                ax.fill_between(x, np.maximum(lo, m * 0.1), hi, color=c, alpha=0.18, lw=0,
                                label=f"{lab}: {conf_label(rows)} CI of the mean")
        lo_t, hi_t = thresholds[name]
        ax.axhline(lo_t, color=style.REGION_COLORS["marginal"], ls="--", lw=0.9, label="lower threshold (Table III)")
        ax.axhline(hi_t, color=style.REGION_COLORS["unacceptable"], ls="--", lw=0.9,
                   label="upper threshold (Table III)")
        ax.set_yscale("log")
        ax.set_title(f"{name} ({INDEX_UNITS[name]})")
        if not numeric:
            ax.set_xticks([pos[v] for v in xs_all], [str(v) for v in xs_all])
    for ax in axes[-1]:
        ax.set_xlabel(x_key)
    handles, labels = style.unique_handles(axes.ravel())
    fig.legend(handles, labels, loc="outside lower center", ncols=style.columns_that_fit(labels, w - 0.1))
    fig.suptitle(title, x=0.01, ha="left")
    if out is not None:
        style.save(fig, out, formats, close=False)
    return fig


def conf_label(rows: list[dict[str, Any]]) -> str:
    c = rows[0].get("confidence") if rows else None
    return f"{c * 100:g} %" if isinstance(c, float) else "95 %"
