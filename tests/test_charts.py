"""Eq. 5 inversions, Table V, the retry-loss formula, the figures and the `paper` preset.

Hand numbers (Fig. 2's radio: 2 dBi each, 2.4 GHz, L = 1, d0 = 1 m, Pmin = -70 dBm, sigma = 4 dB):

    distance where Eq. 5 gives 40 % (Pt = 90 mW, n = 2.7):
      Phi^-1(0.4) = -0.2533471   -> mean = -70 + 4 * 0.2533471          = -68.986612 dBm
      Pr(d0) = 19.542425 + 4 - 40.045997 (Friis at 1 m)                  = -16.503572 dBm
      27 log10 d = -16.503572 + 68.986612 = 52.483040 -> log10 d = 1.9438163 -> d = 87.865 m
    power for 20 % at 300 m (n = 2):
      Phi^-1(0.2) = -0.8416212   -> mean = -70 + 4 * 0.8416212          = -66.633515 dBm
      mean for 1 mW at 300 m: 0 + 4 - 40.045997 - 20 log10 300 (49.542425) = -85.588422 dBm
      Pt = -66.633515 + 85.588422 = 18.954907 dBm = 78.612 mW
    after two transmissions (p^2 = 0.4 -> p = 0.6324555, Phi^-1(p) = 0.3383640):
      mean = -70 - 4 * 0.3383640 = -71.353456 -> 27 log10 d = 54.849884 -> d = 107.517 m
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from analysis.chart_figures import write_charts
from analysis.charts import (
    LossModel,
    channel_mean_loss,
    distance_for,
    expected_transmissions,
    lookup_table,
    loss_at,
    region_of,
)
from analysis.paper import QUOTED, fit_constant, freq_for_constant, pair_implied, point_constant, predict
from common.errors import ConfigError
from netem.propagation import (
    distance_for_loss,
    drop_probability,
    margin_for_loss,
    mean_for_loss,
    mean_rx_dbm,
    pt_for_loss,
)
from teleop.cli import main
from testbed.scenario import load_scenario

RADIO = dict(gt_dBi=2.0, gr_dBi=2.0, freq_Hz=2.4e9, L=1.0, d0_m=1.0)
FIG2 = load_scenario("table-vi").channel.radio
EQ5, RETRY = LossModel("eq5"), LossModel("retry", 2)


def test_inverse_normal_margin():
    assert margin_for_loss(0.5, 4.0) == 0.0
    assert margin_for_loss(0.4, 4.0) == pytest.approx(4 * 0.2533471, abs=1e-6)
    assert mean_for_loss(0.2, -70.0, 4.0) == pytest.approx(-66.633515, abs=1e-6)
    assert margin_for_loss(0.3, 0.0) == 0.0
    with pytest.raises(ValueError):
        margin_for_loss(1.0, 4.0)


def test_distance_for_loss_by_hand():
    d = distance_for_loss(0.4, 90.0, n=2.7, pmin_dBm=-70.0, sigma_dB=4.0, **RADIO)
    assert d == pytest.approx(87.865, abs=2e-3)
    assert drop_probability(mean_rx_dbm(90.0, n=2.7, d_m=d, **RADIO), -70.0, 4.0) == pytest.approx(0.4, abs=1e-12)
    assert distance_for(FIG2, 2.7, 90.0, 0.4, RETRY) == pytest.approx(107.517, abs=2e-3)


def test_pt_for_loss_by_hand():
    pt = pt_for_loss(0.2, 300.0, n=2.0, pmin_dBm=-70.0, sigma_dB=4.0, **RADIO)
    assert pt == pytest.approx(78.612, abs=2e-3)
    assert 10 * math.log10(pt) == pytest.approx(18.954907, abs=1e-5)


def test_no_distance_has_so_little_loss_when_d0_already_loses_more():
    # 1e-9 mW: the mean at d0 is far below Pmin, Eq. 5 ~ 1 everywhere
    assert math.isnan(distance_for_loss(0.2, 1e-9, n=2.0, pmin_dBm=-70.0, sigma_dB=4.0, **RADIO))


def test_drop_probability_without_shadowing_takes_lists():
    out = drop_probability([-71.0, -69.0, -70.0], -70.0, 0.0)
    assert isinstance(out, np.ndarray) and list(out) == [1.0, 0.0, 1.0]
    assert drop_probability((-66.0,), -70.0, 4.0) == pytest.approx([0.158655], abs=1e-6)


def test_table_v_distances_give_exactly_f_m_and_f_u_by_direct_evaluation():
    rows = lookup_table(FIG2, (2.0, 2.7, 3.3), (10.0, 63.0, 90.0), 0.2, 0.4, (EQ5, RETRY))
    assert len(rows) == 18
    for r in rows:
        for d_key, f in (("d_M_m", 0.2), ("d_U_m", 0.4)):
            mean = mean_rx_dbm(r["pt_mW"], n=r["n"], d_m=r[d_key], **RADIO)
            p = float(drop_probability(mean, -70.0, 4.0))
            assert (p if r["model"] == "eq5" else p**2) == pytest.approx(f, abs=1e-12)
        assert r["d_M_m"] < r["d_U_m"]
    eq5_90 = next(r for r in rows if r["model"] == "eq5" and r["n"] == 2.7 and r["pt_mW"] == 90.0)
    assert (eq5_90["d_M_m"], eq5_90["d_U_m"]) == (pytest.approx(71.889, abs=1e-3), pytest.approx(87.865, abs=1e-3))


def test_retry_loss_is_p_to_the_R_in_the_retry_model():
    """The closed form against the `retry` channel model (idle medium, 100 packets/s: no queueing)."""
    from netem.channel_sim import run_channel
    from netem.link import Direction

    d = distance_for(FIG2, 2.7, 90.0, 0.4, EQ5)  # per-frame loss 40 %
    scn = load_scenario("table-vi", ["channel.model=retry", "channel.radio.n=2.7", "channel.radio.pt_mW=90",
                                     f"channel.radio.d_m={d!r}"])
    run = run_channel(scn.channel, scn.traffic, seed=3, duration_s=100.0, rate_hz=100.0)
    p, R = 0.4, 2
    sd = math.sqrt(p**R * (1 - p**R) / 10000)
    arr = run.fates.to_arrays()
    for direction in Direction:
        st = run.model.stats[direction]
        assert st.offered == 10000 and not st.lost.get("queue")
        assert abs(st.loss_ratio - p**R) < 4 * sd, st.loss_ratio
        att = arr["attempts"][arr["direction"] == int(direction)]
        # the ACK's own loss drives the retries: E[tx] = 1 + q, q = 1 - (1 - p)^2 = 0.64
        assert att.mean() == pytest.approx(expected_transmissions(p, R), abs=0.02)
    assert loss_at(FIG2, 2.7, 90.0, d, RETRY) == pytest.approx(0.16, abs=1e-12)


def test_regions():
    assert [region_of(x, 0.2, 0.4) for x in (0.0, 0.2, 0.3, 0.4, 0.41)] == \
        ["acceptable", "acceptable", "marginal", "marginal", "unacceptable"]


def test_channel_mean_loss_of_the_table_vi_scenarios():
    loss, kind = channel_mean_loss(load_scenario("S2"))
    assert loss == pytest.approx(0.248, abs=1e-3) and "Eq. 5" in kind
    loss_r, _ = channel_mean_loss(load_scenario("S2", ["channel.model=retry"]))
    assert loss_r == pytest.approx(loss**2, rel=1e-12)
    assert channel_mean_loss(load_scenario("bernoulli20"))[0] == pytest.approx(0.2)


def test_write_charts_files(tmp_path):
    rep = write_charts(load_scenario("table-vi"), 0.2, 0.4, "test", (2.0, 2.7), (30.0, 90.0), "both", 2.7, tmp_path)
    names = sorted(p.split("/")[-1] for p in rep["files"])
    assert names == sorted(["table-v.csv", "table-v.md", *(f"{f}.{ext}" for f in ("fig11-eq5", "fig11-retry", "fig2")
                                                          for ext in ("png", "pdf", "svg"))])
    assert (tmp_path / "fig2.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in (tmp_path / "fig11-eq5.svg").read_bytes()[:400]
    with (tmp_path / "table-v.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8 and set(rows[0]) == {"model", "n", "sigma_dB", "pt_mW", "F_M", "F_U", "d_M_m", "d_U_m"}
    md = (tmp_path / "table-v.md").read_text()
    assert "**71.9 / 87.9**" in md  # n = 2.7, 90 mW, Eq. 5: the paper's shaded cell


def test_paper_preset_is_the_least_squares_fit():
    fit = fit_constant(QUOTED, 4.0, EQ5)
    # K_i by hand: 34.894 (d_40), 35.780 (d_20), 34.916 (63 mW); weights (ln10/27)^2, (ln10/27)^2, (ln10/10)^2
    assert [p["K_i_dB"] for p in fit["points"]] == pytest.approx([34.8942, 35.7796, 34.9155], abs=1e-3)
    w_d, w_p = (math.log(10) / 27) ** 2, (math.log(10) / 10) ** 2
    assert fit["K_dB"] == pytest.approx((w_d * (34.8942 + 35.7796) + w_p * 34.9155) / (2 * w_d + w_p), abs=1e-3)
    preset = load_scenario("paper").channel.radio
    assert preset.freq_Hz == pytest.approx(freq_for_constant(fit["K_dB"], preset), rel=1e-6)
    assert predict(QUOTED[0], preset, EQ5) == pytest.approx(96.11, abs=0.01)
    assert predict(QUOTED[2], preset, EQ5) == pytest.approx(61.70, abs=0.01)
    # the K of a point reproduces that point exactly
    for q in QUOTED:
        # (phy: a model that reads the radio; the paper study itself runs Bernoulli loss)
        r = load_scenario("paper", ["channel.model=phy", "channel.schedule={}",
                                    f"channel.radio.freq_Hz={freq_for_constant(point_constant(q, 4, EQ5), preset)!r}"])
        assert predict(q, r.channel.radio, EQ5) == pytest.approx(q.value, rel=1e-9)


def test_the_d20_d40_pair_implies_another_sigma_or_n():
    pair = pair_implied(QUOTED[0], QUOTED[1], EQ5)
    # 27 log10(95.2/84.0) = 1.46766 dB against sigma (Phi^-1(0.4) - Phi^-1(0.2)) = 0.588274 sigma
    assert pair["spread_dB"] == pytest.approx(1.46766, abs=1e-4)
    assert pair["sigma_implied_dB"] == pytest.approx(1.46766 / 0.588274, abs=1e-3)
    assert pair["n_implied"] == pytest.approx(2.7 * 4 / (1.46766 / 0.588274), abs=1e-3)


def test_cli_charts_json_and_errors(tmp_path, capsys):
    assert main(["charts", "--n", "2,2.7", "--pt-mw", "30,90", "--fm", "0.25", "--fu", "0.5",
                 "--out", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["F"] == {"F_M": 0.25, "F_U": 0.5, "source": "given (--fm/--fu)"}
    assert len(out["table"]) == 8 and {m["name"] for m in out["models"]} == {"eq5", "retry"}
    for args, msg in ((["--fm", "0.2"], "give both --fm and --fu"),
                      (["--fm", "0.5", "--fu", "0.3"], "F_M must not exceed"),
                      (["--thresholds", str(tmp_path / "none.json")], "cannot read"),
                      (["--paper-f", "--fm", "0.1", "--fu", "0.2"], "only one of"),
                      (["--n", "2,x"], "--n")):
        assert main(["charts", "--out", str(tmp_path / "none-written"), *args]) == 2  # the first, now full, is refused
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and msg in err[0], err


def test_loss_model_rejects_bad_names():
    with pytest.raises(ConfigError):
        LossModel("bogus")
    with pytest.raises(ConfigError):
        EQ5.frame_target(1.0)


@pytest.mark.slow
def test_quick_paper_report(tmp_path, capsys):
    assert main(["paper", "--quick", "--out", str(tmp_path), "--json", "--jobs", "2"]) == 0
    nums = json.loads(capsys.readouterr().out)
    text = (tmp_path / "paper-report.md").read_text()
    assert "| 95.2 m | 87.9 m | 107.5 m | 96.1 m |" in text  # d_40%: paper, Eq. 5, retries, preset
    assert "| 63 mW | 78.6 mW | 40.9 mW | 61.7 mW |" in text
    assert nums["preset_fit"]["freq_Hz"] == pytest.approx(2.1262e9, rel=1e-4)
    assert [r["region_default"] for r in nums["regions"]] == [r["table_vi"] for r in nums["regions"]]
    for png in ("indices-ramp.png", "default/fig2.png", "default/fig11-eq5.png", "preset/fig11-eq5.png"):
        assert (tmp_path / "paper-figures" / png).read_bytes()[:4] == b"\x89PNG"
    # the paper's procedure (Fig. 8) at Table IV's 5 kHz, and the sensitivity study around it
    proc = nums["paper_procedure"]
    assert proc["headline"]["5kHz@0.5"]["rate_hz"] == 5000 and proc["headline"]["1kHz@0.5"]["rate_hz"] == 1000
    assert proc["headline"]["5kHz@0.5"]["F_M"]["no_crossing_up_to"] == 0.5
    assert "## 4. The paper's procedure at the paper's rate" in text
    assert "| `paper` scenario | 5 kHz (Table IV) | 0 -> 50 % |" in text
    assert "## 5. What it would take: a sensitivity study of this model" in text
    # 9. the paper's system among the others (quick: two combinations, both channels)
    assert "## 9. The paper's system among the others" in text and "| **pf/hold/every_tick** |" in text
    assert nums["schemes"]["complete"] == 4 and "teleop schemes S3 --method stepped" in nums["schemes"]["command"]
    assert (tmp_path / "paper-figures" / "schemes-thresholds.png").read_bytes()[:4] == b"\x89PNG"
    groups = {r["group"].split(" (")[0] for r in proc["rows"]}
    assert {"slave gain K", "master gain G", "operator cycles", "hand", "valve natural frequency",
            "valve damping ratio", "device, Eq. 2 hand", "packet rate"} <= groups
