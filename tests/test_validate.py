"""`teleop validate`: the predicted-vs-observed table (Section V)."""

from __future__ import annotations

import json

import pytest

from analysis.executors import SerialExecutor
from analysis.validate import markdown, validate, validation_rows
from teleop.cli import main
from testbed.indices import INDEX_NAMES
from testbed.scenario import load_scenario


def _summary(value: float, loss: float, region: str) -> dict:
    return {"indices": {n: value for n in INDEX_NAMES}, "loss": {"m2s": loss, "s2m": loss}, "region": region}


def test_rows_from_synthetic_summaries():
    loaded = [load_scenario("S1"), load_scenario("S2")]  # Eq. 5: 10.8 % (A) and 24.8 % (M) with F 20/40
    summaries = [_summary(0.1, 0.10, "acceptable"), _summary(0.3, 0.12, "acceptable"),
                 _summary(0.5, 0.25, "acceptable"), _summary(70.0, 0.25, "unacceptable")]
    rows = validation_rows(loaded, summaries, 2, 0.2, 0.4)
    s1, s2 = rows
    assert s1["predicted"] == "acceptable" and s1["observed"] == "acceptable" and s1["agree"]
    assert s1["observed_loss"] == pytest.approx(0.11)
    assert s1["indices"]["ise_x"] == pytest.approx(0.2)
    # S2: mean indices 35.25 everywhere -> ise_x under 60, iae_x over 10 -> unacceptable
    assert s2["predicted"] == "marginal" and s2["observed"] == "unacceptable" and not s2["agree"]
    assert s2["trial_regions"] == {"acceptable": 1, "marginal": 0, "unacceptable": 1}
    assert s2["table_vi"] == "marginal" and s2["agree_table_vi"] is False
    # with a higher F_M both are predicted acceptable
    assert validation_rows(loaded, summaries, 2, 0.3, 0.5)[1]["predicted"] == "acceptable"
    assert s1["host_limited"] == s2["host_limited"] == 0  # virtual-clock summaries have no verdict


def test_host_limited_wall_trials_are_counted_and_said(monkeypatch, capsys):
    """--clock wall: a trial whose verdict is the reference twin's (testbed/summary.py) is counted in
    its row and the printed result says how many there were."""
    import analysis.executors
    from testbed.twin import run_trial

    def wall(spec):  # a stand-in testbed: the twin's summary, the second seed host-limited
        res = run_trial(load_scenario(spec.scenario, spec.overrides), seed=spec.seed)
        return {**res.summary(), "verdict": {"source": "wall" if spec.seed == 1 else "reference"}}

    monkeypatch.setattr(analysis.executors, "run_spec_wall", wall)
    assert main(["validate", "--scenarios", "S5", "--trials", "2", "--duration", "1", "--fm", "0.2",
                 "--fu", "0.4", "--clock", "wall"]) == 0
    out = capsys.readouterr().out
    assert "host-limited: 1 of 2 trials judged on the reference twin for their packet fates" in out


def test_end_to_end_two_scenarios():
    res = validate(["S1", "S2"], [1], 0.2, 0.4, duration_s=2.0, executor=SerialExecutor())
    s1, s2 = res["rows"]
    assert (s1["predicted"], s2["predicted"]) == ("acceptable", "marginal")
    # the phy channel loses what Eq. 5 says (4000 packets: 5 sigma ~ 3.4 %)
    assert abs(s1["observed_loss"] - s1["predicted_loss"]) < 0.035
    assert abs(s2["observed_loss"] - s2["predicted_loss"]) < 0.035
    assert res["agreement"] == sum(r["agree"] for r in res["rows"])
    md = markdown(res)
    assert md.count("\n") == 3 and "| S2 | 2.3 | 30 | 100 | M | 24.8 | M |" in md


def test_cli_json(capsys):
    assert main(["validate", "--scenarios", "S5", "--trials", "1", "--duration", "1", "--jobs", "1",
                 "--fm", "0.2", "--fu", "0.4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rows"][0]["scenario"] == "S5" and out["clock"] == "virtual"
    assert set(out["rows"][0]) >= {"predicted", "observed", "observed_loss", "indices", "agree", "table_vi"}
    assert main(["validate", "--scenarios", "S9", "--json"]) == 2
    assert "no such scenario" in capsys.readouterr().err
