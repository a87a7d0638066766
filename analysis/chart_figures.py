"""The charts' figures: Fig. 11 (the regions in the power-distance plane, one panel per n) and
Fig. 2 (loss against distance at several powers), in the one figure style (analysis/style.py), and
`write_charts`, which writes them with Table V. The numbers behind them are analysis/charts.py's."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from analysis.charts import (
    FIG2_PTS_MW,
    FORMATS,
    LossModel,
    distance_for,
    lookup_table,
    loss_at,
    models_for,
    power_for,
    radio_dict,
    region_of,
    table_markdown,
    write_table_csv,
)
from netem.config import RadioParams


def write_charts(scn: Any, fm: float, fu: float, f_label: str, ns: Sequence[float], pts: Sequence[float],
                 which: str, fig2_n: float, out: Path, formats: Sequence[str] = FORMATS,
                 observed: dict[str, str] | None = None) -> dict[str, Any]:
    """Write every table and figure into ``out``; return the JSON report.

    ``observed``: scenario name -> the region the emulator observed (``teleop validate``), drawn
    on Fig. 11 against Table VI's expected region; without it the chart's own prediction is used."""
    from testbed.scenario import load_scenario

    radio = scn.channel.radio
    models = models_for(scn, which)
    validation = [load_scenario(f"S{i}") for i in range(1, 9)]  # Table VI, drawn on the charts
    rows = lookup_table(radio, ns, pts, fm, fu, models)
    out.mkdir(exist_ok=True)
    files = [out / "table-v.csv", out / "table-v.md"]
    write_table_csv(files[0], rows)
    head = (f"# Lookup table (Table V)\n\nRadio: scenario `{scn.name}` — {radio_line(radio)}.\n"
            f"F_M = {fm * 100:.4g} %, F_U = {fu * 100:.4g} %: {f_label}.\n\n")
    hl = [(2.7, 90.0), (2.0, 63.0)]
    files[1].write_text(head + table_markdown(rows, models, fm, fu, hl))
    for m in models:
        marks = [Mark(s.channel.radio.n, s.channel.radio.d_m, s.channel.radio.pt_mW, s.name, "scenario",
                      s.expected_region, (observed or {}).get(s.name)) for s in validation]
        if 2.0 in ns:
            p_ours = power_for(radio, 2.0, 300.0, fm, m)
            marks.append(Mark(2.0, 300.0, 63.0, "paper's router: 63 mW at 300 m", "paper"))
            marks.append(Mark(2.0, 300.0, p_ours, f"this radio: {p_ours:.3g} mW for F_M at 300 m", "ours"))
        files += plot_fig11(out / f"fig11-{m.name}", radio, ns, fm, fu, m, max(pts), marks, formats)
    files += plot_fig2(out / "fig2", radio, fig2_n, FIG2_PTS_MW, models, fm, fu,
                       [(95.2, 0.40), (84.0, 0.20)] if fig2_n == 2.7 else [], formats)
    return {"scenario": scn.name, "radio": radio_dict(radio),
            "F": {"F_M": fm, "F_U": fu, "source": f_label},
            "models": [{"name": m.name, "label": m.label, "R": m.R} for m in models],
            "table": rows, "files": [str(f) for f in files]}


def radio_line(r: RadioParams) -> str:
    return (f"Gt = Gr = {r.gt_dBi:g}/{r.gr_dBi:g} dBi, f = {r.freq_Hz / 1e9:.4g} GHz, L = {r.L:g}, "
            f"d0 = {r.d0_m:g} m, sigma = {r.sigma_dB:g} dB, Pmin = {r.pmin_dBm:g} dBm")


# --- Figures --------------------------------------------------------------------------------------

class Mark(NamedTuple):
    """A point on Fig. 11: a Table VI scenario (``kind`` scenario, with its expected region and, when
    known, the region the emulator observed), the paper's router (paper) or our power for it (ours)."""

    n: float
    d_m: float
    pt_mW: float
    label: str
    kind: str = "scenario"
    expected: str | None = None
    observed: str | None = None


def _save(fig: Any, stem: Path, formats: Sequence[str] = FORMATS) -> list[Path]:
    from analysis.style import save

    return save(fig, stem, formats)


