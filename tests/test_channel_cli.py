"""``teleop channel``: JSON keys and values, files written, warnings, one-line errors.

Runs ``teleop.cli.main`` in-process (no interpreter start-up per test) with pytest's capsys.
"""

from __future__ import annotations

import json

import pytest

from netem.trace import read_pcap, read_trace
from teleop.cli import main


def run_json(capsys, *args: str) -> tuple[dict, str]:
    assert main(["channel", *args, "--json"]) == 0
    out = capsys.readouterr()
    return json.loads(out.out), out.err


def test_json_reports_each_direction_with_the_documented_keys(capsys):
    s, _ = run_json(capsys, "bernoulli20", "--duration", "2")
    assert {
        "scenario",
        "model",
        "seed",
        "duration_s",
        "rate_hz",
        "payload_B",
        "warning",
        "load",
        "directions",
        "wall_s",
        "packets_per_wall_s",
    } <= set(s)
    assert s["model"] == "bernoulli" and s["rate_hz"] == 1000.0
    for name in ("m2s", "s2m"):
        d = s["directions"][name]
        assert {
            "offered",
            "delivered",
            "lost",
            "lost_total",
            "in_flight",
            "loss",
            "delay_ms",
            "attempts_mean",
            "analytic",
        } <= set(d)
        assert d["offered"] == 2000 and d["delivered"] + d["lost_total"] == 2000 and d["in_flight"] == 0
        assert set(d["lost"]) == {"phy"}
        assert abs(d["loss"] - 0.2) < 0.045  # 4.5 sd of a binomial(2000, 0.2)
        assert d["analytic"] == {"configured_loss": 0.2}
        assert set(d["delay_ms"]) == {"mean", "p50", "p90", "p99", "max", "n"}


def test_rate_seed_and_set_reach_the_run(capsys):
    args = ("S3", "--duration", "1", "--rate-hz", "250", "--seed", "4", "--set", "channel.model=phy",
            "--set", "channel.radio.pmin_dBm=-70", "--set", "channel.radio.cs_dBm=-70")
    a, _ = run_json(capsys, *args)
    assert a["seed"] == 4 and a["directions"]["m2s"]["offered"] == 250
    eq5 = a["directions"]["m2s"]["analytic"]["eq5_frame_loss"]
    assert eq5 == pytest.approx(0.1639, abs=1e-4)  # S3 at Pmin = -70: 16.4 % (docs/channel.md)
    b, _ = run_json(capsys, *args)
    assert a["directions"] == b["directions"]  # same seed, same numbers


def test_any_rate_runs_without_a_plant(capsys):
    # 3 kHz: the plant's 0.1 ms step does not divide 0.333 ms, which refuses the twin and the
    # testbed, not the channel alone (an NS2 configuration at any rate)
    s, _ = run_json(capsys, "S3", "--duration", "0.5", "--rate-hz", "3000")
    assert s["directions"]["m2s"]["offered"] == 1500


def test_saturation_is_announced_and_shows_where_packets_went(capsys):
    s, err = run_json(
        capsys,
        "S3",
        "--duration",
        "1",
        "--rate-hz",
        "5000",
        "--set",
        "channel.model=retry",
        "--set",
        "channel.radio.d_m=50",
    )
    assert "warning" in err and "saturated" in err and s["warning"] and "saturated" in s["warning"]
    assert s["load"]["per_station"] > 3
    d = s["directions"]["m2s"]
    assert d["lost"]["queue"] > 0.99 * d["lost_total"] and 0.6 < d["loss"] < 0.72
    assert d["queue_peak"] == 49 and d["queue_wait_ms"]["p50"] > 25  # ~49 exchanges of ~0.62 ms


def test_trace_and_pcap_files(tmp_path, capsys):
    t, p = tmp_path / "run.npz", tmp_path / "run.pcap"
    s, _ = run_json(capsys, "burst", "--duration", "1", "--trace", str(t), "--pcap", str(p))
    tr = read_trace(t)
    assert tr.meta["scenario"] == "burst" and tr.meta["model"] == "burst" and len(tr) == 2000
    assert tr.meta["channel"]["burst"]["p_bg"] == 0.25
    delivered = sum(d["delivered"] for d in s["directions"].values())
    frames = read_pcap(p)
    # burst has no MAC: one attempt per packet, delivered or lost, every one in the capture
    assert s["pcap_frames"] == len(frames) == len(tr) and sum(f["delivered"] for f in frames) == delivered


def test_human_output_lists_offered_lost_and_delays(capsys):
    assert main(["channel", "walk-away", "--duration", "2"]) == 0
    out = capsys.readouterr().out
    for word in ("offered", "delivered", "mean loss", "delay p99", "Eq. 5 per-frame loss", "m2s", "s2m"):
        assert word in out


@pytest.mark.parametrize(
    "args, needle",
    [
        (
            ["S3", "--set", "channel.schedule.radio.foo=[[0, 1]]", "--set", "channel.model=phy"],
            "channel.schedule.radio.foo = [[0, 1]]: not a schedulable setting",
        ),
        (["S3", "--set", "channel.model=nope"], "channel.model = 'nope': unknown channel model"),
        (["S3", "--set", "channel.model=ideal", "--set", "channel.schedule.loss=[[0, 0.2]]"], "model ideal ignores"),
        (["nosuch"], "no such scenario"),
    ],
)
def test_user_mistakes_are_one_line_errors(capsys, args, needle):
    assert main(["channel", *args, "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1


def test_a_setting_the_channel_alone_does_not_read_is_refused_in_one_line(capsys):
    # the rule of the house, for a command that reads only part of a scenario (issue 27 item 12)
    assert main(["channel", "S3", "--duration", "0.2", "--set", "plant.ks_N_per_m=30000"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "plant.ks_N_per_m = 30000: not read by this command" in err[0], err
    assert main(["channel", "S3", "--duration", "0.2", "--set", "traffic.rate_hz=500", "--json"]) == 0
    capsys.readouterr()
