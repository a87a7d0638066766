"""The comparison's figure (`teleop schemes --out`): F_M and F_U of every combination, with intervals.

One row per combination, one panel per bound, the loss on x. Each method is a marker (ramp,
stepped, paper on Bernoulli loss; dcf: the mean loss the dcf trials measured at their crossing
distance), with its confidence interval as a bar. A censored F (no trial crossed up to the end of
the range) is an open arrow at that end, never a point; a partly censored one is drawn hollow (a
lower bound). The index that binds (the headline stepped method's; dcf's where it differs) is
written at the right of each row.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from analysis import style
from analysis.compare import METHODS, cell

#: marker, colour and label of each curve (the same in every figure of the comparison)
SERIES = {"ramp": ("o", "C0", "Bernoulli, ramp"), "stepped": ("s", "C1", "Bernoulli, stepped"),
          "paper": ("^", "C2", "Bernoulli, paper (Fig. 8)"), "dcf": ("D", "C3", "dcf, loss measured at d")}
ROW_IN = 0.16  # height of one combination's row
CENSORED = "censored: no crossing up to the range's end"
INTERVAL = "confidence interval (colour: method)"
AT_START = "over at the range's first point (F at most there)"
PARTLY = "hollow: some trials censored (a lower bound)"


def _points(c: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    """(series, bound, cell) of one combination: the dcf cell in measured loss, not metres."""
    out = []
    b = c["channels"].get("bernoulli")
    d = c["channels"].get("dcf")
    for key in ("F_M", "F_U"):
        for m in METHODS:
            if b is not None and m in b["methods"]:
                mr = b["methods"][m]
                out.append((m, key, cell(mr[key], mr["loss"][-1] if mr.get("loss") else None)))
        if d is not None:
            f = d["methods"]["dcf"][key]
            la = f["measured_loss_at"]
            top = d["methods"]["dcf"].get("measured_loss") or [None]
            x = cell({**la, "per_trial": f["per_trial"], "censored": f["censored"], "at_start": f.get("at_start"),
                      "binding": f["binding"]}, top[-1])
            out.append(("dcf", key, x))
    return out


def draw(result: dict[str, Any], stem: Path, width: str = "page", formats: Sequence[str] | None = None) -> list[Path]:
    """`comparison_figure` written to ``stem`` + .png/.pdf/.svg (or ``formats``)."""
    return style.save(comparison_figure(result, width), stem, formats)


def comparison_figure(result: dict[str, Any], width: str = "page") -> Any:
    combos = [c for c in result["combinations"] if c["channels"]]
    n = len(combos)
    page = width == "page"
    # the legend (4 lines at a page, 7 at a column), titles and x labels, then the rows
    h = 1.5 + ROW_IN * n if page else 2.6 + 2 * ROW_IN * n
    fig, axes = style.subplots(1 if page else 2, 2 if page else 1, width=width, height_in=h, sharey=True,
                               squeeze=False)
    panels = dict(zip(("F_M", "F_U"), axes.flat, strict=True))
    offs = {s: (i - 1.5) * 0.18 for i, s in enumerate(SERIES)}
    for row, c in enumerate(combos):
        y0 = n - 1 - row
        for series, key, x in _points(c):
            ax = panels[key]
            mk, col, _label = SERIES[series]
            y = y0 + offs[series]
            if x["status"] == "censored":
                if x["up_to"] is not None:
                    ax.plot([x["up_to"] * 100], [y], marker=">", mfc="none", color=col, ls="none", label=CENSORED)
                continue
            if x["value"] is None:
                continue
            if x["lo"] is not None:
                ax.plot([x["lo"] * 100, x["hi"] * 100], [y, y], color=col, lw=0.8, label=INTERVAL)
            if x["status"] == "at_start":
                ax.plot([x["value"] * 100], [y], marker="<", mfc="none", color=col, ls="none", label=AT_START)
                continue
            if x["status"] == "partly_censored":
                ax.plot([x["value"] * 100], [y], marker=mk, color=col, ls="none", mfc="none", label=PARTLY)
            else:
                ax.plot([x["value"] * 100], [y], marker=mk, color=col, ls="none", label=_label)
        for key, ax in panels.items():
            b = (c["channels"].get("bernoulli") or {}).get("methods", {}).get("stepped")
            bind = b[key].get("binding") if b else None
            if bind:
                ax.annotate(bind, xy=(1.0, y0), xycoords=("axes fraction", "data"), xytext=(2, 0),
                            textcoords="offset points", va="center", fontsize=style.MIN_FONT_PT,
                            annotation_clip=False)
    for key, ax in panels.items():
        ax.set_xlim(0, 100)
        ax.set_xlabel(f"{key}: mean loss (%)")
        ax.set_ylim(-0.6, n - 0.4)
        ax.set_yticks(range(n), [c["label"] for c in reversed(combos)])
        ax.set_title(f"{key} (binding index at right)")
    handles, labels = style.unique_handles(axes.flat)
    fig.legend(handles, labels, loc="outside upper center", ncols=2 if page else 1)
    return fig
