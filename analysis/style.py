"""One figure style for every chart the project draws (runs, sweeps, Fig. 2, Fig. 11, thresholds, fits).

What it fixes, and why:

* **Sizes for print.** A figure is drawn at the width it will be printed at: `COLUMN_IN` (3.5 in,
  one column of a two-column paper) or `PAGE_IN` (7 in, the full text width). Text is 7-8 pt *at
  that size* (`MIN_FONT_PT` is the floor), so nothing has to be scaled down to fit and become
  unreadable.
* **Files.** PNG at 300 dpi (`PNG_DPI`), PDF with TrueType fonts embedded as text (``pdf.fonttype``
  42) and SVG with text kept as ``<text>`` (``svg.fonttype`` none), so a figure can be edited and
  searched. The format follows the file's suffix (`save`). No creation date is written, so the
  same data gives the same PDF and SVG bytes.
* **Ticks.** Log axes label 20, 60, 200 as plain numbers (``axes.formatter.min_exponent``), not
  "2×10¹"; only beyond 10^±4 do powers of ten appear.
* **Legends off the data.** `legend_above` puts an axes' legend in a row above it, `legend_panel`
  turns a spare subplot into the legend; both outside every data area. Every drawn element carries
  a label that a legend shows; `unlabelled_artists` finds the ones that do not (used by the tests).

`pyplot()` is the one way into matplotlib (Agg backend, files only, style applied); callers that
still use ``analysis.plots._pyplot`` get the same.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

COLUMN_IN = 3.5
PAGE_IN = 7.0
WIDTHS = {"column": COLUMN_IN, "page": PAGE_IN}
PNG_DPI = 300
MIN_FONT_PT = 7.0
FORMATS = ("png", "pdf", "svg")
SUFFIXES = tuple(f".{f}" for f in FORMATS)

#: colours with a meaning, the same in every figure
REGION_COLORS = {"acceptable": "#2ca02c", "marginal": "#e6ab02", "unacceptable": "#d62728"}
DIRECTION_COLORS = {"m2s": "#1f77b4", "s2m": "#ff7f0e"}

RC: dict[str, Any] = {
    "font.family": "DejaVu Sans",
    "font.size": 8.0,
    "axes.titlesize": 8.0,
    "axes.labelsize": 8.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "legend.fontsize": 7.0,
    "legend.title_fontsize": 7.0,
    "figure.titlesize": 8.0,
    "lines.linewidth": 1.0,
    "lines.markersize": 4.0,
    "axes.linewidth": 0.6,
    "axes.grid": True,
    "grid.linewidth": 0.4,
    "grid.alpha": 0.4,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "xtick.major.size": 2.5,
    "ytick.major.size": 2.5,
    "xtick.minor.size": 1.5,
    "ytick.minor.size": 1.5,
    "legend.frameon": False,
    "legend.handlelength": 1.8,
    "legend.columnspacing": 1.2,
    "legend.borderaxespad": 0.2,
    "axes.formatter.min_exponent": 5,  # log ticks 20, 600, not 2×10¹
    "axes.formatter.limits": (-4, 5),
    "axes.formatter.use_mathtext": True,
    "savefig.dpi": PNG_DPI,
    "savefig.pad_inches": 0.03,
    "figure.dpi": 100,
    "svg.fonttype": "none",  # text stays text in SVG
    "svg.hashsalt": "teleop",  # stable element ids: the same figure gives the same file
    "pdf.fonttype": 42,  # TrueType, text selectable in the PDF
    "ps.fonttype": 42,
    "path.simplify": True,
}

_METADATA = {"png": {"Software": None}, "pdf": {"CreationDate": None, "Creator": None, "Producer": None},
             "svg": {"Date": None, "Creator": None}}


def apply() -> None:
    """Set the style on matplotlib's global rcParams (idempotent)."""
    import matplotlib

    rc: Any = matplotlib.rcParams  # typed keys in the stubs; RC is checked by matplotlib at run time
    rc.update(RC)


