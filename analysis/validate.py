"""Validation of the charts (Section V): S1-S8 through the emulator, predicted vs observed region.

For each scenario: the *predicted* region is the chart's, i.e. the channel's mean loss
(analysis.charts.channel_mean_loss: Eq. 5 for ``phy``, p^R for ``retry``) against F_M and F_U;
the *observed* region is the Table III rule applied to the six indices averaged over the trials
(seeds); the regions of the single trials are counted too. Agreement is predicted == observed.
Table VI's own label (``expected_region``) is shown alongside.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from analysis.charts import channel_mean_loss, region_of
from analysis.executors import Executor
from analysis.sweep import TrialSpec, run_spec, run_specs
from testbed.indices import INDEX_NAMES, Indices

ABBREV = {"acceptable": "A", "marginal": "M", "unacceptable": "U", None: "-"}


def validation_specs(scenarios: Sequence[str], seeds: Sequence[int], overrides: Sequence[str] = (),
                     duration_s: float | None = None) -> list[TrialSpec]:
    extra = [] if duration_s is None else [f"duration_s={duration_s!r}"]
    return [TrialSpec(s, (*overrides, *extra), seed) for s in scenarios for seed in seeds]


def validation_rows(loaded: Sequence[Any], summaries: list[dict], n_seeds: int, fm: float, fu: float) -> list[dict]:
    """One row per scenario from its trials' summaries (``n_seeds`` consecutive ones each)."""
    rows = []
    for i, scn in enumerate(loaded):
        chunk = summaries[i * n_seeds:(i + 1) * n_seeds]
        pred_loss, pred_label = channel_mean_loss(scn)
        predicted = None if pred_loss is None else region_of(pred_loss, fm, fu)
        mean_idx = {n: float(np.mean([r["indices"][n] for r in chunk])) for n in INDEX_NAMES}
        th = scn.indices.thresholds
        idx = Indices(**mean_idx)
        observed = idx.region(th)
        losses = [float(np.mean([r["loss"]["m2s"], r["loss"]["s2m"]])) for r in chunk]
        regions = [r["region"] for r in chunk]
        r = scn.channel.radio
        rows.append({
            "scenario": scn.name,
            "table_vi": scn.expected_region,
            "channel": scn.channel.model,
            "n": r.n, "pt_mW": r.pt_mW, "d_m": r.d_m,
            "predicted_loss": pred_loss, "predicted_loss_kind": pred_label,
            "predicted": predicted,
            "observed_loss": float(np.mean(losses)),
            "observed_loss_sd": float(np.std(losses, ddof=1)) if len(losses) > 1 else 0.0,
            "indices": mean_idx,
            "binding": idx.binding(th),
            "observed": observed,
            "trial_regions": {k: regions.count(k) for k in ("acceptable", "marginal", "unacceptable")},
            "agree": predicted == observed,
            "agree_table_vi": None if scn.expected_region is None else observed == scn.expected_region,
            "trials": len(chunk),
            # --clock wall: trials whose verdict is the reference twin's, the host having limited them
            "host_limited": sum((t.get("verdict") or {}).get("source", "wall") != "wall" for t in chunk),
        })
    return rows


def validate(scenarios: Sequence[str], seeds: Sequence[int], fm: float, fu: float,
             overrides: Sequence[str] = (), duration_s: float | None = None,
             executor: Executor | None = None, fn: Callable[[TrialSpec], dict] | None = None,
             progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    from testbed.scenario import load_scenario

    extra = [] if duration_s is None else [f"duration_s={duration_s!r}"]
    loaded = [load_scenario(s, [*overrides, *extra]) for s in scenarios]  # one-line errors first
    specs = validation_specs(scenarios, seeds, overrides, duration_s)
    summaries = run_specs(specs, progress=progress, executor=executor, fn=fn or run_spec)
    rows = validation_rows(loaded, summaries, len(seeds), fm, fu)
    return {"F_M": fm, "F_U": fu, "seeds": list(seeds), "duration_s": loaded[0].duration_s if loaded else None,
            "rows": rows, "agreement": sum(r["agree"] for r in rows), "scenarios": len(rows)}


def markdown(result: dict[str, Any]) -> str:
    """A Table VI-like table."""
    head = ["", "n", "Pt (mW)", "d (m)", "Table VI", "predicted loss (%)", "predicted", "observed loss (%)",
            *INDEX_NAMES, "observed", "trials A/M/U", "agree"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in result["rows"]:
        g = r["trial_regions"]
        pl = "—" if r["predicted_loss"] is None else f"{r['predicted_loss'] * 100:.1f}"
        cells = [r["scenario"], f"{r['n']:g}", f"{r['pt_mW']:g}", f"{r['d_m']:g}", ABBREV[r["table_vi"]], pl,
                 ABBREV[r["predicted"]], f"{r['observed_loss'] * 100:.1f} ± {r['observed_loss_sd'] * 100:.1f}",
                 *(f"{r['indices'][n]:.3g}" for n in INDEX_NAMES), ABBREV[r["observed"]],
                 f"{g['acceptable']}/{g['marginal']}/{g['unacceptable']}", "yes" if r["agree"] else "**no**"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
