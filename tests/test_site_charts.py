"""The site's region charts (analysis/site_charts.py): the trial grid, the majority rule, the figure."""

from __future__ import annotations

import pytest

from analysis import site_charts as sc
from testbed.scenario import load_scenario


def test_specs_cover_every_condition_cell_and_seed():
    ds, pts = [20.0, 80.0], [10.0, 60.0, 100.0]
    specs = sc.specs("S3", ds, pts, 5.0, seed=4, trials=2)
    assert len(specs) == len(sc.CONDITIONS) * len(ds) * len(pts) * 2
    assert [s.seed for s in specs[:4]] == [4, 5, 4, 5]
    first = specs[0].overrides
    assert "channel.model=dcf" in first and "channel.radio.d_m=20" in first and "channel.radio.pt_mW=10" in first
    assert any("count: 10" in o for s in specs for o in s.overrides)
    assert any(o == "channel.fading.speed_mps=1" for s in specs for o in s.overrides)


def test_majority_and_ties_go_to_the_worse_region():
    assert sc.majority(["acceptable", "acceptable", "marginal"]) == "acceptable"
    assert sc.majority(["acceptable", "unacceptable"]) == "unacceptable"
    assert sc.majority(["acceptable", "marginal", "unacceptable"]) == "unacceptable"


def test_regions_are_read_back_in_spec_order():
    ds, pts = [20.0, 80.0], [10.0, 60.0]
    names = ["acceptable", "marginal", "unacceptable"]
    results = [{"region": names[i % 3]} for i in range(len(sc.CONDITIONS) * 4)]
    by = sc.regions(results, ds, pts, trials=1)
    assert list(by) == list(sc.CONDITIONS)
    assert by["dcf alone"] == [["acceptable", "marginal"], ["unacceptable", "acceptable"]]


def test_grid_reaches_past_the_paper_border_and_the_figure_draws(tmp_path):
    radio = load_scenario("S3").channel.radio
    ds, pts = sc.grid(radio)
    assert ds[0] == 20.0 and ds[-1] > 200 and pts[-1] == 100.0
    by = {name: [["acceptable"] * len(pts) for _ in ds] for name in sc.CONDITIONS}
    fig = sc.site_figure(radio, ds, pts, by, 0.2, 0.4, "test")
    assert len([ax for ax in fig.axes if ax.get_visible()]) == 1 + len(sc.CONDITIONS)
    fig.savefig(tmp_path / "x.png")
    import matplotlib.pyplot as plt

    plt.close(fig)


@pytest.mark.slow
def test_site_trials_run_end_to_end(tmp_path):
    scn = load_scenario("S3")
    rep = sc.write_site_charts("S3", scn, 0.2, 0.4, tmp_path, trial_s=1.0, trials=1, jobs=1)
    assert set(rep["regions"]) == set(sc.CONDITIONS)
    assert (tmp_path / "site.png").exists()
