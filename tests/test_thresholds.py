"""F_M / F_U identification (analysis/thresholds.py): crossings, statistics, loss application, CLI.

The identification is checked on synthetic index-vs-loss relations whose crossings are known in
closed form; the statistics against hand numbers (printed t table); the loss application against the
channel's own configured loss; and one tiny end-to-end run through the twin.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from analysis.executors import SerialExecutor
from analysis.loss_application import LossApplication, configured_loss, replaced_settings
from analysis.thresholds import (
    Plan,
    analyse,
    find_thresholds,
    first_crossing,
    identify,
    mean_ci,
    read_result,
    stepped_levels,
)
from common.errors import ConfigError, InputFileError
from teleop.cli import main
from testbed.indices import INDEX_NAMES, Thresholds
from testbed.scenario import load_scenario

TH = Thresholds()  # Table III


def synthetic(x: np.ndarray, shift: float = 0.0) -> dict[str, np.ndarray]:
    """Indices against loss with known crossings (shift moves every crossing right by ``shift``).

    ise_x = 100 (x - shift): lower 60 at 0.6 + shift, upper 80 at 0.8 + shift.
    mmo_F = max(0, 10 + 200 (x - shift - 0.5)): lower 10 at 0.5 + shift, upper 100 at 0.95 + shift.
    The other four stay at zero. Both are linear near their crossings, so linear interpolation
    between grid points must find them exactly.
    """
    c = {n: np.zeros_like(x) for n in INDEX_NAMES}
    c["ise_x"] = 100.0 * (x - shift)
    c["mmo_F"] = np.maximum(0.0, 10.0 + 200.0 * (x - shift - 0.5))
    return c


def test_mean_ci_half_width_uses_the_printed_student_t_quantiles():
    # t_{(1+c)/2, n-1} from the printed table; the half-width is t sd / sqrt(n)
    for n, c, t in ((2, 0.90, 6.313752), (3, 0.99, 9.924843), (10, 0.95, 2.262157), (30, 0.95, 2.045230)):
        x = np.arange(n, dtype=float) ** 1.5
        r = mean_ci(x, c)
        half = t * np.std(x, ddof=1) / math.sqrt(n)
        assert r["ci"][1] - r["mean"] == pytest.approx(half, rel=1e-6)
        assert r["mean"] - r["ci"][0] == pytest.approx(half, rel=1e-6)


def test_mean_ci_by_hand():
    # 1..5: mean 3, sd sqrt(2.5) = 1.581139, t(0.975, 4) = 2.776445 -> half = 2.776445 * 1.581139 / sqrt 5
    r = mean_ci([1, 2, 3, 4, 5])
    half = 2.776445 * math.sqrt(2.5) / math.sqrt(5)
    assert r["mean"] == 3.0 and r["sd"] == pytest.approx(1.581139, abs=1e-6)
    assert r["ci"] == pytest.approx([3 - half, 3 + half], abs=1e-5)
    assert mean_ci([0.4])["ci"] == [None, None]


def test_first_crossing_interpolates_between_grid_points():
    x = np.array([0.0, 0.2, 0.4, 0.6, 0.8])
    c = first_crossing(x, 2.0 * x, 1.0)  # y = 2x crosses 1 at 0.5, between grid points 0.4 and 0.6
    assert c.status == "crossed" and c.x == pytest.approx(0.5, abs=1e-12)
    assert first_crossing(x, 2.0 * x, 0.8) == first_crossing(x, 2.0 * x, 0.8)
    assert first_crossing(x, 2.0 * x, 0.8).x == pytest.approx(0.4)  # exactly at a point: still within
    assert first_crossing(x, 2.0 * x + 5, 1.0).status == "at_start"
    assert first_crossing(x, 2.0 * x + 5, 1.0).x == 0.0
    assert first_crossing(x, 0 * x, 1.0).x is None and first_crossing(x, 0 * x, 1.0).status == "not_reached"
    # first crossing wins even if the curve dips back below later; NaN (a blown-up trial) counts as over
    assert first_crossing(x, [0, 2, 0, 0, 0], 1.0).x == pytest.approx(0.1)
    assert first_crossing(x, [0, 0, np.nan, 0, 0], 1.0).x == pytest.approx(0.4)
    with pytest.raises(InputFileError):
        first_crossing([0, 0.1, 0.1], [0, 1, 2], 1.0)


def test_identify_finds_the_known_crossings_and_the_binding_index():
    x = np.linspace(0, 1, 21)
    r = identify(x, synthetic(x), TH)
    assert r["lower"]["F"] == pytest.approx(0.5) and r["lower"]["binding"] == ["mmo_F"]
    # upper: ise_x reaches 80 at 0.8, mmo_F 100 only at 0.95 -> ise_x binds
    assert r["upper"]["F"] == pytest.approx(0.8) and r["upper"]["binding"] == ["ise_x"]
    assert r["upper"]["per_index"]["mmo_F"]["x"] == pytest.approx(0.95)
    assert r["lower"]["per_index"]["ise_x"]["x"] == pytest.approx(0.6)
    assert r["lower"]["per_index"]["iae_x"]["x"] is None
    tight = Thresholds(mmo_F_N=(10.0, 40.0))  # mmo_F reaches 40 at 0.65 -> it binds the upper one too
    assert identify(x, synthetic(x), tight)["upper"]["binding"] == ["mmo_F"]
    assert identify(x, synthetic(x), tight)["upper"]["F"] == pytest.approx(0.65)


def test_analyse_reports_the_mean_and_t_interval_of_per_trial_crossings():
    x = np.linspace(0, 1, 41)
    shifts = [-0.05, 0.0, 0.02, 0.05, 0.08]
    res = analyse("stepped", x, [synthetic(x, s) for s in shifts], TH, 0.95)
    per = [0.5 + s for s in shifts]
    half = 2.776445 * np.std(per, ddof=1) / math.sqrt(5)  # t(0.975, 4) from the printed table
    fm = res["F_M"]
    assert fm["per_trial"] == pytest.approx(per)
    assert fm["mean"] == pytest.approx(np.mean(per))
    assert fm["ci"] == pytest.approx([np.mean(per) - half, np.mean(per) + half])
    assert fm["binding"] == "mmo_F" and fm["binding_counts"] == {"mmo_F": 5}
    assert res["F_U"]["mean"] == pytest.approx(0.8 + np.mean(shifts))
    assert res["F_U"]["binding"] == "ise_x"
    assert res["F_M"]["per_index"]["ise_x"]["mean"] == pytest.approx(0.6 + np.mean(shifts))


def test_a_trial_that_never_crosses_is_censored_at_the_range_end():
    x = np.linspace(0, 0.7, 15)
    res = analyse("stepped", x, [synthetic(x, 0.0), synthetic(x, 0.3)], TH)
    # the second trial's mmo_F would cross at 0.8 > 0.7: enters as 0.7, flagged
    assert res["F_M"]["per_trial"] == [pytest.approx(0.5), None]
    assert res["F_M"]["censored"] == 1 and res["F_M"]["lower_bound_only"]
    assert res["F_M"]["mean"] == pytest.approx((0.5 + 0.7) / 2)


def test_levels_parse_and_reject():
    assert stepped_levels("0:0.2:0.05") == [0.0, 0.05, 0.1, 0.15, 0.2]
    assert stepped_levels("0.1, 0.3,0.5") == [0.1, 0.3, 0.5]
    for bad in ("0.3,0.1", "a:b:c", "0.5", "0:1:-0.1"):
        with pytest.raises(ConfigError, match="--levels"):
            stepped_levels(bad)


@pytest.mark.parametrize("model", ["bernoulli", "burst", "phy"])
def test_a_level_puts_exactly_that_mean_loss_on_the_channel(model):
    base = load_scenario("S3")
    app = LossApplication(model, 4.0, base.channel.radio)
    for level in (0.1, 0.4, 0.7):
        scn = load_scenario("S3", app.level_overrides(level))
        assert scn.channel.model == model
        assert configured_loss(scn.channel, np.array([0.0, 5.0])) == pytest.approx([level, level], abs=1e-9)


@pytest.mark.parametrize("model", ["bernoulli", "burst", "phy"])
def test_a_ramp_rises_linearly_from_zero(model):
    base = load_scenario("S3")
    app = LossApplication(model, 4.0, base.channel.radio)
    scn = load_scenario("S3", app.ramp_overrides(0.75, 100.0))
    assert scn.duration_s == 100.0
    t = np.array([0.0, 25.0, 50.0, 99.0])
    assert configured_loss(scn.channel, t) == pytest.approx(0.75 * t / 100.0, abs=2e-3)


def test_fig8_schedule_of_the_base_is_cleared():
    scn = load_scenario("fig8-ramp", LossApplication().level_overrides(0.3))
    assert configured_loss(scn.channel, np.array([0.0, 9.9])) == pytest.approx([0.3, 0.3])


@pytest.mark.parametrize("name, model, own", [("burst", "bernoulli", "burst.p_gb"), ("bernoulli20", "burst", "loss"),
                                              ("bernoulli20", "phy", "loss")])
def test_the_loss_model_replaces_the_scenarios_own_loss_settings_not_the_users(name, model, own):
    # `teleop thresholds burst` refused the scenario's own channel.burst.p_gb as a setting that
    # Bernoulli loss does not read: the loss model replaces the channel's loss, so it is reset.
    base = load_scenario(name)
    app = LossApplication(model, 4.0, base.channel.radio, replaced_settings(base.channel, model, []))
    assert any(r.startswith(f"channel.{own}=") for r in app.resets) and own in app.describe()
    for ov in (app.level_overrides(0.3), app.ramp_overrides(0.5, 20.0)):
        assert load_scenario(name, ov).channel.model == model
    # one the user sets on the command line is theirs: still refused, in one line
    mine = [f"channel.{own}=0.3"]
    with pytest.raises(ConfigError, match=f"channel.{own}"):
        load_scenario(name, [*mine, *LossApplication(model, 4.0, base.channel.radio, replaced_settings(
            load_scenario(name, mine).channel, model, mine)).level_overrides(0.3)])


def test_end_to_end_both_methods_tiny_and_deterministic(tmp_path):
    plan = Plan("S3", methods=("ramp", "stepped"), trials=1, levels=(0.0, 0.98), trial_s=1.5,
                ramp_s=6.0, ramp_max=0.9, window_s=2.0, step_s=0.5)
    r = find_thresholds(plan, TH, SerialExecutor())
    ramp, st = r["methods"]["ramp"], r["methods"]["stepped"]
    # 9 windows of 2 s ending at 2.0 .. 5.999 s; each window's mean loss is the ramp at its centre
    assert len(ramp["loss"]) == 8
    assert ramp["loss"][0] == pytest.approx(0.9 * 1.0 / 6.0, abs=1e-3)
    # measured per-window loss follows the configured one (4000 packets per window: 5 sigma ~ 4 %)
    assert np.allclose(ramp["measured_loss"], ramp["loss"], atol=0.04)
    assert st["loss"] == [0.0, 0.98]
    assert st["measured_loss"][0] == 0.0 and abs(st["measured_loss"][1] - 0.98) < 0.02
    assert set(r) >= {"F_M", "F_U", "headline_method", "methods", "loss_model", "thresholds"}
    assert r["headline_method"] == "stepped"
    again = find_thresholds(plan, TH, SerialExecutor())
    assert again["methods"]["stepped"]["curves"] == st["curves"]
    path = tmp_path / "th.json"
    path.write_text(json.dumps({**r, "methods": {"stepped": {**st, "F_M": {**st["F_M"], "mean": 0.3},
                                                           "F_U": {**st["F_U"], "mean": 0.6}}}}))
    assert read_result(path)[:2] == (0.3, 0.6)


def test_read_result_rejects_other_files(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("[1, 2]")
    with pytest.raises(InputFileError, match="not a `teleop thresholds --json` result"):
        read_result(p)
    with pytest.raises(InputFileError, match="cannot read"):
        read_result(tmp_path / "missing.json")


def test_cli_stepped_json(capsys):
    assert main(["thresholds", "S3", "--method", "stepped", "--trials", "1", "--levels", "0,0.5",
                 "--trial-s", "1", "--jobs", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["loss_model"]["name"] == "bernoulli" and "both directions" in out["loss_model"]["description"]
    assert out["methods"]["stepped"]["settings"]["levels"] == [0.0, 0.5]
    assert out["thresholds"]["mmo_F"] == [10.0, 100.0]


@pytest.mark.parametrize("args, msg", [
    (["--levels", "0.5,0.1"], "--levels"),
    (["--threshold", "bogus=1,2"], "--threshold"),
    (["--threshold", "mmo_F=100,10"], "lower threshold must be <= upper"),
    (["--loss-model", "phy", "--levels", "0,1"], "a loss must be in"),
    (["--loss-model", "burst", "--levels", "0,0.9"], "at most 80 %"),
])
def test_cli_mistakes_are_one_line(capsys, args, msg):
    assert main(["thresholds", "S3", "--json", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and msg in err[0] and err[0].startswith("teleop thresholds: error:")


@pytest.mark.slow
def test_wall_clock_runs_through_the_realtime_testbed(capsys):
    pytest.importorskip("testbed.realtime")
    from testbed.realtime import run_realtime  # noqa: F401  (skip above if the testbed is absent)

    assert main(["thresholds", "S3", "--method", "stepped", "--trials", "1", "--levels", "0,0.5",
                 "--trial-s", "1.5", "--clock", "wall", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    st = out["methods"]["stepped"]
    assert out["clock"] == "wall"
    assert abs(st["measured_loss"][1] - 0.5) < 0.06  # 1500 packets each way at 50 %
    assert all(len(st["curves"][n]["mean"]) == 2 for n in INDEX_NAMES)
    assert sum(st["trial_sources"].values()) == 2  # each trial judged on the run or, host-limited, the twin


def _square(x: int) -> int:
    return x * x


def test_local_executor_keeps_order_and_reports_progress():
    from analysis.executors import LocalExecutor

    seen = []
    assert LocalExecutor(2).map(_square, list(range(7)), lambda i, n: seen.append((i, n))) == [i * i for i in range(7)]
    assert seen[-1] == (7, 7) and len(seen) == 7
    with pytest.raises(ConfigError, match="--jobs"):
        LocalExecutor(-1)


def test_dask_executor_is_lazy_and_checks_its_address():
    import subprocess
    import sys

    from analysis.executors import DaskExecutor, make_executor

    code = ("import sys, analysis.executors, analysis.sweep, analysis.thresholds, teleop.cli; "
            "teleop.cli.build_parser(); print('dask' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "False", out.stderr  # Dask is optional: imported only to run on it
    with pytest.raises(ConfigError, match="--scheduler"):
        DaskExecutor("localhost")
    assert isinstance(make_executor("tcp://127.0.0.1:1"), DaskExecutor)


@pytest.mark.slow
def test_the_same_sweep_on_a_local_dask_cluster(capsys):
    distributed = pytest.importorskip("dask.distributed")
    from analysis.executors import DaskExecutor
    from analysis.sweep import run_specs, sweep_specs

    specs = sweep_specs("S3", ["duration_s=1", "channel.model=bernoulli"], "channel.loss", [0.0, 0.5], [1, 2])
    local = run_specs(specs, jobs=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        seen = []
        remote = run_specs(specs, executor=DaskExecutor(cluster.scheduler_address),
                           progress=lambda i, n: seen.append(i))
        assert main(["thresholds", "S3", "--method", "stepped", "--trials", "1", "--levels", "0,0.5",
                     "--trial-s", "1", "--scheduler", cluster.scheduler_address, "--json"]) == 0
    assert [r["indices"] for r in remote] == [r["indices"] for r in local]
    assert [r["loss"] for r in remote] == [r["loss"] for r in local]
    assert sorted(seen) == [1, 2, 3, 4]
    out = json.loads(capsys.readouterr().out)
    assert out["executor"].startswith("dask (tcp://127.0.0.1:")
    assert out["methods"]["stepped"]["loss"] == [0.0, 0.5]


def test_a_user_mistake_inside_a_worker_is_one_line_not_a_broken_pool():
    from analysis.executors import WorkerError
    from analysis.sweep import TrialSpec, run_specs

    specs = [TrialSpec("S3", ("channel.burst.p_gb=2",), 1), TrialSpec("S3", ("duration_s=0.05",), 1)]
    with pytest.raises(WorkerError, match=r"channel\.burst\.p_gb = 2: must be <= 1"):
        run_specs(specs, jobs=2)


def test_wall_clock_without_the_testbed_is_a_one_line_error(monkeypatch):
    import sys

    from common.errors import TeleopError

    monkeypatch.setitem(sys.modules, "testbed.realtime", None)  # import fails as if it were absent
    plan = Plan("S3", methods=("stepped",), trials=1, levels=(0.0, 0.5), trial_s=1.0, clock="wall")
    with pytest.raises(TeleopError, match="real-time testbed .* is not available") as ei:
        find_thresholds(plan, TH)
    assert "\n" not in str(ei.value)


def test_a_host_limited_wall_trial_is_judged_on_the_reference_in_every_method(monkeypatch, capsys):
    """--clock wall judges each trial as `teleop run` does: a valid run on its own traces, a
    host-limited one on the reference twin's for its packet fates. A stand-in testbed writes the
    twin's traces for seed 1 (valid) and another seed's for seed 2 (invalid: what the host made
    of it), so the result must equal the virtual-clock one, and say that one trial was limited."""
    import analysis.executors as ex
    import testbed.reference
    from common.records import write_columns_csv
    from teleop.cmd_thresholds import print_human
    from testbed.scenario import load_scenario
    from testbed.twin import run_trial

    def twin(scenario, overrides, seed):
        res = run_trial(load_scenario(scenario, tuple(overrides)), seed=seed)
        return res.master, res.slave

    asked = {}

    def testbed_run(scenario, overrides, seed, _epoch, d, quiet):
        valid = seed == 1
        m, s = twin(scenario, overrides, seed if valid else 99)
        write_columns_csv(d / "master.csv", m)
        write_columns_csv(d / "slave.csv", s)
        asked[seed] = (scenario, tuple(overrides))
        return {"validity": {"valid": valid}, "complete": True}

    def reference(scn, d, duration_s):
        assert duration_s is None  # a complete run: compared over its whole duration
        scenario, overrides = asked[scn.seed]
        return {"available": True, "_traces": twin(scenario, overrides, scn.seed)}

    monkeypatch.setattr(ex, "realtime_runner", lambda: testbed_run)
    monkeypatch.setattr(testbed.reference, "run_reference", reference)
    kw = dict(methods=("paper", "ramp"), trials=2, trial_s=3.0, paper_max=0.5, ramp_max=0.9, ramp_s=3.0,
              window_s=1.0, step_s=0.5)
    wall = find_thresholds(Plan("S3", clock="wall", **kw), TH)
    virtual = find_thresholds(Plan("S3", **kw), TH)
    for m in ("paper", "ramp"):
        assert wall["methods"][m]["trial_sources"] == {"wall": 1, "reference (host-limited)": 1}
        assert "trial_sources" not in virtual["methods"][m]
        for n in INDEX_NAMES:  # to the CSV's 9 digits
            np.testing.assert_allclose(wall["methods"][m]["curves"][n]["per_trial"],
                                       virtual["methods"][m]["curves"][n]["per_trial"], rtol=1e-5, atol=1e-9)
    print_human({**wall, "executor": "serial"})
    out = capsys.readouterr().out
    assert out.count("host-limited: 1 of 2 trials judged on the reference twin's traces") == 2


def test_a_radio_setting_counts_where_the_loss_model_reads_the_radio(capsys):
    # issue 27 item 12: `thresholds paper --loss-model phy` puts its loss on the radio, so a radio
    # setting is read, though the paper preset's own model (bernoulli) does not read it
    assert main(["thresholds", "paper", "--loss-model", "phy", "--set", "channel.radio.sigma_dB=6", "--method",
                 "stepped", "--trials", "1", "--levels", "0,0.5", "--trial-s", "0.5", "--jobs", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["loss_model"]["name"] == "phy"
    # and with a loss model that does not read the radio, nothing would: refused, on a phy scenario too
    assert main(["thresholds", "S3", "--loss-model", "bernoulli", "--set", "channel.radio.sigma_dB=6",
                 "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "channel.radio.sigma_dB = 6: model bernoulli does not read" in err[0]
