"""`teleop advise`: round trips through Eq. 5 and the paper's 63 mW example."""

from __future__ import annotations

import json

import pytest

from analysis.advise import advise
from analysis.charts import LossModel, loss_at
from common.errors import ConfigError, TeleopError
from teleop.cli import main
from testbed.scenario import load_scenario

RADIO = load_scenario("table-vi").channel.radio  # Fig. 2: 2.4 GHz, 2 dBi, Pmin -70 dBm, sigma 4 dB
MODELS = (LossModel("eq5"), LossModel("retry", 2))


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
@pytest.mark.parametrize("n, d", [(2.0, 300.0), (2.7, 95.2), (3.3, 20.0)])
def test_min_power_at_a_distance_gives_exactly_f_there(model, n, d):
    a = advise(RADIO, n, 0.2, 0.4, model, d_m=d)
    p = a["min_pt_mW"]
    assert loss_at(RADIO, n, p["acceptable"], d, model) == pytest.approx(0.2, abs=1e-12)
    assert loss_at(RADIO, n, p["marginal"], d, model) == pytest.approx(0.4, abs=1e-12)
    assert p["marginal"] < p["acceptable"]
    # just above / below the minimum power: the region flips there
    assert advise(RADIO, n, 0.2, 0.4, model, d, p["acceptable"] * 1.001)["region"] == "acceptable"
    assert advise(RADIO, n, 0.2, 0.4, model, d, p["acceptable"] * 0.999)["region"] == "marginal"
    assert advise(RADIO, n, 0.2, 0.4, model, d, p["marginal"] * 0.999)["region"] == "unacceptable"


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_max_distance_at_a_power_gives_exactly_f_there(model):
    a = advise(RADIO, 2.3, 0.2, 0.4, model, pt_mW=60.0)
    for key, f in (("acceptable", 0.2), ("marginal", 0.4)):
        assert loss_at(RADIO, 2.3, 60.0, a["max_d_m"][key], model) == pytest.approx(f, abs=1e-12)
    # and the power the acceptable distance needs is the power we started from
    back = advise(RADIO, 2.3, 0.2, 0.4, model, d_m=a["max_d_m"]["acceptable"])
    assert back["min_pt_mW"]["acceptable"] == pytest.approx(60.0, rel=1e-12)


def test_the_papers_example_with_our_settings():
    # n = 2, 300 m, acceptable: the paper says 63 mW; Fig. 2's radio at 2.4 GHz needs 78.61 mW (Eq. 5)
    a = advise(RADIO, 2.0, 0.2, 0.4, MODELS[0], d_m=300.0)
    assert a["min_pt_mW"]["acceptable"] == pytest.approx(78.612, abs=1e-3)
    assert advise(RADIO, 2.0, 0.2, 0.4, MODELS[0], 300.0, 63.0)["region"] == "marginal"
    # with the paper preset (link constant fitted to the quoted numbers) 61.7 mW
    preset = load_scenario("paper").channel.radio
    a = advise(preset, 2.0, 0.2, 0.4, MODELS[0], d_m=300.0)
    assert a["min_pt_mW"]["acceptable"] == pytest.approx(61.70, abs=0.01)


def test_bad_requests():
    with pytest.raises(TeleopError):
        advise(RADIO, 2.0, 0.2, 0.4, MODELS[0])
    with pytest.raises(ConfigError):
        advise(RADIO, -1.0, 0.2, 0.4, MODELS[0], d_m=10.0)
    # the power 1e300 m needs is past a float: one line naming the input, not an OverflowError
    with pytest.raises(ConfigError, match="--distance.*out of range"):
        advise(RADIO, 2.3, 0.2, 0.4, MODELS[0], d_m=1e300)
    with pytest.raises(ConfigError, match="--distance/--pt-mw"):
        advise(RADIO, 0.01, 0.2, 0.4, MODELS[0], d_m=1e5, pt_mW=1e200)


def test_cli_json(capsys):
    assert main(["advise", "--n", "2", "--distance", "300", "--loss-model", "eq5", "--paper-f", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    r = out["results"][0]
    assert r["model"] == "eq5" and r["min_pt_mW"]["acceptable"] == pytest.approx(78.612, abs=1e-3)
    assert "paper" in out["F_source"]
    assert main(["advise", "--n", "2.7", "--pt-mw", "90", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["model"] for r in out["results"]] == ["eq5", "retry"]
    assert out["results"][0]["max_d_m"]["marginal"] == pytest.approx(87.865, abs=1e-3)
    assert main(["advise", "--n", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--distance" in err[0]
