"""`teleop schemes` (analysis/compare.py): every combination's thresholds on two channels.

Fast tests run a few combinations with short trials; the whole default comparison is in
`make bench` (bench/bench_compare.py) and the Dask cluster test is slow.
"""

from __future__ import annotations

import csv
import json

import pytest

from analysis.compare import (
    Combination,
    DcfPlan,
    all_combinations,
    bernoulli_unit,
    cell,
    csv_rows,
    dcf_unit,
    fmt_cell,
    parse_combinations,
    payload_for,
    run_comparison,
)
from analysis.executors import SerialExecutor
from analysis.thresholds import Plan
from common.control import ControlParams
from common.errors import ConfigError
from teleop.cli import main
from testbed.indices import Thresholds

TH = Thresholds()
#: short trials for every method: a ramp of 6 s in 2 s windows, 1.5 s per level and per paper trial
SHORT = ["--trials", "1", "--levels", "0,0.5,0.9", "--trial-s", "1.5", "--ramp-s", "6", "--window", "2",
         "--step", "1", "--jobs", "1"]
TWO = "pf/hold,wave/passive/deadband"


def test_every_combination_the_control_check_accepts_and_no_other():
    combos = all_combinations(ControlParams())
    labels = {c.label for c in combos}
    assert len(combos) >= 20
    assert {"pf/hold/every_tick", "wave/passive/deadband", "tdpa/kalman/every_tick", "4ch/zero/deadband"} <= labels
    assert "pf/passive/every_tick" not in labels and "wave/extrapolate/every_tick" not in labels
    # 4 loss handlings for pf, pp, tdpa, 4ch and 3 for wave, each with both send policies
    assert len(combos) == (4 * 4 + 3) * 2


def test_combinations_parse_and_mistakes_are_one_line():
    c = parse_combinations("pf/hold, wave/passive/deadband,pf/hold", ControlParams())
    assert [x.label for x in c] == ["pf/hold/every_tick", "wave/passive/deadband"]
    for text, msg in (("pf/passive", "does not take this loss handling"), ("bogus/hold", "no scheme 'bogus'"),
                      ("pf", "expected SCHEME/LOSS_HANDLING"), ("pf/hold/sometimes", "no send policy")):
        with pytest.raises(ConfigError, match=msg):
            parse_combinations(text, ControlParams())


def test_a_combination_gets_the_payload_its_fields_need():
    c = ControlParams()
    assert payload_for(Combination("pf", "hold"), c, 50) == 50  # 32 + 2 x 8 = 48 fit in S3's 50
    assert payload_for(Combination("tdpa", "hold"), c, 50) == 56  # three fields
    assert payload_for(Combination("4ch", "zero"), c, 50) == 56
    assert payload_for(Combination("4ch", "zero"), c, 64) == 64


def _schemes_json(capsys, *args: str) -> dict:
    assert main(["schemes", "S3", *args, "--json", "--quiet"]) == 0
    return json.loads(capsys.readouterr().out)


