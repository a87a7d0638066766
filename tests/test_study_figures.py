"""The study figures in the shared style (analysis/style.py): the index-vs-loss plots of
`teleop thresholds --out` (ramp, stepped and paper methods) and the `teleop fit --plot` figures,
each at 3.5 in and 7 in: no text under 7 pt, none overlapping or cut off, every drawn element in a
legend, the numbers that matter where a reader looks for them (issue 15)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from conftest import WIDTHS, assert_print_ready, png_dpi

from analysis import style
from analysis.executors import SerialExecutor
from analysis.fit import Measurements, fit_figure, fit_loss, fit_power, mean_band, synthetic_loss, synthetic_power
from analysis.threshold_plot import BAND_MAX_SHARE, indices_figure
from analysis.thresholds import Plan, analyse, binds_text, find_thresholds
from teleop.cli import main
from testbed.indices import INDEX_NAMES, Thresholds

TH = Thresholds()  # Table III
TH_LISTS = {n: list(TH.for_index(n)) for n in INDEX_NAMES}


def plain(text: str) -> str:
    return text.replace("\u00a0", " ").replace("\n", " ")


# --- index-vs-loss plots ---------------------------------------------------------------------------

def synthetic(x: np.ndarray, shift: float) -> dict[str, np.ndarray]:
    """Known crossings (as in test_thresholds): mmo_F passes its lower 10 at 0.5 + shift (F_M, binds),
    ise_x its upper 80 at 0.8 + shift (F_U, binds; mmo_F's upper 100 only at 0.95 + shift)."""
    c = {n: np.full_like(x, 0.5) for n in INDEX_NAMES}  # flat, inside every threshold, > 0 for a log axis
    c["ise_x"] = np.maximum(100.0 * (x - shift), 0.5)
    c["mmo_F"] = np.maximum(1.0, 10.0 + 200.0 * (x - shift - 0.5))
    return c


def stepped_result(shifts: tuple[float, ...]) -> dict:
    x = np.round(np.arange(0.0, 0.96, 0.05), 2)
    r = analyse("stepped", x, [synthetic(x, s) for s in shifts], TH)
    return {**r, "thresholds": TH_LISTS, "scenario": "S3", "settings": {"levels": list(x), "trial_s": 10.0}}


def f_lines(fig, key: str) -> list:
    return [ln for ax in fig.axes for ln in ax.lines if ln.get_label().startswith(f"{key}: mean")]


def bands(fig, key: str) -> list:
    return [p for ax in fig.axes for p in ax.patches if p.get_label().startswith(f"95 % CI of {key}")]


def span_x(patch) -> tuple[float, float]:
    """An axvspan's x range in data units (a Rectangle since matplotlib 3.9, a Polygon before)."""
    if hasattr(patch, "get_width"):
        return float(patch.get_x()), float(patch.get_x() + patch.get_width())
    xs = np.asarray(patch.get_xy())[:, 0]
    return float(np.min(xs)), float(np.max(xs))


@pytest.mark.parametrize("width", WIDTHS)
def test_indices_plot_names_every_line_and_every_threshold(width):
    r = stepped_result((0.0, 0.01, 0.02))
    fig = indices_figure(r, width)
    assert_print_ready(fig, width)
    labels = style.legend_labels(fig)
    assert {"each of the 3 trials", "mean over the 3 trials", "lower threshold (1st value in each title)",
            "upper threshold (2nd value)", "F_M: mean of the trials' crossings",
            "F_U: mean of the trials' crossings", "95 % CI of F_M", "95 % CI of F_U"} <= labels
    # every panel names its own thresholds, not ise_x's for all
    titles = {ax.get_title() for ax in fig.axes}
    for name in INDEX_NAMES:
        lo, hi = TH.for_index(name)
        assert any(t.endswith(f"{lo:g} / {hi:g}") for t in titles), (name, titles)
    # one legend for the figure, below the panels (off the data)
    assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in fig.axes)
    fig.canvas.draw()
    leg = fig.legends[0].get_window_extent()
    assert all(leg.y1 <= ax.get_window_extent().y0 for ax in fig.axes)
    # F_M = mean of 0.50, 0.51, 0.52 (mmo_F binds); F_U = mean of 0.80, 0.81, 0.82 (ise_x binds)
    assert all(ln.get_xdata()[0] == pytest.approx(51.0) for ln in f_lines(fig, "F_M"))
    assert all(ln.get_xdata()[0] == pytest.approx(81.0) for ln in f_lines(fig, "F_U"))
    lo, hi = r["F_M"]["ci"]
    for p in bands(fig, "F_M"):
        assert span_x(p) == pytest.approx((lo * 100, hi * 100))
    title = plain(fig._suptitle.get_text())
    assert "F_M = 51.0 %" in title and "binds mmo_F (3/3 trials)" in title and "binds ise_x (3/3 trials)" in title
    assert "None" not in title and "{" not in title
    style.pyplot().close(fig)