def _wrap(text: str, width_in: float) -> str:
    """Wrap a title to the figure's width, never inside "n = 2.7" or "-70 dBm" (no-break spaces)."""
    import re

    nb = "\u00a0"
    text = re.sub(r"(\d) (dBm|dBi|dB|mW|GHz|m|%)", rf"\1{nb}\2", text.replace(" = ", f"{nb}={nb}"))
    return "\n".join(textwrap.wrap(text, int(width_in * 15), break_on_hyphens=False))


def plot_fig2(stem: Path, radio: RadioParams, n: float, pts_mW: Sequence[float], models: Sequence[LossModel],
              fm: float, fu: float, paper_points: Sequence[tuple[float, float]] = (),
              formats: Sequence[str] = FORMATS, width: str | float = "column") -> list[Path]:
    """Fig. 2: drop probability against distance for several Pt (solid eq5, dashed retry).

    The legend sits above the axes (never on the low-power curves), F_M and F_U are legend entries
    too, so a high F cannot be hidden under it."""
    return _save(fig2_figure(radio, n, pts_mW, models, fm, fu, paper_points, width), stem, formats)


def fig2_figure(radio: RadioParams, n: float, pts_mW: Sequence[float], models: Sequence[LossModel],
                fm: float, fu: float, paper_points: Sequence[tuple[float, float]] = (),
                width: str | float = "column"):
    from analysis import style

    w = style.width_in(width)
    fig, ax = style.subplots(width=w, height_in=w * (1.05 if w < 5 else 0.6))
    d_95 = distance_for(radio, n, max(pts_mW), 0.95, models[0])  # NaN: 95 % lost at d0 already
    d_hi = max(d_95, 10.0) if math.isfinite(d_95) else 10.0
    d = np.linspace(radio.d0_m, d_hi, 400)
    styles = {"eq5": "-", "retry": "--"}
    colors = [f"C{i}" for i in range(10)]
    for i, pt in enumerate(pts_mW):
        for m in models:
            curve = [loss_at(radio, n, pt, x, m) for x in d]
            line, = ax.plot(d, np.asarray(curve) * 100, styles[m.name], color=colors[i % len(colors)], lw=1.1,
                            label=f"Pt = {pt:g} mW" if m is models[0] else f"_Pt = {pt:g} mW, {m.name}")
            if m is not models[0]:
                line.set_gid(style.COMBINED_GID)
    for m in models:
        ax.plot([], [], styles[m.name], color="k", label=m.label)
    for f, lab, ls in ((fm, "F_M", "-."), (fu, "F_U", ":")):
        ax.axhline(f * 100, color="0.35", ls=ls, lw=0.9, label=f"{lab} = {f * 100:.3g} %")
    if paper_points:
        xs, ys = zip(*paper_points, strict=True)
        ax.plot(xs, np.asarray(ys) * 100, "kx", ms=6, mew=1.2,
                label="paper: " + ", ".join(f"{py * 100:g} % at {px:g} m" for px, py in paper_points))
    ax.set_xlabel("distance d (m)")
    ax.set_ylabel("probability of dropping a packet (%)")
    ax.set_ylim(0, 100)
    ax.set_xlim(0, d_hi)
    # two legends, both off the data: the powers (colours) above, the line styles and marks below
    handles, labels = ax.get_legend_handles_labels()
    k = len(pts_mW)
    style.legend_above(ax, handles=handles[:k], labels=labels[:k])
    fig.legend(handles[k:], labels[k:], loc="outside lower center",
               ncols=style.columns_that_fit(labels[k:], w - 0.1))
    fig.suptitle(_wrap(f"Fig. 2: n = {n:g}, sigma = {radio.sigma_dB:g} dB, Pmin = {radio.pmin_dBm:g} dBm, "
                       f"G = {radio.gt_dBi:g}/{radio.gr_dBi:g} dBi, f = {radio.freq_Hz / 1e9:.4g} GHz, "
                       f"L = {radio.L:g}", w), x=0.01, ha="left")
    return fig