def _thresholds_json(capsys, overrides: list[str], *args: str) -> dict:
    sets = [x for o in overrides for x in ("--set", o)]
    assert main(["thresholds", "S3", *sets, "--method", "all", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


F_KEYS = ("mean", "sd", "ci", "per_trial", "censored", "binding", "binding_counts")


def test_every_combination_on_bernoulli_equals_teleop_thresholds_for_it_alone(capsys):
    out = _schemes_json(capsys, "--combinations", TWO, "--channels", "bernoulli", *SHORT)
    assert [c["label"] for c in out["combinations"]] == ["pf/hold/every_tick", "wave/passive/deadband"]
    for c in out["combinations"]:
        b = c["channels"]["bernoulli"]
        alone = _thresholds_json(capsys, b["overrides"], *SHORT)
        assert set(b["methods"]) == set(alone["methods"]) == {"ramp", "stepped", "paper"}
        for m, r in alone["methods"].items():
            for key in ("F_M", "F_U"):
                assert {k: b["methods"][m][key][k] for k in F_KEYS} == {k: r[key][k] for k in F_KEYS}, (c["label"], m)
            assert b["methods"][m]["curves"]["mmo_F"]["mean"] == r["curves"]["mmo_F"]["mean"]
        assert (b["F_M"], b["F_U"]) == (alone["F_M"], alone["F_U"])


@pytest.mark.slow
def test_all_38_combinations_on_bernoulli_equal_teleop_thresholds_for_each_alone(capsys):
    out = _schemes_json(capsys, "--channels", "bernoulli", *SHORT)
    assert len(out["combinations"]) == 38
    for c in out["combinations"]:
        b = c["channels"]["bernoulli"]
        alone = _thresholds_json(capsys, b["overrides"], *SHORT)
        for m, r in alone["methods"].items():
            for key in ("F_M", "F_U"):
                assert {k: b["methods"][m][key][k] for k in F_KEYS} == {k: r[key][k] for k in F_KEYS}, (c["label"], m)


def test_dcf_is_swept_in_distance_and_the_table_has_numbers(capsys, tmp_path):
    path = tmp_path / "cmp.csv"
    out = _schemes_json(capsys, "--combinations", "pf/hold", "--channels", "dcf", "--distances", "20,160",
                        "--dcf-trials", "1", "--trial-s", "1", "--jobs", "1", "--csv", str(path))
    d = out["combinations"][0]["channels"]["dcf"]["methods"]["dcf"]
    assert d["distance_m"] == [20.0, 160.0]
    assert d["settings"]["trials"] == 1
    # dcf at 1 kHz both ways queues a share of the frames even at 20 m; at 160 m Eq. 5 drops most
    assert 0.0 < d["measured_loss"][0] < d["measured_loss"][1]
    assert len(d["energy"]["produced_J"]) == 2
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["channel"], r["method"], r["unit"]) for r in rows] == [("dcf", "dcf", "m")]
    r = rows[0]
    for key in ("F_M", "F_U"):
        if r[f"{key}_status"] == "censored":
            assert r[f"{key}_value"] == ""  # never a number
        else:
            assert 20.0 <= float(r[f"{key}_value"]) <= 160.0


def _f(per_trial, x_max=0.9):
    vals = [x_max if v is None else v for v in per_trial]
    return {"mean": sum(vals) / len(vals), "ci": [0.1, 0.2], "per_trial": per_trial,
            "censored": sum(v is None for v in per_trial), "binding": "mmo_F", "at_start": 0}


def test_a_combination_that_crosses_nothing_is_censored_never_a_number():
    c = cell(_f([None, None]), 0.9)
    assert c["status"] == "censored" and c["value"] is None and c["lo"] is None
    assert fmt_cell(c) == "censored (none up to 90.0 %)"
    part = cell(_f([0.3, None]), 0.9)
    assert part["status"] == "partly_censored" and part["lower_bound"]
    assert fmt_cell(part).startswith(">= 60.0 %") and "1/2 censored" in fmt_cell(part)
    # the paper method: its mean is over the crossing trials, not a lower bound
    paper = cell({**_f([0.3, None]), "mean": 0.3, "no_crossing_up_to": 0.5}, 0.5)
    assert paper["status"] == "partly_censored" and not paper["lower_bound"]
    assert cell({**_f([None]), "mean": None, "no_crossing_up_to": 0.5})["status"] == "censored"


def _units(combos=("pf/hold", "pp/zero")):
    out = []
    for c in parse_combinations(",".join(combos), ControlParams()):
        ov = c.overrides(50)
        plan = Plan("S3", overrides=ov, methods=("stepped",), trials=1, levels=(0.0, 0.9), trial_s=1.0)
        out.append(bernoulli_unit(c, plan, TH))
        out.append(dcf_unit(c, DcfPlan("S3", overrides=ov, distances_m=(20.0, 160.0), trials=1, trial_s=0.5), TH))
    return out


class _Interrupted(SerialExecutor):
    """Ctrl-C after ``after`` trials."""

    def __init__(self, after: int) -> None:
        self.after = after

    def imap(self, fn, items):
        for k, r in enumerate(super().imap(fn, items)):
            if k == self.after:
                raise KeyboardInterrupt
            yield r


