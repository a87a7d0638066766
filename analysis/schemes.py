"""Every scheme on one task, side by side: the six indices and the energy audit (docs/schemes.md).

``python -m analysis.schemes [--out docs/schemes-indices.png] [--markdown]`` runs S3's task in the
twin for each scheme with the loss handling it is meant to run with, on three channels (ideal; 20 %
Bernoulli loss each way; a constant 50 ms one-way delay), seeds 1-5, and draws the six indices
against Table III's thresholds. Gains are each scheme's defaults (docs/schemes.md, "Gains").
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis import style
from testbed.indices import INDEX_NAMES, INDEX_UNITS
from testbed.scenario import load_scenario
from testbed.twin import run_trial

#: (label, overrides): what each scheme runs with by default here
COMBOS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("pf / hold", ("control.scheme=pf",)),
    ("pp / hold", ("control.scheme=pp",)),
    ("wave / zero", ("control.scheme=wave", "control.loss_handling=zero")),
    ("wave / passive", ("control.scheme=wave", "control.loss_handling=passive")),
    ("tdpa(pf) / hold", ("control.scheme=tdpa", "traffic.payload_B=56")),
    ("4ch / hold", ("control.scheme=4ch", "traffic.payload_B=56")),
    ("pf / hold / deadband", ("control.scheme=pf", "control.send=deadband")),
)
CHANNELS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("ideal", ("channel.model=ideal",)),
    ("20 % loss", ("channel.model=bernoulli", "channel.loss=0.2")),
    ("50 ms delay", ("channel.model=delay", "channel.delay_s=0.05")),
)


@dataclass(frozen=True)
class Cell:
    indices: dict[str, float]  # mean over the seeds
    regions: dict[str, int]  # trials per region
    produced_J: float  # the channel's largest generated energy, worst seed


def run(scenario: str = "S3", seeds: tuple[int, ...] = (1, 2, 3, 4, 5), duration_s: float = 20.0,
        ) -> dict[tuple[str, str], Cell]:
    out = {}
    for label, sets in COMBOS:
        for ch, ch_sets in CHANNELS:
            res = [run_trial(load_scenario(scenario, [*sets, *ch_sets, f"duration_s={duration_s:g}"]), seed=s)
                   for s in seeds]
            idx = {n: float(np.mean([r.indices.as_dict()[n] for r in res])) for n in INDEX_NAMES}
            regions = {k: sum(r.region == k for r in res) for k in ("acceptable", "marginal", "unacceptable")}
            produced = max(r.energy.produced_J for r in res if r.energy is not None)
            out[label, ch] = Cell(idx, regions, produced)
    return out


def markdown(cells: dict[tuple[str, str], Cell]) -> str:
    head = "| scheme / loss handling | channel | " + " | ".join(INDEX_NAMES) + " | A / M / U | produced (J) |"
    rows = [head, "|" + "---|" * (len(INDEX_NAMES) + 4)]
    for (label, ch), c in cells.items():
        vals = " | ".join(f"{c.indices[n]:.3g}" for n in INDEX_NAMES)
        r = c.regions
        rows.append(f"| {label} | {ch} | {vals} | {r['acceptable']} / {r['marginal']} / {r['unacceptable']} "
                    f"| {c.produced_J:.3g} |")
    return "\n".join(rows)


#: the x-axis' short names (the legend of the figure says what they stand for: docs/schemes.md)
SHORT = {"pf / hold": "pf", "pp / hold": "pp", "wave / zero": "wave\nzero", "wave / passive": "wave\npassive",
         "tdpa(pf) / hold": "tdpa", "4ch / hold": "4ch", "pf / hold / deadband": "pf\ndeadband"}


def draw(cells: dict[tuple[str, str], Cell], target: Path, width: str = "page") -> list[Path]:
    from testbed.indices import Thresholds

    th = Thresholds()
    rows, cols = (2, 3) if width == "page" else (3, 2)
    fig, axes = style.subplots(rows, cols, width=width, aspect=0.62 if width == "page" else 1.35)
    labels = [lab for lab, _ in COMBOS]
    chans = [c for c, _ in CHANNELS]
    x = np.arange(len(labels))
    w = 0.8 / len(chans)
    for ax, name in zip(axes.flat, INDEX_NAMES, strict=True):
        for j, ch in enumerate(chans):
            v = [cells[lab, ch].indices[name] for lab in labels]
            ax.bar(x + (j - (len(chans) - 1) / 2) * w, v, w, label=ch, color=f"C{j}")
        lo, hi = th.for_index(name)
        ax.axhline(lo, color="0.35", lw=0.8, ls="--", label="lower threshold")
        ax.axhline(hi, color="0.1", lw=0.8, ls="-", label="upper threshold")
        ax.set_yscale("log")
        ax.set_title(f"{name} ({INDEX_UNITS[name]})")
        if width == "page":
            ax.set_xticks(x, [SHORT[lab] for lab in labels], fontsize="x-small")
        else:  # a column is too narrow for two-line names side by side: one line each, upright
            ax.set_xticks(x, [SHORT[lab].replace("\n", " ") for lab in labels], fontsize="x-small", rotation=90)
    handles, names = style.unique_handles(axes.flat)
    fig.legend(handles, names, loc="outside upper center", ncols=len(names) if width == "page" else 3)
    return style.save(fig, target)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="the figure (.png, .pdf or .svg)")
    ap.add_argument("--width", default="page", choices=("column", "page"))
    ap.add_argument("--markdown", action="store_true", help="the table on stdout")
    a = ap.parse_args(argv)
    cells = run()
    if a.markdown:
        print(markdown(cells))
    if a.out:
        draw(cells, a.out, a.width)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
