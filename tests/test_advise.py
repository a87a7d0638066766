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


def test_advise_reads_the_radio_of_the_paper_preset_whatever_its_channel_model(capsys):
    # issue 27 item 12: the paper's own example on the paper preset (a bernoulli channel) was refused
    # as "model bernoulli does not read this setting"; advise reads the radio itself
    assert main(["advise", "paper", "--n", "2.7", "--distance", "95.2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["radio"]["n"] == out["results"][0]["n"] == 2.7
    eq5 = next(r for r in out["results"] if r["model"] == "eq5")
    paper = load_scenario("paper").channel.radio
    expect = advise(paper, 2.7, 0.2, 0.4, LossModel("eq5"), d_m=95.2)["min_pt_mW"]["marginal"]
    assert eq5["min_pt_mW"]["marginal"] == pytest.approx(expect)
    # the MAC's retry limit is read too (the retry model: p^R)
    assert main(["advise", "paper", "--distance", "95.2", "--set", "channel.mac.short_retry_limit=4", "--json"]) == 0
    retry = next(r for r in json.loads(capsys.readouterr().out)["results"] if r["model"] == "retry")
    assert "R = 4 transmissions" in retry["model_label"]


@pytest.mark.parametrize("argv", [
    ["charts", "paper", "--set", "channel.radio.sigma_dB=6", "--fm", "0.2", "--fu", "0.4", "--json"],
    ["fit", "POWER_CSV", "--base", "paper", "--d0", "2", "--json"],
    ["fit", "POWER_CSV", "--base", "paper", "--set", "channel.radio.pt_mW=60", "--json"],
])
def test_the_commands_that_read_only_the_radio_take_its_settings_on_any_model(argv, tmp_path, capsys):
    csv = tmp_path / "survey.csv"
    csv.write_text("d_m,rx_dBm\n10,-50\n20,-58.5\n40,-66\n80,-75.2\n")
    argv = [str(csv) if a == "POWER_CSV" else a for a in argv]
    if argv[0] == "charts":
        argv += ["--out", str(tmp_path / "charts")]
    assert main(argv) == 0, capsys.readouterr().err
    out = json.loads(capsys.readouterr().out)
    if argv[0] == "charts":
        assert out["radio"]["sigma_dB"] == 6.0
    else:
        assert "n" in out and out["points"] == 4


@pytest.mark.parametrize("cmd", [["advise", "paper", "--distance", "95"], ["charts", "paper", "--paper-f"]])
@pytest.mark.parametrize("setting", ["channel.loss=0.3", "plant.ks_N_per_m=3e4", "channel.model=phy"])
def test_a_setting_a_radio_command_does_not_read_is_refused_in_one_line(cmd, setting, tmp_path, capsys):
    extra = ["--out", str(tmp_path / "c")] if cmd[0] == "charts" else []
    assert main([*cmd, *extra, "--set", setting]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    key, value = setting.split("=")
    assert len(err) == 1 and f"{key} = " in err[0] and "not read by this command" in err[0], err