def test_progress_per_combination_and_ctrl_c_keeps_what_finished():
    seen = []
    units = _units()
    full = run_comparison(units, SerialExecutor(), TH, lambda *a: seen.append(a))
    assert [s[:2] for s in seen] == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert seen[0][3] == "pf/hold/every_tick (bernoulli)" and seen[-1][2] == pytest.approx(0.0, abs=1e-9)
    assert not full["interrupted"] and full["missing"] == []
    # 2 stepped + 2 dcf trials a combination: interrupted after 5, the first combination's two
    # units are in, the second's are missing, and what is kept is what the full run gave
    cut = run_comparison(units, _Interrupted(5), TH)
    assert cut["interrupted"] and cut["complete"] == 2
    assert cut["missing"] == ["pp/zero/every_tick (bernoulli)", "pp/zero/every_tick (dcf)"]
    assert cut["combinations"][0] == full["combinations"][0]
    assert cut["combinations"][1]["channels"] == {}
    assert [r["F_M"]["status"] for r in _rows(cut) if r["combination"].startswith("pp/")] == ["not run", "not run"]


def _rows(result):
    from analysis.compare import rows

    return rows(result)


def test_the_same_numbers_on_local_processes_as_here():
    from analysis.executors import LocalExecutor

    units = _units()
    a = run_comparison(units, SerialExecutor(), TH)
    b = run_comparison(units, LocalExecutor(2), TH)
    assert a["combinations"] == b["combinations"]
    assert csv_rows(a) == csv_rows(b)