def plot_fig11(stem: Path, radio: RadioParams, ns: Sequence[float], fm: float, fu: float, model: LossModel,
               pt_max_mW: float = 100.0, marks: Sequence[Mark | tuple] = (),
               formats: Sequence[str] = FORMATS, width: str | float = "page") -> list[Path]:
    """Fig. 11: Pt against d for each n with the acceptable / marginal / unacceptable regions.

    ``marks``: points drawn on the chart of their n (`Mark`, or (n, d_m, pt_mW, label) tuples)."""
    return _save(fig11_figure(radio, ns, fm, fu, model, pt_max_mW, marks, width), stem, formats)


def _mw_to_dbm(mw: Any) -> Any:
    # 0 mW is -inf dBm: floored below the smallest power a chart takes (1e-6 mW, teleop charts), so
    # the right axis never collapses to one value
    return 10.0 * np.log10(np.maximum(mw, 1e-9))


def _dbm_to_mw(dbm: Any) -> Any:
    return 10.0 ** (np.asarray(dbm) / 10.0)


def dbm_ticks(pt_max_mW: float, min_gap: float = 0.085) -> list[float]:
    """Whole-dBm ticks for a 0..pt_max (mW) axis, at least ``min_gap`` of the axis apart."""
    top = math.floor(10 * math.log10(pt_max_mW))
    out: list[float] = []
    for dbm in range(top, top - 40, -1):
        mw = 10 ** (dbm / 10)
        if mw < 0.04 * pt_max_mW:
            break
        if not out or 10 ** (out[-1] / 10) - mw >= min_gap * pt_max_mW:
            out.append(float(dbm))
    return sorted(out)


def _band_spot(d: np.ndarray, lo: np.ndarray, hi: np.ndarray, x0: float, x1: float, y_top: float,
               avoid: Sequence[tuple[float, float]] = ()) -> tuple[float, float] | None:
    """A place for a region's letter: where the band between ``lo`` and ``hi`` is tallest within the
    x-range fraction [x0, x1], away from the points in ``avoid`` (data coordinates)."""
    n = len(d)
    best, where = 0.0, None
    for k in range(int(x0 * (n - 1)), int(x1 * (n - 1)) + 1):
        h = hi[k] - lo[k]
        if h <= 0.12 * y_top:  # too thin for a letter
            continue
        x, y = float(d[k]), float((lo[k] + hi[k]) / 2)
        if any(abs(x - ax) < 0.12 * d[-1] and abs(y - ay) < 0.15 * y_top for ax, ay in avoid):
            continue
        if h > best:
            best, where = h, (x, y)
    return where


_LETTERS = {"acceptable": "A", "marginal": "M", "unacceptable": "U"}
_LETTER_COLORS = {"acceptable": "darkgreen", "marginal": "#8a6d00", "unacceptable": "darkred"}


@dataclass(frozen=True)
class _Grid:
    """Where Fig. 11's charts go. A page-wide figure has three charts a row and the legend in the
    free slot of the last row; a column-wide one two a row, an odd last chart centred, and the
    legend below: never an empty panel, never a legend on a chart."""

    cols: int
    rows: int
    spare: int  # empty slots of the last row
    in_slot: bool  # the legend takes the last row's free slot (page width)

    @classmethod
    def for_width(cls, w: float, n_charts: int) -> _Grid:
        cols = min(3 if w > 5 else 2, n_charts)
        rows = math.ceil(n_charts / cols)
        spare = rows * cols - n_charts
        return cls(cols, rows, spare, w > 5 and spare > 0)

    def height_in(self, w: float, n_legend: int = 12) -> float:
        legend_h = 0.0 if self.in_slot else math.ceil(n_legend / (1 if w < 5 else 2)) * 0.15 + 0.1
        return self.rows * ((w / self.cols) * (0.8 if w > 5 else 0.85) + 0.35) + 0.55 + legend_h

    def centred(self, k: int) -> bool:
        """Chart ``k`` sits in a centred last row (column width, odd count)."""
        return self.spare > 0 and not self.in_slot and k >= (self.rows - 1) * self.cols


