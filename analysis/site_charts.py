"""The region against distance and transmit power at a site (issue 30), from closed-loop trials.

The paper's chart (Fig. 11) puts the region where Eq. 5's per-frame loss crosses F_M and F_U. A
site adds what Eq. 5 leaves out: other stations contending for the medium, and fading that moves
with the operator. Each panel here is a grid of (distance, power) cells, each cell one closed-loop
trial in virtual time (testbed.twin.run_trial through analysis.sweep.run_specs: the emulator's own
region rule on the six indices, not Eq. 5), on the ``dcf`` medium at `RATE_HZ` both ways:

- alone (the master and the slave only);
- with 5 and with 10 background stations at the midpoint, each sending `BG_RATE_HZ` frames/s of
  `BG_PACKET_B` bytes to the master (~80 kbit/s each: telemetry, a low-rate camera);
- alone, at a site moving at 1 m/s (Gudmundson shadowing with a 20 m decorrelation distance and
  Rayleigh fading, f_D ~ 8 Hz at 2.4 GHz).

The packet rate is 500 Hz, not the paper's 1 kHz: two-way 1 kHz needs ~127 % of an 802.11b
medium with Table IV's MAC (docs/channel.md, "Load"), which saturates every cell.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from analysis.charts import PAPER_F, LossModel, distance_for
from analysis.sweep import TrialSpec, run_specs

RATE_HZ = 500.0
BG_RATE_HZ = 10.0
BG_PACKET_B = 1000
BASE = ("channel.model=dcf", f"traffic.rate_hz={RATE_HZ:g}")


def _stations(n: int) -> str:
    return f"channel.stations=[{{count: {n}, traffic: cbr, rate_hz: {BG_RATE_HZ:g}, packet_B: {BG_PACKET_B}}}]"


CONDITIONS: dict[str, tuple[str, ...]] = {
    "dcf alone": (),
    "5 background stations": (_stations(5),),
    "10 background stations": (_stations(10),),
    "moving site, 1 m/s": ("channel.fading.shadowing=gudmundson", "channel.fading.small_scale=rayleigh",
                           "channel.fading.speed_mps=1"),
}
REGION_CODE = {"acceptable": 0, "marginal": 1, "unacceptable": 2}


def grid(radio: Any, n_d: int = 9,
         pts_mW: Sequence[float] = (10, 25, 40, 60, 80, 100)) -> tuple[list[float], list[float]]:
    """Distances from 20 m to past the paper's F_U border at the highest power, and the powers."""
    eq5 = LossModel("eq5", 1)  # (R is for the retry view only)
    d_fu = distance_for(radio, radio.n, max(pts_mW), PAPER_F[1], eq5)
    d_top = 1.3 * d_fu if math.isfinite(d_fu) else 4 * radio.d0_m
    return [round(float(x), 1) for x in np.linspace(20.0, d_top, n_d)], [float(p) for p in pts_mW]


def specs(scenario: str, ds: Sequence[float], pts: Sequence[float], trial_s: float, seed: int, trials: int,
          extra: Sequence[str] = ()) -> list[TrialSpec]:
    """``trials`` trials (seeds seed, seed + 1, ...) per (condition, distance, power), in that order."""
    out = []
    for over in CONDITIONS.values():
        for d in ds:
            for p in pts:
                cell = (*BASE, *extra, *over, f"duration_s={trial_s:g}", f"channel.radio.d_m={d:g}",
                        f"channel.radio.pt_mW={p:g}")
                out += [TrialSpec(scenario, cell, seed + k) for k in range(trials)]
    return out


def majority(rs: Sequence[str]) -> str:
    """The region most of a cell's trials fell in; a tie goes to the worse region."""
    return max(REGION_CODE, key=lambda r: (rs.count(r), REGION_CODE[r]))


def regions(results: Sequence[dict], ds: Sequence[float], pts: Sequence[float],
            trials: int) -> dict[str, list[list[str]]]:
    """condition -> [distance][power] regions (`majority` of the cell), from `specs`' results."""
    out: dict[str, list[list[str]]] = {}
    it = iter(results)
    for name in CONDITIONS:
        out[name] = [[majority([next(it)["region"] for _ in range(trials)]) for _ in pts] for _ in ds]
    return out


