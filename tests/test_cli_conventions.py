"""CLI conventions: an example in every --help that parses, shell completion, `teleop config` and its
JSON Schema (which the shipped scenarios satisfy), no wrapping when stdout is not a terminal."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys

import pytest
import yaml

from common.schema import to_plain
from teleop.cli import build_parser, main
from teleop.cmd_config import scenario_schema
from testbed.scenario import SCENARIO_DIR, load_scenario, parse_yaml, scenario_names


def _subparsers():
    parser = build_parser()
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return parser, action.choices


def test_every_help_has_an_example_that_parses(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # parsing --out DIR makes DIR
    parser, subs = _subparsers()
    for name, p in subs.items():
        epilog = p.epilog or ""
        assert epilog.startswith("examples:"), name
        joined = epilog.replace("\\\n", " ")  # continuation lines
        lines = [ln.strip() for ln in joined.splitlines()[1:] if ln.strip().startswith("teleop ")]
        assert lines, name
        for line in lines:
            for cmd in line.split("#")[0].split("&&"):
                words = shlex.split(cmd)
                if words and words[0] == "teleop" and ">" not in words:
                    parser.parse_args(words[1:])  # SystemExit on an unknown option: the example is wrong
        assert "examples:" in p.format_help()


def test_shell_completion_answers_with_subcommands_and_options(tmp_path):
    pytest.importorskip("argcomplete")
    env = {**os.environ, "_ARGCOMPLETE": "1", "COMP_LINE": "teleop sw", "COMP_POINT": "9",
           "_ARGCOMPLETE_COMP_WORDBREAKS": " \t\n", "_ARGCOMPLETE_IFS": "\n"}
    out = tmp_path / "c"
    code = "import sys; from teleop.cli import main; sys.exit(main())"
    with out.open("w") as fh:
        r = subprocess.run([sys.executable, "-c", code], env={**env, "_ARGCOMPLETE_STDOUT_FILENAME": str(out)},
                           stdout=fh, stderr=subprocess.PIPE, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert out.read_text().split() == ["sweep"]
    env.update(COMP_LINE="teleop sweep S3 --fi", COMP_POINT="20")
    with out.open("w") as fh:
        subprocess.run([sys.executable, "-c", code], env={**env, "_ARGCOMPLETE_STDOUT_FILENAME": str(out)},
                       stdout=fh, stderr=subprocess.PIPE, text=True, timeout=60)
    assert "--first-seed" in out.read_text().split()


def test_config_prints_the_resolved_scenario(capsys):
    assert main(["config", "S3", "--set", "channel.radio.d_m=150", "--seed", "9"]) == 0
    out = capsys.readouterr().out
    data = yaml.safe_load(out)
    assert data["channel"]["radio"]["d_m"] == 150.0 and data["seed"] == 9
    assert data["channel"]["model"] == "phy" and data["channel"]["radio"]["pmin_dBm"] == -70.0  # from table-vi
    assert data["plant"]["ks_N_per_m"] == 45000.0  # from defaults, through two extends
    assert to_plain(load_scenario("S3", ["channel.radio.d_m=150"], 9)) == data
    assert main(["config", "S3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "S3"
    assert main(["config"]) == 2


def _validator():
    jsonschema = pytest.importorskip("jsonschema")
    schema = scenario_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_schema_has_types_bounds_choices_and_docs(capsys):
    assert main(["config", "--schema"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s == json.loads(json.dumps(scenario_schema()))
    dur = s["properties"]["duration_s"]
    assert dur["type"] == "number" and dur["exclusiveMinimum"] == 0 and dur["description"] == "trial length"
    radio = s["properties"]["channel"]["properties"]["radio"]
    assert radio["properties"]["pt_mW"]["exclusiveMinimum"] == 0 and radio["additionalProperties"] is False
    assert "ideal" in s["properties"]["channel"]["properties"]["model"]["enum"]
    assert s["properties"]["seed"]["type"] == "integer"


def test_every_shipped_scenario_file_and_its_resolution_validate():
    v = _validator()
    for name in scenario_names():
        raw = parse_yaml((SCENARIO_DIR / f"{name}.yaml").read_text()) or {}
        assert not list(v.iter_errors(raw)), (name, [e.message for e in v.iter_errors(raw)])
        assert not list(v.iter_errors(to_plain(load_scenario(name)))), name


@pytest.mark.parametrize("bad", [{"duration_s": -1}, {"channel": {"model": "nope"}}, {"plant": {"bogus": 1}},
                                 {"seed": 1.5}, {"channel": {"radio": {"sigma_dB": "4"}}}])
def test_schema_refuses_what_the_loader_refuses(bad):
    assert list(_validator().iter_errors(bad))


def test_no_wrapping_when_stdout_is_not_a_terminal():
    long_name = "S3-" + "x" * 150
    for cmd in (["sim", "S3", "--duration", "0.3"], ["channel", "S3", "--duration", "0.3"]):
        r = subprocess.run([sys.executable, "-m", "teleop", *cmd, "--set", f"name={long_name}"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        title = next(ln for ln in r.stdout.splitlines() if long_name in ln)
        assert "seed 1" in title  # the whole title on one line, however long
        assert "\x1b[" not in r.stdout  # no colour codes in a pipe


def test_teleop_run_through_a_pipe_is_not_wrapped_either(tmp_path, port_overrides):
    # issue 27 item 13: `teleop run S3 > log` broke "verdict: ... for these" / "packet fates)" and
    # the m2s / s2m lines at 80 columns (its summary table used a Console of its own)
    long_name = "S3-" + "x" * 100
    r = subprocess.run([sys.executable, "-m", "teleop", "run", "S3", "--duration", "0.5", "--out", str(tmp_path),
                        "--set", f"name={long_name}", *sum((["--set", o] for o in port_overrides), [])],
                       capture_output=True, text=True, timeout=120)  # stdout is a pipe, not a terminal
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith(long_name) and lines[0].endswith(f"-> {tmp_path}")
    verdict = next(ln for ln in lines if ln.startswith("verdict: "))
    assert verdict.endswith("packet fates)") or verdict.endswith("is not the channel's because"), verdict
    s = json.loads((tmp_path / "summary.json").read_text())
    for d in ("m2s", "s2m"):
        row = next(ln for ln in lines if ln.startswith(f"{d}: "))
        assert f"sent {s['packets'][d]['sent']}" in row and row.endswith(" us"), row
    timing = next(ln for ln in lines if ln.startswith("timing: "))
    assert timing.endswith("% of a core") and max(map(len, (verdict, timing))) > 80
    assert "\x1b[" not in r.stdout