def _fig11_axes(fig: Any, grid: _Grid, n_charts: int) -> tuple[Any, list[Any]]:
    """The grid spec and one axes per chart, each two half-columns wide."""
    gs = fig.add_gridspec(grid.rows, 2 * grid.cols)
    # a centred last row gets a grid of its own: sharing the upper rows' columns, its margins
    # would squeeze the charts above it to nothing
    last = gs[grid.rows - 1, :].subgridspec(1, 2 * grid.cols) if grid.spare and not grid.in_slot else None
    flat = []
    for k in range(n_charts):
        r, c = divmod(k, grid.cols)
        if last is not None and r == grid.rows - 1:
            flat.append(fig.add_subplot(last[0, 2 * c + grid.spare:2 * c + grid.spare + 2]))
        else:
            flat.append(fig.add_subplot(gs[r, 2 * c:2 * c + 2]))
    return gs, flat


def _fig11_regions(ax: Any, radio: RadioParams, n: float, fm: float, fu: float, model: LossModel,
                   pt_max_mW: float) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Shade the three regions of one chart and draw their borders. Returns the distance grid and
    each region's (lower, upper) power edge on it."""
    from analysis import style

    rc = style.REGION_COLORS
    d_fu = distance_for(radio, n, pt_max_mW, fu, model)  # NaN: even at d0 the loss is above F_U
    d_top = (d_fu if math.isfinite(d_fu) else radio.d0_m) * 1.15  # then the chart is all unacceptable
    d = np.linspace(0.0, d_top, 300)
    p_m = np.array([power_for(radio, n, x, fm, model) for x in d])
    p_u = np.array([power_for(radio, n, x, fu, model) for x in d])
    top = np.full_like(d, pt_max_mW)
    lo_m, lo_u = np.minimum(p_m, top), np.minimum(p_u, top)
    ax.fill_between(d, lo_m, top, color=rc["acceptable"], alpha=0.22, lw=0, label="acceptable: loss ≤ F_M")
    ax.fill_between(d, lo_u, lo_m, color=rc["marginal"], alpha=0.30, lw=0, label="marginal: F_M < loss ≤ F_U")
    ax.fill_between(d, 0, lo_u, color=rc["unacceptable"], alpha=0.20, lw=0, label="unacceptable: loss > F_U")
    ax.plot(d, p_m, color=rc["acceptable"], lw=1.3, label=f"loss = F_M = {fm * 100:.3g} %")
    ax.plot(d, p_u, color=rc["unacceptable"], lw=1.3, label=f"loss = F_U = {fu * 100:.3g} %")
    return d, {"acceptable": (lo_m, top), "marginal": (lo_u, lo_m), "unacceptable": (np.zeros_like(d), lo_u)}


#: the x-range fraction of a chart in which each region's letter is looked for
_LETTER_SPANS = {"acceptable": (0.03, 0.45), "marginal": (0.1, 0.9), "unacceptable": (0.55, 0.97)}


def _fig11_letters(ax: Any, d: np.ndarray, bands: dict[str, tuple[np.ndarray, np.ndarray]], pt_max_mW: float,
                   avoid: Sequence[tuple[float, float]]) -> None:
    """A, M, U in the tallest part of their band, away from the chart's points."""
    spots = {region: _band_spot(d, lo, hi, *_LETTER_SPANS[region], pt_max_mW, avoid)
             for region, (lo, hi) in bands.items()}
    for region, spot in spots.items():
        if spot is not None:
            ax.text(*spot, _LETTERS[region], ha="center", va="center", fontsize=9, weight="bold",
                    color=_LETTER_COLORS[region])


def _fig11_point(ax: Any, mk: Mark, pts: Sequence[Mark], radio: RadioParams, model: LossModel, fm: float,
                 fu: float) -> None:
    """One mark: the paper's router (star), our power for it (diamond) or a Table VI point, coloured by
    its expected region and shaped by whether the emulator (or the chart) agrees, with its name."""
    from analysis import style

    rc = style.REGION_COLORS
    if mk.kind == "paper":
        ax.plot(mk.d_m, mk.pt_mW, "k*", ms=7, label=mk.label)
        return
    if mk.kind == "ours":
        ax.plot(mk.d_m, mk.pt_mW, "D", color="k", mfc="white", ms=4.5, mew=1.0, label=mk.label)
        return
    seen = mk.observed or region_of(loss_at(radio, mk.n, mk.pt_mW, mk.d_m, model), fm, fu)
    how = "emulator" if mk.observed else "chart"
    exp = mk.expected or seen
    agree = seen == exp
    ax.plot(mk.d_m, mk.pt_mW, "o" if agree else "X", color=rc[exp], mec="k", mew=0.6,
            ms=5 if agree else 6.5,
            label=f"Table VI point, expected {exp}:\n{how} {'agrees' if agree else 'says ' + seen}")
    # neighbours at one power alternate above / below, so their names never touch
    k_same = sorted(m2.d_m for m2 in pts if m2.n == mk.n and m2.pt_mW == mk.pt_mW).index(mk.d_m)
    ax.annotate(mk.label, (mk.d_m, mk.pt_mW), textcoords="offset points",
                xytext=(0, 4.5 if k_same % 2 == 0 else -4.5), ha="center",
                va="bottom" if k_same % 2 == 0 else "top", fontsize=7)