def pyplot():
    """matplotlib.pyplot on the Agg backend (files only, no display) with the style applied."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    apply()
    return plt


def width_in(width: str | float) -> float:
    """``"column"`` (3.5 in), ``"page"`` (7 in) or a number of inches."""
    if isinstance(width, str):
        if width not in WIDTHS:
            raise ValueError(f"width {width!r}: expected column, page or inches")
        return WIDTHS[width]
    return float(width)


def figure(width: str | float = "page", height_in: float | None = None, *, aspect: float = 0.62, **kw: Any):
    """A new figure ``width`` wide (constrained layout: labels and outside legends get their room)."""
    plt = pyplot()
    w = width_in(width)
    return plt.figure(figsize=(w, height_in if height_in is not None else w * aspect), layout="constrained", **kw)


def subplots(nrows: int = 1, ncols: int = 1, width: str | float = "page", height_in: float | None = None,
             *, aspect: float = 0.62, **kw: Any):
    plt = pyplot()
    w = width_in(width)
    return plt.subplots(nrows, ncols, figsize=(w, height_in if height_in is not None else w * aspect),
                        layout="constrained", **kw)


def format_of(path: Path) -> str:
    ext = path.suffix.lower().lstrip(".")
    if ext not in FORMATS:
        raise ValueError(f"{path}: expected a .png, .pdf or .svg file")
    return ext


def save(fig: Any, target: str | Path, formats: Sequence[str] | None = None, *, close: bool = True) -> list[Path]:
    """Write ``fig``: to ``target`` itself when it ends in .png/.pdf/.svg and no ``formats`` are given,
    else to ``target`` with each format's suffix (default `FORMATS`). Returns the paths written."""
    target = Path(target)
    if formats is None and target.suffix.lower() in SUFFIXES:
        paths = [target]
    else:
        paths = [target.with_suffix(f".{f}") for f in (formats or FORMATS)]
    for p in paths:
        ext = format_of(p)
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, format=ext, dpi=PNG_DPI, metadata=_METADATA[ext])
    if close:
        pyplot().close(fig)
    return paths


def legend_above(ax: Any, ncols: int | None = None, handles: Sequence[Any] | None = None,
                 labels: Sequence[str] | None = None, **kw: Any):
    """The axes' legend in rows just above its top edge: outside the data, next to what it explains.
    As many entries per row as fit the axes' width (estimated from the labels' lengths)."""
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    labels = list(labels or [])
    handles = list(handles)
    if ncols is None:
        ncols = columns_that_fit(labels, ax.figure.get_figwidth() * ax.get_position().width)
    return ax.legend(handles, labels, loc="lower left", bbox_to_anchor=(0.0, 1.0, 1.0, 0.1),
                     ncols=ncols, borderaxespad=0.15, handletextpad=0.5, **kw)


def label_width_in(label: str, pt: float | None = None) -> float:
    """A legend entry's width (handle + text), estimated: ~0.6 em per character."""
    import re

    import matplotlib

    pt = pt or float(matplotlib.rcParams["legend.fontsize"])
    plain = re.sub(r"\\mathdefault|\\[a-zA-Z]+|[{}$^_]", "", label)
    return (len(plain) * 0.6 * pt + 4.0 * pt) / 72.0


def columns_that_fit(labels: Sequence[str], avail_in: float) -> int:
    """The most legend columns (1..len) whose widest-entry-per-column layout fits ``avail_in``."""
    widths = [label_width_in(lab) for lab in labels]
    for n in range(len(widths), 1, -1):
        rows = [widths[i:i + n] for i in range(0, len(widths), n)]
        cols = [max(r[j] for r in rows if j < len(r)) for j in range(n)]
        if sum(cols) <= avail_in:
            return n
    return 1


def legend_panel(ax: Any, handles: Sequence[Any], labels: Sequence[str], **kw: Any):
    """Turn a spare subplot into a legend (Fig. 11's sixth panel): no empty panel, no legend on data."""
    ax.axis("off")
    return ax.legend(handles, labels, loc="center", borderaxespad=0.0, **kw)


