"""The shared figure style (analysis/style.py) and every figure drawn with it, at 3.5 in and 7 in:
file formats by suffix with text kept as text, no text under 7 pt, none overlapping or cut off,
every drawn element in a legend, and each defect of issue 15 (Fig. 2, Fig. 11, the sim plot)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import WIDTHS, assert_print_ready, png_dpi

from analysis import style
from analysis.chart_figures import Mark, fig2_figure, fig11_figure
from analysis.charts import FIG2_PTS_MW, loss_at, models_for, power_for, region_of
from analysis.plots import plot_run
from analysis.runs import load_run, window_edges, windowed_loss
from teleop.cmd_sim import write_outputs
from testbed.scenario import load_scenario
from testbed.twin import run_trial

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

DEFAULT_NS = (2.0, 2.3, 2.7, 3.0, 3.3)  # `teleop charts --n` default


def test_save_writes_the_format_of_the_suffix_with_text_as_text(tmp_path):
    fig, ax = style.subplots(width="column")
    ax.plot([1, 2, 3], [10, 60, 200], label="a curve")
    ax.set_yscale("log")
    style.legend_above(ax)
    paths = style.save(fig, tmp_path / "f", close=False)
    assert [p.suffix for p in paths] == [".png", ".pdf", ".svg"]
    png, pdf, svg = (p.read_bytes() for p in paths)
    assert png[:8] == PNG_MAGIC and png_dpi(png) == pytest.approx(300, abs=0.5)
    assert pdf[:5] == b"%PDF-"
    text = svg.decode()
    assert "<text" in text and "a curve" in text  # svg.fonttype none: real text, not glyph paths
    assert 'id="DejaVuSans' not in text
    assert style.save(fig, tmp_path / "one.svg", close=False) == [tmp_path / "one.svg"]
    # the same figure gives the same bytes (no dates in PDF / SVG)
    again = style.save(fig, tmp_path / "g", ("pdf", "svg"))
    assert again[0].read_bytes() == pdf and again[1].read_bytes() == svg
    with pytest.raises(ValueError, match="png, .pdf or .svg"):
        style.save(fig, tmp_path / "x.jpg", ("jpg",))


def test_log_ticks_are_plain_numbers():
    fig, ax = style.subplots(width="column")
    ax.plot([15, 800], [1, 2], label="x")
    ax.set_xscale("log")
    fig.canvas.draw()
    labels = [re.sub(r"\$|\\mathdefault|[{}]", "", t.get_text()) for t in ax.get_xticklabels(minor=True)
              if t.get_text()]
    assert labels and all(re.fullmatch(r"[0-9.]+", lab) for lab in labels), labels
    major = [re.sub(r"\$|\\mathdefault|[{}]", "", t.get_text()) for t in ax.get_xticklabels() if t.get_text()]
    assert "100" in major and not any("10^" in lab for lab in major), major
    style.pyplot().close(fig)


@pytest.fixture(scope="module")
def radio_scn():
    return load_scenario("table-vi")


@pytest.mark.parametrize("width", WIDTHS)
def test_fig2_legends_are_off_the_curves_and_name_f(radio_scn, width):
    radio = radio_scn.channel.radio
    fig = fig2_figure(radio, 2.7, FIG2_PTS_MW, models_for(radio_scn), 0.6, 0.9, [(95.2, 0.40), (84.0, 0.20)], width)
    assert_print_ready(fig, width)
    ax = fig.axes[0]
    labels = style.legend_labels(fig)
    assert {"F_M = 60 %", "F_U = 90 %"} <= labels  # a high F is a legend entry, never hidden
    # both legends lie outside the data area
    fig.canvas.draw()
    area = ax.get_window_extent()
    for leg in [ax.get_legend(), *fig.legends]:
        assert not leg.get_window_extent().overlaps(area)
    style.pyplot().close(fig)


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("model", ["eq5", "retry"])
def test_fig11_has_no_empty_panel_clear_marks_and_a_dbm_axis(radio_scn, width, model):
    radio = radio_scn.channel.radio
    m = models_for(radio_scn, model)[0]
    val = [load_scenario(f"S{i}") for i in range(1, 9)]
    marks = [Mark(s.channel.radio.n, s.channel.radio.d_m, s.channel.radio.pt_mW, s.name, "scenario",
                  s.expected_region) for s in val]
    p = power_for(radio, 2.0, 300.0, 0.2, m)
    marks += [Mark(2.0, 300.0, 63.0, "paper's router: 63 mW at 300 m", "paper"),
              Mark(2.0, 300.0, p, f"this radio: {p:.3g} mW for F_M at 300 m", "ours")]
    fig = fig11_figure(radio, DEFAULT_NS, 0.2, 0.4, m, 100.0, marks, width)
    assert_print_ready(fig, width)
    charts = [ax for ax in fig.axes if ax.get_title().startswith("n = ")]
    assert len(charts) == len(DEFAULT_NS)
    # every axes is a chart or the legend panel: no empty sixth panel
    assert all(ax in charts or (not ax.axison and ax.get_legend() is not None) for ax in fig.axes)
    assert len(fig.axes) - len(charts) == (1 if width == "page" else 0)
    for ax in charts:  # a dBm scale beside every chart, named at the right edge
        (sec,) = ax.child_axes
        assert [round(x) for x in sec.get_yticks()] == [8, 12, 14, 16, 17, 18, 19, 20]
    assert sum(ax.child_axes[0].get_ylabel() == "Pt (dBm)" for ax in charts) >= 1
    labels = style.legend_labels(fig)
    assert not any(lab == "ours" for lab in labels) and any(lab.startswith("this radio: ") for lab in labels)
    for ax in charts:
        assert {t.get_text() for t in ax.texts} >= {"A", "M", "U"}
        # the letters sit inside their own region
        n = float(ax.get_title().split("= ")[1])
        for t in ax.texts:
            if t.get_text() in ("A", "M", "U"):
                d, pt = t.get_position()
                want = {"A": "acceptable", "M": "marginal", "U": "unacceptable"}[t.get_text()]
                assert region_of(loss_at(radio, n, pt, d, m), 0.2, 0.4) == want
        # Table VI points are coloured by their expected region, shaped by agreement
        for line in ax.lines:
            if line.get_label().startswith("Table VI point"):
                exp = line.get_label().split("expected ")[1].split(":")[0]
                assert line.get_color() == style.REGION_COLORS[exp]
                assert (line.get_marker() == "o") == ("agrees" in line.get_label())
    style.pyplot().close(fig)


def test_windowed_loss_has_no_edge_artefacts():
    t = np.arange(0, 2.0, 0.001)
    edges = window_edges(2.0, 0.1)
    assert len(edges) == 21
    loss = windowed_loss(t, np.zeros_like(t, dtype=bool), edges)
    assert np.all(loss == 0)  # a zero-padded moving average shows 50 % at both ends here
    lost = (np.arange(len(t)) % 4 == 0)
    assert np.allclose(windowed_loss(t, lost, edges), 0.25)


@pytest.fixture(scope="module")
def sim_dirs(tmp_path_factory):
    out = {}
    for name, over in (("walk", ("duration_s=6",)), ("delay", ("duration_s=3", "channel.model=delay",
                                                                 "channel.delay_s=0.05"))):
        d = tmp_path_factory.mktemp(name)
        scn = load_scenario("walk-away" if name == "walk" else "defaults", list(over))
        write_outputs(run_trial(scn), d)
        out[name] = d
    return out


def test_sim_out_plot_has_error_panels_losses_channel_and_a_full_title(sim_dirs):
    d = sim_dirs["walk"]
    assert (d / "plot.png").read_bytes()[:8] == PNG_MAGIC
    assert png_dpi((d / "plot.png").read_bytes()) == pytest.approx(300, abs=0.5)
    rt = load_run(d)
    for width in WIDTHS:
        fig = plot_run(rt, width=width)
        assert_print_ready(fig, width)
        ylabels = [ax.get_ylabel() for ax in fig.axes]
        assert ylabels == ["position (mm)", "error (mm)", "force (N)", "error (N)", "loss (%)\nper 100 ms",
                           "power (dBm)", "d (m)"]
        labels = style.legend_labels(fig)
        assert {"$x_m - x_s$", "$F_m/H - F_s$", "master→slave", "slave→master", "Eq. 4 mean",
                "distance (scheduled)"} <= labels
        title = fig._suptitle.get_text().replace("\u00a0", " ").replace("\n", " ")
        for want in ("walk-away", "n = 2.7", "Pt = 90 mW", "d = 40→", "region", "ISE$_x$", "MMO$_F$"):
            assert want in title, (want, title)
        ax_err_f = fig.axes[3]
        y = ax_err_f.lines[0].get_ydata()
        assert np.allclose(y, rt.fm_N / rt.H - rt.fs_N)  # the force error is drawn, not hidden under F_s
        style.pyplot().close(fig)


def test_sim_loss_windows_match_the_summary_and_have_no_edge_spikes(sim_dirs):
    rt = load_run(sim_dirs["delay"])  # 50 ms delay, nothing lost: every window, first and last, 0 %
    for d in ("m2s", "s2m"):
        assert np.nanmax(rt.loss[d]) == 0.0
    walk = load_run(sim_dirs["walk"])
    for d in ("m2s", "s2m"):
        # windows of equal size: their mean is the run's loss (up to the packets still in flight)
        assert np.nanmean(walk.loss[d]) == pytest.approx(walk.summary["loss"][d], abs=0.003)