def _fig11_frame(ax: Any, n: float, k: int, grid: _Grid, d_top: float, pt_max_mW: float) -> None:
    """Limits, title and axis names of chart ``k``. Every chart shares 0..Pt_max: mW ticks on the
    left of each row, dBm ticks right of every chart (so all gaps are equal), the axis names once
    per grid row / column."""
    ax.set_xlim(0, d_top)
    ax.set_ylim(0, pt_max_mW)
    ax.set_title(f"n = {n:g}")
    ax.set_xlabel("distance d (m)")
    ax.grid(False)
    centred = grid.centred(k)
    if k % grid.cols == 0 or centred:
        ax.set_ylabel("Pt (mW)")
    else:
        ax.tick_params(labelleft=False)
    sec = ax.secondary_yaxis("right", functions=(_mw_to_dbm, _dbm_to_mw))
    sec.set_yticks(dbm_ticks(pt_max_mW))
    if k % grid.cols == grid.cols - 1 or centred:
        sec.set_ylabel("Pt (dBm)")


def _fig11_legend(fig: Any, gs: Any, flat: Sequence[Any], grid: _Grid, w: float) -> None:
    """One legend for every chart: in the last row's free slot (page) or below the charts (column)."""
    from matplotlib.lines import Line2D

    from analysis import style

    handles, labels = style.unique_handles(flat)
    # the legend explains the letters too (they are text, drawn in the bands)
    handles.append(Line2D([], [], ls="none"))
    labels.append("A / M / U: the region at that (d, Pt)")
    if grid.in_slot:
        slot = fig.add_subplot(gs[grid.rows - 1, 2 * (grid.cols - grid.spare):])
        style.legend_panel(slot, handles, labels, handlelength=1.6)
    else:
        fig.legend(handles, labels, loc="outside lower center", ncols=style.columns_that_fit(labels, w - 0.1),
                   handlelength=1.6)


def fig11_figure(radio: RadioParams, ns: Sequence[float], fm: float, fu: float, model: LossModel,
                 pt_max_mW: float = 100.0, marks: Sequence[Mark | tuple] = (), width: str | float = "page"):
    from analysis import style

    w = style.width_in(width)
    pts: list[Mark] = [m if isinstance(m, Mark) else Mark(*m) for m in marks]
    grid = _Grid.for_width(w, len(ns))
    fig = style.figure(w, height_in=grid.height_in(w))
    gs, flat = _fig11_axes(fig, grid, len(ns))
    for k, (ax, n) in enumerate(zip(flat, ns, strict=False)):
        d, bands = _fig11_regions(ax, radio, n, fm, fu, model, pt_max_mW)
        _fig11_letters(ax, d, bands, pt_max_mW, [(mk.d_m, mk.pt_mW) for mk in pts if mk.n == n])
        for mk in pts:
            if mk.n == n and mk.d_m <= d[-1]:
                _fig11_point(ax, mk, pts, radio, model, fm, fu)
        _fig11_frame(ax, n, k, grid, float(d[-1]), pt_max_mW)
    _fig11_legend(fig, gs, flat, grid, w)
    fig.suptitle(_wrap(f"Performance charts (Fig. 11): {model.label}; sigma = {radio.sigma_dB:g} dB, "
                       f"Pmin = {radio.pmin_dBm:g} dBm", w), x=0.01, ha="left")
    return fig
