"""The index-vs-loss figure of `teleop thresholds --out` (ramp, stepped and paper methods).

Six panels, one per index, on a log scale: each trial's curve, their mean, the index's lower and
upper thresholds (their values in the panel's title), F_M and F_U as vertical lines with their
confidence band; one legend below the panels for every line and band, the numbers (F, interval,
the index that binds in how many trials) in the title. A band is clipped to the loss axis and is
not shaded when it covers more than `BAND_MAX_SHARE` of it -- with two or three trials a Student-t
interval spans the whole axis and says nothing -- and the legend says so. Style, sizes and file
formats: analysis/style.py; `analysis.thresholds.plot_curves` writes the files.
"""

from __future__ import annotations

import math
import re
import textwrap
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from analysis.thresholds import binds_text
from testbed.indices import INDEX_NAMES, INDEX_UNITS

#: a confidence band wider than this share of the loss axis says nothing and is not shaded
BAND_MAX_SHARE = 0.5
NB = "\u00a0"  # no-break space: a title wraps between statements, never inside "F_M = 60.6 %"


def indices_figure(result: dict[str, Any], width: str | float = "page"):
    """Each index against loss: per-trial curves, their mean, the index's two thresholds (values in the
    panel's title), F_M and F_U with their confidence band; one legend below for all six panels, the
    numbers (F, interval, binding index) in the title."""
    from analysis import style

    w = style.width_in(width)
    cols = 3 if w > 5 else 2
    rows = len(INDEX_NAMES) // cols
    fig = style.figure(w, height_in=w)
    axes = fig.subplots(rows, cols, sharex=True).ravel()
    x = np.asarray(result["loss"], dtype=float) * 100
    for ax, name in zip(axes, INDEX_NAMES, strict=True):
        _index_panel(ax, x, result, name, wide=w > 5)
    notes = _f_lines(axes, result, float(np.min(x)), float(np.max(x)))
    axes[0].set_xlim(float(np.min(x)), float(np.max(x)))
    for ax in axes:
        _sparse_log_labels(ax)
    xlabel = "\n".join(textwrap.wrap(result.get("x_label", "mean packet loss (%)"), int(w / cols * 15)))
    for ax in axes[-cols:]:
        ax.set_xlabel(xlabel)
    handles, labels = style.unique_handles(axes)
    handles += [_blank() for _ in notes]
    labels += notes
    ncols = style.columns_that_fit(labels, w - 0.1)
    fig.legend(handles, labels, loc="outside lower center", ncols=ncols)
    title = _title(result, w)
    fig.suptitle(title, x=0.01, ha="left")
    # panels of a fixed height; the legend's rows and the title's lines on top of them
    panel_h = w / cols * (0.6 if w > 5 else 0.72)
    fig.set_size_inches(w, rows * (panel_h + 0.5) + 0.45 + 0.14 * (title.count("\n") + 1)
                        + 0.14 * -(-len(labels) // ncols))
    return fig


def _sparse_log_labels(ax: Any) -> None:
    """With fewer than two powers of ten in view matplotlib labels the minor ticks 2, 3, 4, 6 of a log
    axis, which touch in a panel an inch tall: label only 2 and 5 times a power of ten then (all of
    them when the axis spans less than 0.6 of a decade)."""
    from matplotlib.ticker import FuncFormatter

    lo, hi = ax.get_ylim()
    if math.floor(math.log10(hi)) - math.floor(math.nextafter(math.log10(lo), -math.inf)) >= 2:
        return  # matplotlib then labels the powers of ten only
    keep = {2.0, 5.0} if math.log10(hi / lo) > 0.6 else {float(k) for k in range(1, 10)}

    def label(v: float, _pos: int) -> str:
        mant = round(v / 10 ** math.floor(math.log10(v) + 1e-9), 6)
        return f"{v:g}" if v > 0 and mant in keep else ""

    ax.yaxis.set_minor_formatter(FuncFormatter(label))


def _blank() -> Any:
    from matplotlib.lines import Line2D

    return Line2D([], [], ls="none")


def _index_panel(ax: Any, x: np.ndarray, result: Mapping[str, Any], name: str, wide: bool) -> None:
    from analysis.runs import INDEX_LABELS
    from analysis.style import REGION_COLORS

    c, n = result["curves"][name], result["trials"]
    if n > 1:
        for y in c["per_trial"]:
            ax.plot(x, y, color="0.72", lw=0.5, label=f"each of the {n} trials")
    ax.plot(x, c["mean"], color="k", lw=1.1, label=f"mean over the {n} trials" if n > 1 else "the one trial")
    lo, hi = result["thresholds"][name]
    ax.axhline(lo, color=REGION_COLORS["marginal"], ls="--", lw=1.0, label="lower threshold (1st value in each title)")
    ax.axhline(hi, color=REGION_COLORS["unacceptable"], ls="--", lw=1.0, label="upper threshold (2nd value)")
    ax.set_yscale("log")
    ax.set_title(f"{INDEX_LABELS[name]} ({INDEX_UNITS[name]})\n{'thresholds ' if wide else ''}{lo:g} / {hi:g}")


def _f_lines(axes: Sequence[Any], result: Mapping[str, Any], x0: float, x1: float) -> list[str]:
    """F_M and F_U as vertical lines on every panel, with their confidence band where it is informative:
    clipped to the loss axis, and not shaded when wider than `BAND_MAX_SHARE` of it. Returns the legend
    notes for what is not drawn (a band too wide, an F no trial reached)."""
    from analysis.style import REGION_COLORS

    notes = []
    for key, col in (("F_M", REGION_COLORS["marginal"]), ("F_U", REGION_COLORS["unacceptable"])):
        f = result[key]
        conf = f"{f['confidence'] * 100:g} % CI of {key}"
        if f["mean"] is None:
            notes.append(f"{key}: no trial crossed (no line)")
            continue
        band, band_label = None, ""
        lo, hi = f["ci"]
        if lo is None:
            notes.append(f"{conf}: none from one trial")
        else:
            a, b = max(lo * 100, x0), min(hi * 100, x1)
            if b - a > BAND_MAX_SHARE * (x1 - x0):
                notes.append(f"{conf}: wider than half the axis, not shaded")
            else:
                band = (a, b)
                band_label = conf + (", clipped to the axis" if (a, b) != (lo * 100, hi * 100) else "")
        label = f"{key}: mean of the " + ("crossing trials" if result["method"] == "paper" else "trials' crossings")
        for ax in axes:
            ax.axvline(f["mean"] * 100, color=col, lw=1.0, label=label)
            if band is not None:
                ax.axvspan(*band, color=col, alpha=0.15, lw=0, label=band_label)
    return notes


def _how(result: Mapping[str, Any]) -> str:
    st = result.get("settings") or {}
    if result["method"] == "ramp" and "ramp_s" in st:
        return f"a {st['ramp_s']:g} s ramp to {st['ramp_max'] * 100:g} %, {st['window_s']:g} s windows"
    if result["method"] == "stepped" and "levels" in st:
        return f"{len(st['levels'])} levels of {st['trial_s']:g} s"
    if result["method"] == "paper" and "trial_s" in st:
        return f"{st['trial_s']:g} s ramps to {st['ramp_max'] * 100:g} %"
    return ""


def _title(result: Mapping[str, Any], w: float) -> str:
    """Scenario, method, trials, then F_M and F_U with their interval and the index that binds;
    wrapped to the figure's width between statements, never inside "60.6 %" or "(2/2 trials)"."""
    from analysis.fig8 import short

    def nb(text: str) -> str:
        return text.replace(" ", NB)

    how = _how(result)
    words = [f"{result['scenario']}," if result.get("scenario") else "",
             nb(f"{result['method']} method") + (nb(" (Fig. 8)") if result["method"] == "paper" else "") + ",",
             nb(f"{result['trials']} trials") + ("," if how else ":"), *([nb(how) + ":"] if how else [])]
    for key in ("F_M", "F_U"):
        f = result[key]
        ci = "" if f["ci"][0] is None else f" [{f['ci'][0] * 100:.1f}, {f['ci'][1] * 100:.1f}]"
        v = f"{key} = {_pct(f['mean'])}{ci}"
        if result["method"] == "paper":  # "> 50 %" when no trial crossed, "(3/10 > 50 %)" when some did not
            s = short(f)
            v = f"{key} {s}" if f["mean"] is None else v + s[len(_pct(f["mean"])):]
        binds = re.sub(r"(\d) (%|trials)", rf"\1{NB}\2", binds_text(f))
        words += [nb(v) + ",", f"binds{NB}{binds}" + (";" if key == "F_M" else "")]
    return "\n".join(textwrap.wrap(" ".join(wd for wd in words if wd), int(w * 15)))


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{v * 100:.1f} %"
