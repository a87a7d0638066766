"""`teleop sweep`: a grid over several --param, trials and first seed by name, numeric JSON and CSV,
Student-t intervals, the plot, the executor options of its siblings."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from conftest import assert_print_ready
from scipy.stats import t as student_t

from analysis import style
from analysis.sweep import TrialSpec, grid_points, parse_values, pm, run_spec
from teleop.cli import main

BASE = ["--duration", "0.5", "--set", "channel.model=bernoulli"]


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    args = ["sweep", "S3", *BASE, "--param", "channel.loss", "--values", "0,0.3", "--param", "channel.delay_s",
            "--values", "0,0.01", "--trials", "2", "--first-seed", "3", "--jobs", "2", "--out", str(out), "--json"]
    return out, args


def test_grid_json_is_numeric_and_each_row_is_its_trials(grid, capsys):
    out, args = grid
    assert main(args) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["trials"] == 2 and rep["first_seed"] == 3 and rep["points"] == 4
    assert rep["params"] == [{"key": "channel.loss", "values": [0, 0.3]},
                             {"key": "channel.delay_s", "values": [0, 0.01]}]
    points = [r["point"] for r in rep["rows"]]
    assert points == [{"channel.loss": 0, "channel.delay_s": 0}, {"channel.loss": 0, "channel.delay_s": 0.01},
                      {"channel.loss": 0.3, "channel.delay_s": 0}, {"channel.loss": 0.3, "channel.delay_s": 0.01}]
    row = rep["rows"][3]
    assert row["seeds"] == [3, 4]
    trials = [run_spec(TrialSpec("S3", ("channel.model=bernoulli", "duration_s=0.5", "channel.loss=0.3",
                                        "channel.delay_s=0.01"), s)) for s in (3, 4)]
    for name in ("ise_x", "mmo_F"):
        xs = np.array([tr["indices"][name] for tr in trials])
        s = row["indices"][name]
        assert s["mean"] == pytest.approx(xs.mean(), rel=1e-12) and s["n"] == 2
        half = student_t.ppf(0.975, 1) * xs.std(ddof=1) / math.sqrt(2)  # 12.7 sd/sqrt(2): few trials, wide
        assert s["ci"] == pytest.approx([xs.mean() - half, xs.mean() + half], rel=1e-9, abs=1e-12)
    assert row["loss"]["m2s"]["mean"] == pytest.approx(np.mean([tr["loss"]["m2s"] for tr in trials]))
    assert sum(row["regions"].values()) == 2
    saved = json.loads((out / "sweep.json").read_text())
    assert saved["rows"] == rep["rows"]


def test_grid_csv_has_numbers_and_the_plot_every_format(grid, capsys):
    out, args = grid
    if not (out / "sweep.csv").exists():
        assert main(args) == 0
        capsys.readouterr()
    with (out / "sweep.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 and rows[2]["channel.loss"] == "0.3" and rows[1]["channel.delay_s"] == "0.01"
    for r in rows:
        assert int(r["trials"]) == 2 and int(r["first_seed"]) == 3
        lo, m, hi = float(r["ise_x_ci_lo"]), float(r["ise_x_mean"]), float(r["ise_x_ci_hi"])
        assert lo <= m <= hi
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "sweep.pdf").read_bytes()[:5] == b"%PDF-"
    assert b"<text" in (out / "sweep.svg").read_bytes()


def test_sweep_plot_labels_everything_at_both_widths(grid, capsys):
    from analysis.sweep import plot_sweep

    out, _ = grid
    rep = json.loads((out / "sweep.json").read_text()) if (out / "sweep.json").exists() else None
    if rep is None:
        pytest.skip("needs the grid fixture's run")
    th = {n: (1.0, 2.0) for n in ("ise_x", "iae_x", "mmo_x", "ise_F", "iae_F", "mmo_F")}
    for width in ("column", "page"):
        fig = plot_sweep(rep["rows"], ["channel.loss", "channel.delay_s"], th, "a sweep", width=width)
        assert_print_ready(fig, width)
        labels = style.legend_labels(fig)
        assert {"channel.delay_s = 0", "channel.delay_s = 0.01", "lower threshold (Table III)",
                "upper threshold (Table III)"} <= labels
        style.pyplot().close(fig)


def test_markdown_is_mean_and_ci_half_width_without_exponents():
    assert pm({"mean": 530.4, "ci": [444.0, 616.0]}) == "530 ± 86"
    assert pm({"mean": 0.41302, "ci": [0.40942, 0.41662]}) == "0.4130 ± 0.0036"
    assert pm({"mean": 12345.6, "ci": [11000.0, 13691.2]}) == "12300 ± 1300"
    assert pm({"mean": 4.2, "ci": [None, None]}) == "4.20"
    assert "e" not in pm({"mean": 2.5e4, "ci": [1e4, 4e4]})


def test_values_keep_their_yaml_types_and_the_grid_its_order():
    assert parse_values("0, 0.1,phy,true,1e-3") == [0, 0.1, "phy", True, 0.001]
    assert grid_points([("a", [1, 2]), ("b", ["x", "y"])]) == [{"a": 1, "b": "x"}, {"a": 1, "b": "y"},
                                                              {"a": 2, "b": "x"}, {"a": 2, "b": "y"}]


def test_seeds_is_a_deprecated_alias_and_seed_is_refused(capsys):
    one = ["sweep", "S3", *BASE, "--param", "channel.loss", "--values", "0.2", "--jobs", "1", "--json"]
    assert main([*one, "--seeds", "2"]) == 0
    cap = capsys.readouterr()
    assert "--seeds N is deprecated, use --trials N" in cap.err
    old = json.loads(cap.out)
    assert main([*one, "--trials", "2"]) == 0
    new = json.loads(capsys.readouterr().out)
    assert old["rows"] == new["rows"] and new["rows"][0]["seeds"] == [1, 2]
    assert main([*one, "--seed", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--trials N and --first-seed S" in err[0]


@pytest.mark.parametrize("extra, needle", [
    (["--param", "channel.loss", "--values", "0", "--scheduler", "localhost"], "scheduler address"),
    (["--param", "channel.loss", "--values", "0", "--param", "channel.delay_s"], "one --values per --param"),
    (["--param", "channel.loss", "--values", "0", "--param", "channel.loss", "--values", "1"], "given twice"),
    (["--param", "channel.loss", "--values", "0", "--trials", "0"], "must be >= 1"),
    (["--param", "channel.loss", "--values", "2"], "channel.loss"),
])
def test_mistakes_are_one_line(extra, needle, capsys):
    assert main(["sweep", "S3", *BASE, *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