@pytest.mark.parametrize("width", WIDTHS)
def test_a_band_as_wide_as_the_axis_is_not_shaded_and_the_legend_says_so(width):
    r = stepped_result((0.0, 0.05))  # two trials: t(0.975, 1) = 12.7, F_M's interval spans most of the axis
    lo, hi = r["F_M"]["ci"]
    assert (hi - lo) > BAND_MAX_SHARE * 0.95
    fig = indices_figure(r, width)
    assert_print_ready(fig, width)
    assert not bands(fig, "F_M") and f_lines(fig, "F_M")
    assert "95 % CI of F_M: wider than half the axis, not shaded" in style.legend_labels(fig)
    assert f"[{lo * 100:.1f}, {hi * 100:.1f}]" in plain(fig._suptitle.get_text())  # the numbers stay in the title
    style.pyplot().close(fig)


def test_a_band_past_the_axis_is_clipped_to_it():
    r = stepped_result((0.0, 0.05))
    r["F_U"] = {**r["F_U"], "mean": 0.9, "ci": [0.85, 0.99]}  # beyond the last level (0.95)
    fig = indices_figure(r, "page")
    (band, *_) = bands(fig, "F_U")
    assert band.get_label() == "95 % CI of F_U, clipped to the axis"
    assert span_x(band) == pytest.approx((85.0, 95.0))
    assert fig.axes[0].get_xlim() == pytest.approx((0.0, 95.0))
    style.pyplot().close(fig)


def test_binds_text_has_no_python_reprs():
    f = {"binding_counts": {"iae_x": 3, "mmo_F": 7}, "per_trial": [0.1] * 10}
    assert binds_text(f) == "mmo_F (7/10 trials), iae_x (3/10)"
    assert binds_text({"binding_counts": {}, "trials": 2, "closest": {"index": "iae_x", "ratio": 0.616}}) == \
        "none (nearest iae_x, 62 % of its threshold)"
    assert binds_text({"binding_counts": {}, "per_trial": [None]}) == "none"


@pytest.fixture(scope="module")
def paper_runs():
    """The paper method through the twin: Table III (no crossing in 4 s) and a tight IAE_x lower
    threshold that the running IAE_x crosses (F_M) while no index reaches its upper one (F_U)."""
    out = {}
    for name, th in (("none", TH), ("mixed", Thresholds(iae_x_mms=(1.0, 1000.0)))):
        plan = Plan("S3", methods=("paper",), trials=2, trial_s=4.0, paper_max=0.5)
        res = find_thresholds(plan, th, SerialExecutor())
        out[name] = {**res["methods"]["paper"], "thresholds": res["thresholds"], "scenario": "S3"}
    return out


