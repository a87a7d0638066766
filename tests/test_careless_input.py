"""Careless input (issue 13): every mistake is one line naming the thing and the value, exit 2,
no traceback, nothing created on the way."""

from __future__ import annotations

import pytest

from teleop.cli import main

BAD_DIR = "/proc/teleop-no/such"  # under a directory nobody can create anything in


@pytest.mark.parametrize("argv", [
    ["sim", "S3", "--duration", "1", "--out", f"{BAD_DIR}/x"],
    ["run", "S3", "--duration", "1", "--out", f"{BAD_DIR}/x"],
    ["charts", "--out", f"{BAD_DIR}/c"],
    ["thresholds", "S3", "--out", f"{BAD_DIR}/t"],
    ["paper", "--out", f"{BAD_DIR}/p"],
    ["fit", "x.csv", "--yaml", f"{BAD_DIR}/f.yaml"],
    ["fit", "x.csv", "--plot", f"{BAD_DIR}/f.png"],
    ["export", "runs", "--mcap", f"{BAD_DIR}/r.mcap"],
    ["channel", "S3", "--pcap", "/nonexistent-teleop-dir/x.pcap"],
    ["channel", "S3", "--trace", "/nonexistent-teleop-dir/x.npz"],
    ["sim", "S3", "--out", "/etc/hostname"],  # a file where a directory is wanted
])
def test_an_output_path_that_cannot_be_made_is_one_line_before_any_work(argv, capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "error:" in err and "Traceback" not in err
    assert argv[-1] in err
    import os

    assert not os.path.exists("/nonexistent-teleop-dir")


@pytest.mark.parametrize("content, expect", [
    (b"t_s,xm_m\n0,\xff\xfe\n", "not UTF-8"),
    (b"t_s;xm_m\n0;0.3\n1;0.31\n", "semicolon"),
])
def test_a_replay_file_that_is_not_a_comma_csv_says_what_it_is(tmp_path, capsys, content, expect):
    f = tmp_path / "rec.csv"
    f.write_bytes(content)
    assert main(["sim", "S3", "--duration", "1", "--replay", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expect in err and str(f) in err


def test_a_spreadsheet_csv_with_a_byte_order_mark_reads(tmp_path, capsys):
    f = tmp_path / "rec.csv"
    f.write_bytes("\ufefft_s,xm_m\n0,0.30\n0.5,0.31\n1,0.32\n".encode())
    assert main(["sim", "S3", "--duration", "1", "--replay", str(f), "--json"]) == 0


def test_set_with_a_mapping_merges_into_the_block():
    from testbed.scenario import load_scenario

    a = load_scenario("S3", ["channel.radio={n: 3}"])
    b = load_scenario("S3", ["channel.radio.n=3"])
    assert a.channel.radio == b.channel.radio and a.channel.radio.d_m == load_scenario("S3").channel.radio.d_m


def test_a_file_that_extends_a_scenario_is_named_by_itself(tmp_path):
    from testbed.scenario import load_scenario

    f = tmp_path / "ok.yaml"
    f.write_text("extends: S3\nchannel: {radio: {d_m: 100}}\n")
    assert load_scenario(str(f)).name == "ok"
    f.write_text("extends: S3\nname: mine\n")
    assert load_scenario(str(f)).name == "mine"


def test_a_trial_shorter_than_the_index_window_says_so(capsys):
    import json

    assert main(["sim", "S3", "--duration", "0.5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "shorter than the 10 s window" in out["warning"]
    assert main(["sim", "S3", "--duration", "10", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["warning"] is None


def test_advise_uses_and_reports_the_scenario_n_and_warns_on_absurd_numbers(capsys):
    import json

    assert main(["advise", "--distance", "100", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["radio"]["n"] == out["results"][0]["n"] == 2.3 and out["warnings"] == []
    assert main(["advise", "--n", "3", "--distance", "100", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["radio"]["n"] == out["results"][0]["n"] == 3.0
    assert main(["advise", "--distance", "1e6", "--pt-mw", "8.7e8", "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["warnings"]) == 2


@pytest.mark.parametrize("argv, names", [
    (["charts", "--fig2-n", "-1"], "--fig2-n"),
    (["thresholds", "S3", "--jobs", "-1"], "--jobs"),
])
def test_negative_counts_and_exponents_are_refused(argv, names, capsys):
    _refused_in_one_line(argv, names, capsys)


def _refused_in_one_line(argv: list[str], names: str, capsys) -> None:
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    assert rc == 2
    err = capsys.readouterr().err
    assert names in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv, names", [  # each raised a traceback before (a fuzz of the command line)
    (["charts", "--n", "1e9", "--fm", "0.1", "--fu", "0.2"], "--n"),  # OverflowError in Eq. 5
    (["charts", "--pt-mw", "1e-300", "--fm", "0.1", "--fu", "0.2"], "--pt-mw"),
    (["advise", "--n", "2.3", "--distance", "1e300"], "--distance"),  # the power it needs overflowed
    (["sim", "S3", "--duration", "0.0001"], "duration_s"),  # no slave tick: np.interp on nothing
    (["run", "S3", "--duration", "0.001"], "duration_s"),  # ran, and was called host-limited
    (["sim", "S3", "--set", "channel.radio.gt_dBi=1e9"], "gt_dBi"),
    # Friis at d0 underflowed to 0 and Eq. 3 divided by it, or took its log
    (["sim", "S3", "--set", "channel.radio.d0_m=1e-300"], "d0_m"),
    (["sim", "S3", "--set", "channel.radio.freq_Hz=1e300"], "freq_Hz"),
    (["fit", "no-such-file.csv", "--d0", "1e-300"], "--d0"),  # the bound first, the file after
    # a run that could not work: nothing ran (housekeeping always due), every datagram foreign
    # (nobody knows an ephemeral port), a 30-year wait for the start
    (["run", "S3", "--set", "realtime.flush_s=1e-9"], "flush_s"),
    (["run", "S3", "--set", "realtime.master_port=0"], "master_port"),
    (["run", "S3", "--set", "realtime.start_delay_s=1e9"], "start_delay_s"),
    (["run", "S3", "--set", "traffic.rate_hz=20000"], "substep_s"),  # was the slave's, at its start: exit 1
])
def test_out_of_range_numbers_are_one_line(argv, names, capsys):
    _refused_in_one_line(argv, names, capsys)


def test_a_power_too_small_to_reach_d0_charts_as_all_unacceptable(tmp_path, capsys):
    # every distance NaN (the loss at d0 already above F_U): matplotlib refused NaN axis limits
    assert main(["charts", "--pt-mw", "1e-4", "--fm", "0.1", "--fu", "0.2", "--loss-model", "eq5",
                 "--out", str(tmp_path), "--json"]) == 0
    assert (tmp_path / "fig11-eq5.png").stat().st_size > 0


LATIN1 = "é".encode("latin-1")  # one byte, 0xe9: not UTF-8 on its own


@pytest.mark.parametrize("name, content, argv", [
    # the header reads; a later row has a spreadsheet's Latin-1 note in it (issue 27 item 11)
    ("survey.csv", b"d_m,rx_dBm\n10,-50\n20,-58\n# mesur" + LATIN1 + b" ici\n40,-66\n", ["fit", "FILE"]),
    ("bom.csv", "\ufeff".encode() + b"d_m,rx_dBm\n10,-50\n20,-5" + LATIN1 + b"8\n40,-66\n", ["fit", "FILE"]),
    ("loss.csv", b"d_m,sent,received\n10,100,99\n20,100,90\n40,100," + LATIN1 + b"\n", ["fit", "FILE"]),
    ("rec.csv", b"t_s,xm_m\n0,0.30\n0.5,0.31\n1,0.3" + LATIN1 + b"\n",
     ["sim", "S3", "--duration", "1", "--replay", "FILE"]),
    ("mine.yaml", b"extends: S3\n\ndescription: caf" + LATIN1 + b"\n", ["sim", "FILE", "--duration", "0.3"]),
    ("mine.json", b'{\n"seed": 1,\n"name": "caf' + LATIN1 + b'"}\n', ["sim", "FILE", "--duration", "0.3"]),
    ("th.json", b'{\n"methods": {},\n"note": "' + LATIN1 + b'"}\n',
     ["advise", "--distance", "90", "--thresholds", "FILE"]),
])
def test_a_file_that_stops_being_utf8_on_a_later_line_is_one_line_naming_that_line(
        tmp_path, capsys, name, content, argv):
    f = tmp_path / name
    f.write_bytes(content)
    line = content[:content.index(LATIN1)].count(b"\n") + 1
    assert main([str(f) if a == "FILE" else a for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert f"{f}: line {line}: not UTF-8 text (byte 0xe9" in err, err
