"""``--out DIR`` never loses a result (issue 27 item 10): a directory that holds anything is refused
in one line, exit 2, before any work, by every command that writes one, unless ``--force``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from teleop.cli import main

COMMANDS = {  # every command with --out DIR, each as it would write into DIR
    "run": ["run", "S3", "--duration", "1"],
    "sim": ["sim", "S3", "--duration", "0.3"],
    "sweep": ["sweep", "S3", "--param", "channel.radio.d_m", "--values", "100,110", "--trials", "1"],
    "thresholds": ["thresholds", "S3", "--method", "stepped", "--levels", "0,0.5", "--trials", "1"],
    "charts": ["charts", "--paper-f"],
    "paper": ["paper", "--quick"],
}


def _previous_run(d: Path) -> dict[str, bytes]:
    """A directory as a previous run left it; its files and their bytes."""
    d.mkdir(exist_ok=True)
    files = {"summary.json": b'{"scenario": "S3", "seed": 1}\n', "master.csv": b"t_s,xm_m\n0,0.3\n"}
    for name, data in files.items():
        (d / name).write_bytes(data)
    return files


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_out_dir_that_holds_a_result_is_refused_in_one_line_and_kept(name, tmp_path, capsys):
    d = tmp_path / "previous"
    files = _previous_run(d)
    assert main([*COMMANDS[name], "--out", str(d)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"teleop {name}: error: --out = '{d}': not empty (master.csv, "
                                               "summary.json)"), err
    assert "--force" in err[0]
    assert {p.name: p.read_bytes() for p in d.iterdir()} == files  # nothing written, nothing lost


def test_a_default_out_dir_that_holds_a_result_is_refused_too(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # teleop charts writes ./charts by default
    _previous_run(tmp_path / "charts")
    assert main(["charts", "--paper-f"]) == 2
    assert "--out = 'charts': not empty" in capsys.readouterr().err


def test_sim_onto_its_previous_out_is_refused_and_replaced_with_force(tmp_path, capsys):
    d = tmp_path / "sim"
    assert main(["sim", "S3", "--duration", "0.3", "--seed", "1", "--out", str(d), "--json"]) == 0
    first = (d / "summary.json").read_bytes()
    assert main(["sim", "S3", "--duration", "0.3", "--seed", "2", "--out", str(d), "--json"]) == 2
    assert (d / "summary.json").read_bytes() == first
    assert main(["sim", "S3", "--duration", "0.3", "--seed", "2", "--out", str(d), "--force", "--json"]) == 0
    assert json.loads((d / "summary.json").read_text())["seed"] == 2
    capsys.readouterr()


def test_an_empty_or_new_out_dir_is_fine(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    for d in (tmp_path / "empty", tmp_path / "new" / "deeper"):
        assert main(["sim", "S3", "--duration", "0.3", "--out", str(d), "--json"]) == 0
        assert (d / "summary.json").exists()
    capsys.readouterr()


def test_python_m_analysis_paper_keeps_the_rule(tmp_path, capsys):
    from analysis.paper import main as paper_main
    from common.errors import ConfigError

    files = _previous_run(tmp_path)
    with pytest.raises(ConfigError, match="not empty"):
        paper_main(["--out", str(tmp_path), "--quick"])
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == files


def test_run_with_force_drops_the_previous_runs_records_and_keeps_the_rest(tmp_path, port_overrides, capsys):
    # a previous run's netem restart segment and trace blocks would be read as this run's
    d = tmp_path / "run"
    _previous_run(d)
    for stale in ("netem.1.json", "netem.1.log", "fates.1.npz", "master.csv.f8", "netem_in_s2m.1.csv"):
        (d / stale).write_text("{}")
    (d / "notes.txt").write_text("mine\n")
    argv = ["run", "S3", "--duration", "0.5", "--quiet", "--json", "--out", str(d),
            *sum((["--set", o] for o in port_overrides), [])]
    assert main(argv) == 2  # not without --force
    assert main([*argv, "--force"]) == 0
    capsys.readouterr()
    s = json.loads((d / "summary.json").read_text())
    assert s["exit_code"] == 0 and s["netem_restarts_at_s"] == [] and s["packets"]["m2s"]["sent"] == 500
    names = {p.name for p in d.iterdir()}
    assert not names & {"netem.1.json", "netem.1.log", "fates.1.npz", "master.csv.f8", "netem_in_s2m.1.csv"}
    assert (d / "notes.txt").read_text() == "mine\n"  # not the run's: kept


def test_a_default_run_dir_is_always_a_new_one(tmp_path):
    from testbed.realtime import _new_run_dir

    base = tmp_path / "runs" / "S3-20261224-120000"  # two runs started in the same second
    assert [_new_run_dir(base) for _ in range(3)] == [base, base.with_name(base.name + "-2"),
                                                      base.with_name(base.name + "-3")]