def site_figure(radio: Any, ds: Sequence[float], pts: Sequence[float], by_cond: dict[str, list[list[str]]],
                fm: float, fu: float, title: str) -> Any:
    """The paper's chart (Eq. 5 regions) and one closed-loop panel per condition, side by side."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    from analysis import style
    from analysis.chart_figures import _fig11_regions

    style.apply()
    rc = style.REGION_COLORS
    n = 1 + len(by_cond)
    cols = 3
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(style.PAGE_IN, 2.3 * rows), sharex=True, sharey=True,
                             constrained_layout=True)
    flat = list(np.ravel(axes))
    eq5 = LossModel("eq5", 1)
    pt_max = max(pts) * 1.1
    _fig11_regions(flat[0], radio, radio.n, fm, fu, eq5, pt_max)
    flat[0].set_title(f"paper's chart: Eq. 5, n = {radio.n:g}")
    cmap = ListedColormap([rc["acceptable"], rc["marginal"], rc["unacceptable"]])
    de = _edges(ds)
    pe = _edges(pts)
    for ax, (name, reg) in zip(flat[1:], by_cond.items(), strict=False):
        codes = np.array([[REGION_CODE[r] for r in row] for row in reg], dtype=float).T  # [power][distance]
        ax.pcolormesh(de, pe, codes, cmap=cmap, vmin=-0.5, vmax=2.5, alpha=0.55, edgecolors="white", linewidth=0.5)
        ax.set_title(name)
    for ax in flat[n:]:
        ax.set_visible(False)
    for ax in flat[:n]:
        ax.set_xlim(0, de[-1])
        ax.set_ylim(0, pt_max)
    for k, ax in enumerate(flat[:n]):
        if k + cols >= n:  # nothing drawn below it: its own distance axis
            ax.set_xlabel("distance d (m)")
            ax.tick_params(labelbottom=True)
    for r in range(rows):
        flat[r * cols].set_ylabel("Pt (mW)")
    handles = [plt.Rectangle((0, 0), 1, 1, color=rc[k], alpha=0.55) for k in REGION_CODE]
    fig.legend(handles, list(REGION_CODE), loc="lower right", bbox_to_anchor=(0.98, 0.06), frameon=False)
    fig.suptitle(title)
    return fig


def _edges(x: Sequence[float]) -> np.ndarray:
    """Cell edges halfway between grid values (the outer ones as far out as the inner ones)."""
    a = np.asarray(x, dtype=float)
    mid = (a[1:] + a[:-1]) / 2
    return np.concatenate(([max(a[0] - (mid[0] - a[0]), 0.0)], mid, [a[-1] + (a[-1] - mid[-1])]))


def write_site_charts(scenario: str, scn: Any, fm: float, fu: float, out: Path, trial_s: float = 10.0,
                      seed: int = 1, trials: int = 3, jobs: int | None = None,
                      extra: Sequence[str] = ()) -> dict[str, Any]:
    """Run the trials of ``scenario`` (a name or file; ``scn`` is it resolved, with the ``extra``
    ``--set``s), write site.png / site.svg and site.json into ``out``; the JSON report."""
    import json

    from analysis import style

    radio = scn.channel.radio
    ds, pts = grid(radio)
    res = run_specs(specs(scenario, ds, pts, trial_s, seed, trials, extra), jobs=jobs)
    by_cond = regions(res, ds, pts, trials)
    title = (f"{scn.name}: the region at a site from closed-loop trials (majority of {trials} x {trial_s:g} s per "
             f"cell; dcf, {RATE_HZ:g} Hz both ways)")
    fig = site_figure(radio, ds, pts, by_cond, fm, fu, title)
    out.mkdir(exist_ok=True)
    files = [str(f) for f in style.save(fig, out / "site", ("png", "svg"))]
    rep = {"scenario": scn.name, "distances_m": ds, "pt_mW": pts, "trial_s": trial_s, "seed": seed, "trials": trials,
           "rate_hz": RATE_HZ, "conditions": {k: list(v) for k, v in CONDITIONS.items()}, "regions": by_cond,
           "files": files}
    (out / "site.json").write_text(json.dumps(rep, indent=1) + "\n")
    rep["files"].append(str(out / "site.json"))
    return rep