def test_cli_refuses_setting_what_the_combinations_set(capsys):
    assert main(["schemes", "S3", "--set", "control.scheme=wave", "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--combinations" in err[0]
    assert main(["schemes", "S3", "--channels", "wifi", "--json"]) == 2
    assert "--channels" in capsys.readouterr().err


@pytest.mark.slow
def test_the_comparison_on_a_dask_cluster_equals_the_local_one_number_for_number():
    distributed = pytest.importorskip("dask.distributed")
    from analysis.executors import DaskExecutor

    units = _units(("pf/hold", "wave/passive/deadband", "tdpa/kalman"))
    local = run_comparison(units, SerialExecutor(), TH)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        seen = []
        remote = run_comparison(units, DaskExecutor(cluster.scheduler_address), TH, lambda *a: seen.append(a))
    assert remote["combinations"] == local["combinations"]
    assert csv_rows(remote) == csv_rows(local)
    assert sorted(s[0] for s in seen) == list(range(1, len(units) + 1))


def test_ctrl_c_on_the_command_keeps_what_finished_and_says_so(tmp_path):
    """A real Ctrl-C: SIGINT to the command's process group (its workers too, as a terminal does)
    once the first combination is reported done."""
    import os
    import signal
    import subprocess
    import sys

    out = tmp_path / "cmp"
    cmd = [sys.executable, "-m", "teleop", "schemes", "S3", "--combinations",
           "pf/hold,pf/zero,pf/kalman,pp/hold,pp/zero,wave/zero,wave/passive,4ch/hold", "--channels", "bernoulli",
           "--method", "stepped", "--trials", "2", "--levels", "0:0.9:0.1", "--trial-s", "4", "--jobs", "2",
           "--out", str(out)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert p.stderr is not None
        for line in p.stderr:
            if " done (" in line:
                os.killpg(p.pid, signal.SIGINT)
                break
        _out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert "interrupted: kept the" in err and "not run: " in err
    r = json.loads((out / "comparison.json").read_text())
    assert r["interrupted"] and 1 <= r["complete"] < r["units"] == 8
    assert len(r["missing"]) == r["units"] - r["complete"]
    kept = [c for c in r["combinations"] if c["channels"]]
    assert kept[0]["label"] == "pf/hold/every_tick" and "stepped" in kept[0]["channels"]["bernoulli"]["methods"]
    with (out / "comparison.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert sum(row["F_M_status"] == "not run" for row in rows) == len(r["missing"])


def _comparison_file(tmp_path):
    """Three combinations: one with a chartable F, one censored, one over at the first level."""
    def method(fm, fu):
        return {"trials": 2, "loss": [0.0, 0.5, 0.9], "F_M": fm, "F_U": fu}

    def combo(label, fm, fu):
        return {"label": label, "channels": {"bernoulli": {"headline_method": "stepped",
                                                           "methods": {"stepped": method(fm, fu)}}}}

    data = {"scenario": "S3", "channels": ["bernoulli"], "combinations": [
        combo("pf/hold/every_tick", _f([0.3, 0.3]), _f([0.6, 0.6])),
        combo("wave/zero/every_tick", _f([None, None]), _f([None, None])),
        combo("pp/hold/every_tick", {**_f([0.0, 0.0]), "at_start": 2}, _f([0.05, 0.05]))]}
    path = tmp_path / "comparison.json"
    path.write_text(json.dumps(data))
    return path


def test_charts_for_each_combination_or_a_chosen_one(capsys, tmp_path):
    path = _comparison_file(tmp_path)
    assert main(["charts", "--thresholds", str(path), "--n", "2", "--pt-mw", "10,60", "--loss-model", "eq5",
                 "--out", str(tmp_path / "ch"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)["combinations"]
    assert [r["combination"] for r in rep] == ["pf/hold/every_tick", "wave/zero/every_tick", "pp/hold/every_tick"]
    assert rep[0]["F"]["F_M"] == pytest.approx(0.3) and rep[0]["F"]["F_U"] == pytest.approx(0.6)
    assert (tmp_path / "ch" / "pf-hold-every_tick" / "table-v.md").exists()
    assert "censored (no crossing up to 90 %)" in rep[1]["skipped"] and "first level" in rep[2]["skipped"]
    assert not (tmp_path / "ch" / "wave-zero-every_tick").exists()
    assert main(["charts", "--thresholds", str(path), "--combination", "bogus/hold/every_tick",
                 "--out", str(tmp_path / "ch2")]) == 2
    assert "not in" in capsys.readouterr().err


def test_advise_says_which_combinations_are_acceptable_marginal_unacceptable(capsys, tmp_path):
    from analysis.charts import LossModel, distance_for

    path = _comparison_file(tmp_path)
    radio = load_radio_s()
    eq5 = LossModel("eq5")
    d = distance_for(radio, 2.3, 60.0, 0.4, eq5)  # loss 40 % there: pf marginal, pp unacceptable
    assert main(["advise", "--thresholds", str(path), "--n", "2.3", "--distance", f"{d!r}", "--pt-mw", "60",
                 "--loss-model", "eq5", "--json"]) == 0
    reg = json.loads(capsys.readouterr().out)["regions"]["eq5"]
    assert reg["loss"] == pytest.approx(0.4)
    assert reg["marginal"] == ["pf/hold/every_tick"] and reg["unacceptable"] == ["pp/hold/every_tick"]
    assert reg["acceptable"] == ["wave/zero/every_tick"]  # censored at 90 %: acceptable at least up to there


def load_radio_s():
    from testbed.scenario import load_radio

    return load_radio("table-vi", []).channel.radio


@pytest.mark.parametrize("width", ["column", "page"])
def test_the_figure_is_print_ready_and_marks_censored_and_binding(width):
    from conftest import assert_print_ready

    from analysis import style
    from analysis.compare_plot import AT_START, CENSORED, PARTLY, SERIES, _points, comparison_figure

    r = run_comparison(_units(), SerialExecutor(), TH)
    fig = comparison_figure(r, width)
    assert_print_ready(fig, width)
    labels = style.legend_labels(fig)
    # each point's status has its own mark, and the legend says what each means
    want = {"censored": CENSORED, "at_start": AT_START, "partly_censored": PARTLY}
    for c in r["combinations"]:
        for series, _key, x in _points(c):
            assert want.get(x["status"], SERIES[series][2]) in labels
    # every row's binding index is written beside it (the stepped method's, when it has one)
    written = {t.get_text() for ax in fig.axes for t in ax.texts}
    for c in r["combinations"]:
        b = c["channels"]["bernoulli"]["methods"]["stepped"]["F_M"]["binding"]
        assert b is None or b in written
    style.pyplot().close(fig)