@pytest.mark.parametrize("width", WIDTHS)
def test_paper_method_plot_says_what_did_not_cross(paper_runs, width):
    fig = indices_figure(paper_runs["none"], width)
    assert_print_ready(fig, width)
    labels = style.legend_labels(fig)
    assert {"F_M: no trial crossed (no line)", "F_U: no trial crossed (no line)"} <= labels
    assert not f_lines(fig, "F_M") and not f_lines(fig, "F_U")
    title = plain(fig._suptitle.get_text())
    assert "paper method (Fig. 8), 2 trials, 4 s ramps to 50 %" in title
    assert "F_M > 50 %, binds none (nearest " in title and "None" not in title
    style.pyplot().close(fig)

    r = paper_runs["mixed"]
    assert r["F_M"]["binding"] == "iae_x" and r["F_U"]["mean"] is None
    fig = indices_figure(r, width)
    assert_print_ready(fig, width)
    assert "F_M: mean of the crossing trials" in style.legend_labels(fig)
    assert "F_U: no trial crossed (no line)" in style.legend_labels(fig)
    assert all(ln.get_xdata()[0] == pytest.approx(r["F_M"]["mean"] * 100) for ln in f_lines(fig, "F_M"))
    title = plain(fig._suptitle.get_text())
    lo, hi = r["F_M"]["ci"]
    assert f"F_M = {r['F_M']['mean'] * 100:.1f} % [{lo * 100:.1f}, {hi * 100:.1f}], binds iae_x (2/2 trials)" in title
    assert "F_U > 50 %, binds none" in title
    style.pyplot().close(fig)


def test_cli_out_writes_png_pdf_svg_and_prints_no_reprs(tmp_path, capsys):
    out = tmp_path / "th"
    assert main(["thresholds", "S3", "--method", "all", "--trials", "1", "--levels", "0,0.5", "--trial-s", "2",
                 "--ramp-s", "4", "--window", "2", "--jobs", "1", "--out", str(out), "--width", "column"]) == 0
    text = capsys.readouterr().out
    assert "binds: " in text and "{" not in text and "None" not in text
    for m in ("ramp", "stepped", "paper"):
        png, pdf, svg = (out / f"indices-{m}.{ext}" for ext in ("png", "pdf", "svg"))
        assert png_dpi(png.read_bytes()) == pytest.approx(300, abs=0.5)
        assert pdf.read_bytes()[:5] == b"%PDF-"
        s = svg.read_text()
        assert "<text" in s and "thresholds" not in s  # column width: the bare values in the titles
        assert "lower threshold (1st value in each title)" in s
        assert re.search(r'width="252(\.0+)?pt"', s)  # 3.5 in
    data = json.loads((out / "thresholds.json").read_text())
    assert sorted(p.rsplit("/", 1)[1] for p in data["files"] if "indices-paper" in p) == \
        ["indices-paper.pdf", "indices-paper.png", "indices-paper.svg"]


# --- fit plots -------------------------------------------------------------------------------------

TRUE = {"pr0_dBm": -16.5036, "n": 2.7, "sigma_dB": 4.0}


@pytest.fixture(scope="module")
def fits():
    rng = np.random.default_rng(3)
    d = rng.uniform(5.0, 200.0, 120)
    pw = Measurements("field-power.csv", "power", d, rx_dBm=synthetic_power(rng, d, TRUE["pr0_dBm"], 2.7, 4.0))
    dl = np.linspace(20.0, 160.0, 15)
    sent = np.full(dl.size, 500.0)
    lost = synthetic_loss(rng, dl, 500, TRUE["pr0_dBm"], 2.7, 4.0, -70.0).astype(float)
    ls = Measurements("field-loss.csv", "loss", dl, sent=sent, lost=lost)
    ls4 = Measurements("field-loss.csv", "loss", dl, sent=4 * sent, lost=4 * lost)
    return {"power": (pw, fit_power(pw)),
            "loss": (ls, fit_loss(ls, -70.0, pr0_dBm=TRUE["pr0_dBm"])),
            "loss-n": (ls, fit_loss(ls, -70.0, n=2.7)),
            "loss x4": (ls4, fit_loss(ls4, -70.0, pr0_dBm=TRUE["pr0_dBm"]))}


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("kind", ["power", "loss", "loss-n"])
def test_fit_plot_is_print_ready_with_a_band_for_the_mean_and_plain_ticks(fits, kind, width):
    m, fit = fits[kind]
    fig = fit_figure(m, fit, width)
    assert_print_ready(fig, width)
    ax = fig.axes[0]
    labels = style.legend_labels(fig)
    assert "95 % CI of the mean" in labels
    assert ({"fitted mean (Eq. 4)", "120 readings"} if kind == "power" else
            {"fitted mean (Eq. 5, probit)", "95 % binomial CI", "measured (15 distances)"}) <= labels
    fig.canvas.draw()
    ticks = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
    assert len(ticks) >= 3 and all(re.fullmatch(r"[0-9.]+", t) for t in ticks), ticks  # not 2×10¹
    assert not [t for t in ax.get_xticklabels(minor=True) if t.get_text()]
    title = plain(fig._suptitle.get_text())
    if kind == "loss":
        assert "Pr(d0) held at -16.5 dBm (not fitted)" in title and f"n = {fit['n']['estimate']:.4g} [" in title
    elif kind == "loss-n":
        assert "n held at 2.7 (not fitted)" in title and "held" not in title.replace("n held", "")
    else:
        assert "held" not in title and f"n = {fit['n']['estimate']:.4g} [" in title
    style.pyplot().close(fig)


