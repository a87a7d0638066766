"""The ramp method's trials (analysis/thresholds.py): one long trial per seed whose configured loss
rises linearly in time; the indices over a sliding window set against each window's mean loss.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from analysis.executors import wall_traces
from analysis.loss_application import configured_loss
from analysis.sweep import TrialSpec
from common.errors import ConfigError
from testbed.indices import INDEX_NAMES, sliding_indices


@dataclass(frozen=True)
class RampSpec:
    trial: TrialSpec
    window_s: float
    step_s: float


def _window_means(t: np.ndarray, g: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    cum = np.concatenate(([0.0], np.cumsum(np.diff(t) * (g[1:] + g[:-1]) / 2.0)))
    return (np.interp(ends, t, cum) - np.interp(starts, t, cum)) / (ends - starts)


def ramp_curves(scn: Any, master: dict[str, np.ndarray], slave: dict[str, np.ndarray],
                window_s: float, step_s: float) -> dict[str, Any]:
    """Sliding-window indices of one ramp trial against each window's mean configured loss.

    Also the window's measured loss (1 - packets received per tick, both directions averaged).
    """
    t = master["t_s"]
    xs = np.interp(t, slave["t_s"], slave["xs_m"])
    fs = np.interp(t, slave["t_s"], slave["fs_N"])
    ends, idx = sliding_indices(t, master["xm_m"], xs, master["fm_N"], fs, scn.control.H, scn.indices,
                                window_s, step_s)
    starts = np.maximum(ends - window_s, t[0] + scn.indices.start_s)
    conf = _window_means(t, configured_loss(scn.channel, t), starts, ends)
    rx = (np.clip(master["s2m_rx"], 0, 1) + np.clip(np.interp(t, slave["t_s"], slave["m2s_rx"]), 0, 1)) / 2.0
    measured = 1.0 - _window_means(t, rx, starts, ends)
    return {"t_end_s": ends.tolist(), "loss": conf.tolist(), "measured_loss": measured.tolist(),
            "indices": {n: np.asarray(idx[n]).tolist() for n in INDEX_NAMES}}


def run_ramp(spec: RampSpec) -> dict[str, Any]:
    """One ramp trial in virtual time -> `ramp_curves` (picklable, for any executor)."""
    from testbed.scenario import load_scenario
    from testbed.twin import run_trial

    scn = load_scenario(spec.trial.scenario, spec.trial.overrides)
    res = run_trial(scn, seed=spec.trial.seed)
    return {"seed": spec.trial.seed, **ramp_curves(scn, res.master, res.slave, spec.window_s, spec.step_s)}


def run_ramp_wall(spec: RampSpec) -> dict[str, Any]:
    """One ramp trial through the real-time testbed; the curves from the traces it wrote where the
    run is valid, else from the reference twin's for the same packet fates (``source`` says which:
    `analysis.executors.wall_traces`)."""
    from testbed.scenario import load_scenario

    scn = load_scenario(spec.trial.scenario, spec.trial.overrides, spec.trial.seed)
    m, s, source = wall_traces(spec.trial, scn, "teleop-ramp-")
    return {"seed": spec.trial.seed, "source": source, **ramp_curves(scn, m, s, spec.window_s, spec.step_s)}


def on_common_axis(trials: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Put every trial's window curves on the first trial's loss axis.

    In virtual time every trial has the same windows, so this changes nothing; wall-clock traces
    have their own stamps, so their curves are interpolated onto the first trial's losses.
    """
    x0 = np.asarray(trials[0]["loss"], dtype=float)
    if x0.size < 2 or np.any(np.diff(x0) <= 0):
        raise ConfigError("--ramp-max", None, "the ramp's window losses do not increase (is the ramp too short?)")
    out = [trials[0]]
    for t in trials[1:]:
        x = np.asarray(t["loss"], dtype=float)
        if x.shape == x0.shape and np.allclose(x, x0, rtol=0, atol=1e-12):
            out.append(t)
            continue
        out.append({**t, "loss": x0.tolist(),
                    "measured_loss": np.interp(x0, x, t["measured_loss"]).tolist(),
                    "indices": {n: np.interp(x0, x, t["indices"][n]).tolist() for n in INDEX_NAMES}})
    return out
