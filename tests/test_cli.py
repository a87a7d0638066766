"""The command line: one-line errors with exit code 2, JSON output, the sim subcommand."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from teleop.cli import main


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "teleop", *args], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(
    "args",
    [
        ("sim", "S3", "--set", "plant.ks_N_per_m=abc"),
        ("sim", "S3", "--set", "plant.bogus=1"),
        ("sim", "nosuchscenario"),
        ("sim", "S3", "--set", "channel.radio.gt_dBi=1e9"),  # 10^(1e8) overflowed: a traceback
        ("sim", "S3", "--set", "channel.radio.pt_dBm=1e9"),
        ("sim", "S3", "--set", "plant.substep_s=1e-9"),  # a typo for 1e-4 ran for hours
    ],
)
def test_user_mistakes_are_one_line_exit_2(args):
    r = run_cli(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert lines[0].startswith("teleop sim: error:")


def test_bad_cli_number_is_argparse_error(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["sim", "S3", "--duration", "-3"])
    assert ei.value.code == 2
    assert "must be a positive number" in capsys.readouterr().err


def test_sim_json_reports_six_indices_region_and_loss(capsys):
    assert main(["sim", "bernoulli20", "--duration", "3", "--seed", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["indices"]) == {"ise_x", "iae_x", "mmo_x", "ise_F", "iae_F", "mmo_F"}
    assert out["region"] in ("acceptable", "marginal", "unacceptable")
    # 3 s at 1 kHz each way with 20 % Bernoulli loss: the binomial 5-sigma band is +-3.7 %.
    for d in ("m2s", "s2m"):
        assert abs(out["loss"][d] - 0.2) < 0.037
        assert out["packets"][d]["offered"] == 3000


@pytest.mark.parametrize("name", ["S3", "bernoulli20", "burst", "walk-away", "fig8-ramp", "saturated", "paper",
                                  "replay-example", "defaults"])
def test_every_shipped_scenario_runs_in_the_twin(name, capsys):
    # burst's planned fates once raised NotImplementedError here (and in thresholds --loss-model burst)
    assert main(["sim", name, "--duration", "1", "--seed", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["region"] in ("acceptable", "marginal", "unacceptable")


def test_sim_out_writes_trace_plot_summary(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["sim", "S3", "--duration", "2", "--out", str(out)]) == 0
    header = (out / "trace.csv").read_text().splitlines()[0].split(",")
    assert header == ["t_s", "xm_m", "xs_m", "fm_N", "fs_N", "u_V", "m2s_rx", "s2m_rx"]
    assert len((out / "trace.csv").read_text().splitlines()) == 2001
    assert (out / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((out / "summary.json").read_text())["scenario"] == "S3"


def test_scenarios_lists_every_file(capsys):
    assert main(["scenarios", "--json"]) == 0
    names = {r["name"] for r in json.loads(capsys.readouterr().out)}
    assert {"defaults", "S1", "S8", "bernoulli20"} <= names


@pytest.mark.parametrize(
    "args",
    [
        ("sim", "S3", "--duration", "-3"),
        ("sim", "S3", "--bogus"),
        ("nosuchcmd",),
        ("sweep", "S3", "--param", "channel.loss"),
        ("sweep", "S3", "--param", "channel.loss", "--values", "0,abc", "--trials", "1"),
        ("sweep", "S3", "--param", "channel.loss", "--values", "0", "--seed", "2"),
        ("run", "S3", "--set", "realtime.host=10.0.0.5"),
        ("run", "S3", "--set", "realtime.master_port=47102"),
        ("channel", "S3", "--rate-hz", "zero"),
        ("advise", "--n", "-2", "--distance", "300"),
    ],
)
def test_every_kind_of_bad_argument_is_one_line_and_exit_2(args):
    r = run_cli(*args)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr and "error" in r.stderr