def test_band_of_the_mean_power_is_t_s_over_root_n_at_the_data_centre(fits):
    m, fit = fits["power"]
    # OLS: at the mean of the regressor the fitted mean's variance is s^2 / N
    d_bar = fit["d0_m"] * 10 ** np.mean(np.log10(m.d_m / fit["d0_m"]))
    mean, lo, hi = mean_band(fit, np.array([d_bar, 5.0, 200.0]))
    s, n_pts = fit["sigma_dB"]["estimate"], m.d_m.size
    assert (hi[0] - lo[0]) / 2 == pytest.approx(fit["ols"]["t"] * s / np.sqrt(n_pts), rel=1e-9)
    assert hi[1] - lo[1] > hi[0] - lo[0] and hi[2] - lo[2] > hi[0] - lo[0]  # wider away from the centre
    assert np.all(lo < mean) and np.all(mean < hi)


def test_band_of_the_mean_loss_narrows_with_four_times_the_packets(fits):
    (_, f1), (_, f4) = fits["loss"], fits["loss x4"]
    d = np.array([60.0, 90.0, 120.0])
    mean1, lo1, hi1 = mean_band(f1, d)
    mean4, lo4, hi4 = mean_band(f4, d)
    assert mean4 == pytest.approx(mean1, abs=1e-6)  # the same ratios: the same curve
    assert np.all((lo1 < mean1) & (mean1 < hi1)) and np.all((lo1 >= 0) & (hi1 <= 1))
    # the Wald interval of eta halves; Phi is near-linear over it
    assert (hi4 - lo4) / (hi1 - lo1) == pytest.approx(np.full(3, 0.5), rel=0.02)


def test_fit_cli_plot_format_by_suffix(tmp_path, capsys):
    rng = np.random.default_rng(5)
    d = rng.uniform(5, 200, 60)
    rx = synthetic_power(rng, d, -20.0, 2.5, 3.0)
    p = tmp_path / "m.csv"
    p.write_text("d_m,rx_dBm\n" + "".join(f"{a:.4f},{b:.4f}\n" for a, b in zip(d, rx, strict=True)))
    for ext, magic in ((".pdf", b"%PDF-"), (".svg", b"<?xml"), (".png", b"\x89PNG")):
        out = tmp_path / f"fit{ext}"
        assert main(["fit", str(p), "--plot", str(out), "--width", "page", "--json"]) == 0
        assert out.read_bytes()[:5].startswith(magic[:5])
        capsys.readouterr()
    assert "<text" in (tmp_path / "fit.svg").read_text()
    assert png_dpi((tmp_path / "fit.png").read_bytes()) == pytest.approx(300, abs=0.5)
    assert main(["fit", str(p), "--plot", str(tmp_path / "fit.jpg")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--plot" in err and ".png, .pdf or .svg" in err and "\n" not in err
    assert not (tmp_path / "fit.jpg").exists()