def unique_handles(axes: Iterable[Any]) -> tuple[list[Any], list[str]]:
    """The legend handles of several axes, each label once (first handle wins)."""
    seen: dict[str, Any] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    return list(seen.values()), list(seen)


# --- checks (tests, and anyone changing a figure) -------------------------------------------------

def legend_labels(fig: Any) -> set[str]:
    out = set()
    for leg in itertools.chain(fig.legends, (ax.get_legend() for ax in fig.axes)):
        if leg is not None:
            out |= {t.get_text() for t in leg.get_texts()}
    return out


def data_artists(ax: Any) -> list[Any]:
    """What an axes draws as data: lines, collections (fills, scatters), patches (spans, bars)."""
    return [a for a in (*ax.lines, *ax.collections, *ax.patches) if a.get_visible()]


#: gid of an artist that a legend explains by two entries at once (Fig. 2: a dashed curve has the
#: colour of its "Pt = 30 mW" entry and the dash of its loss model's entry)
COMBINED_GID = "legend-by-colour-and-style"


def unlabelled_artists(fig: Any) -> list[Any]:
    """Drawn data elements whose label no legend of the figure shows."""
    shown = legend_labels(fig)
    return [a for ax in fig.axes for a in data_artists(ax)
            if a.get_label() not in shown and a.get_gid() != COMBINED_GID]


def texts(fig: Any) -> list[Any]:
    """Every visible, non-empty text the figure draws: titles, axis and tick labels, legends, notes."""
    fig.canvas.draw()
    cands: list[Any] = [*fig.texts]
    for name in ("_suptitle", "_supxlabel", "_supylabel"):
        if getattr(fig, name, None) is not None:
            cands.append(getattr(fig, name))
    for leg in fig.legends:
        cands += [*leg.get_texts(), leg.get_title()]
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is not None:
            cands += [*leg.get_texts(), leg.get_title()]
        cands += ax.texts
        if not ax.axison:
            continue
        cands += [ax.title, ax._left_title, ax._right_title]
        for axis in (ax.xaxis, ax.yaxis):
            cands += [axis.label, axis.get_offset_text()]
            for tick in axis._update_ticks():  # the ticks actually drawn (inside the view)
                cands += [tick.label1, tick.label2]
    seen: set[int] = set()
    out = []
    for t in cands:
        if id(t) not in seen and t.get_visible() and t.get_text().strip():
            seen.add(id(t))
            out.append(t)
    return out


# The checks below take ``among``: the figure's `texts`, gathered once for several checks (each
# gathering draws the whole figure, the slow part: ~0.7 s for a page of panels); default, now.

def small_texts(fig: Any, min_pt: float = MIN_FONT_PT, among: list[Any] | None = None) -> list[Any]:
    return [t for t in (texts(fig) if among is None else among) if t.get_fontsize() < min_pt - 1e-9]


def overlapping_texts(fig: Any, pad_px: float = 0.0, among: list[Any] | None = None) -> list[tuple[str, str]]:
    """Pairs of visible texts whose boxes overlap (tick labels of one axis with each other excluded:
    matplotlib spaces those itself)."""
    among = texts(fig) if among is None else among
    r = fig.canvas.get_renderer()  # the one the figure was last drawn with (by `texts`)
    items = []
    for t in among:
        bb = t.get_window_extent(renderer=r)
        if bb.width <= 0 or bb.height <= 0:
            continue
        items.append((t, bb.padded(pad_px) if pad_px else bb))
    bad = []
    for (a, ba), (b, bb) in itertools.combinations(items, 2):
        if ba.overlaps(bb):
            bad.append((a.get_text(), b.get_text()))
    return bad


def outside_figure(fig: Any, among: list[Any] | None = None) -> list[str]:
    """Texts that stick out of the figure canvas (cut off in the file)."""
    among = texts(fig) if among is None else among
    r = fig.canvas.get_renderer()
    W, H = fig.canvas.get_width_height()
    out = []
    for t in among:
        bb = t.get_window_extent(renderer=r)
        if bb.x0 < -1 or bb.y0 < -1 or bb.x1 > W + 1 or bb.y1 > H + 1:
            out.append(t.get_text())
    return out
