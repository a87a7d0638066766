"""The validity check and the verdict of a wall-clock run (testbed/summary.py), on summaries built
by hand: no processes, no timing."""

from __future__ import annotations

import pytest

from testbed.scenario import load_scenario
from testbed.summary import HOST_LATE_MAX_SHARE, validity, verdict

REF = {"ise_x": 5.6, "iae_x": 5.3, "mmo_x": 0.41, "ise_F": 53.0, "iae_F": 10.8, "mmo_F": 4.6}


def _summary(**indices: float) -> dict:
    idx = {**REF, **indices}
    return {"duration_s": 20.0, "complete": True, "ran_s": 20.0, "indices": idx, "region": "acceptable",
            "reference": {"available": True, "indices": dict(REF), "region": "acceptable"},
            "host_late": {"m2s": {"packets": 0, "applied": 16000, "share": 0.0},
                          "s2m": {"packets": 0, "applied": 16000, "share": 0.0}},
            "timing": {"master": {"late_ticks": 100, "sent": 20000}, "slave": {"late_ticks": 0, "sent": 20000}},
            "stall_windows": {"count": {"master": 1, "slave": 1, "netem": 0},
                              "longest": [{"role": "slave", "start_s": 12.5246, "duration_s": 0.052, "entries": 53}]},
            "waits": {}}


@pytest.fixture(scope="module")
def scn():
    return load_scenario("S3")


def test_a_run_that_matches_its_reference_is_valid_and_its_region_is_the_verdict(scn):
    s = _summary(ise_F=53.0 * 1.09, mmo_F=4.6 + 0.9)  # inside 10 %, and MMO_F inside 1 N
    v = validity(s, scn)
    assert v["valid"] and v["reasons"] == [] and v["late_ticks_share"]["master"] == 0.005
    s["validity"] = v
    assert verdict(s) == {"source": "wall", "region": "acceptable", "indices": s["indices"]}


@pytest.mark.parametrize(("name", "factor"), [("ise_x", 1.03), ("mmo_x", 0.94), ("iae_F", 1.06), ("ise_F", 1.2)])
def test_an_index_beyond_its_tolerance_makes_the_run_host_limited(scn, name, factor):
    s = _summary(**{name: REF[name] * factor})
    v = validity(s, scn)
    assert not v["valid"] and v["reasons"][0].startswith(f"{name} ")
    # the reasons then say why the host departed: the longest stall, in plain words
    assert "the slave was descheduled for 52 ms at 12.52 s" in v["reasons"]
    s["validity"] = v
    d = verdict(s)
    assert d["source"] == "reference" and d["host_limited"] and d["indices"] == REF


def test_a_schedule_that_slipped_is_not_called_a_deschedule(scn):
    """At 5 kHz on a saturated vCPU the ticks ran all along, each a little later than the last:
    the longest gap between two ticks is 1 ms while they fell 15 s behind (a real run's numbers)."""
    s = _summary(ise_x=REF["ise_x"] * 1.5)
    s["stall_windows"]["longest"] = [{"role": "slave", "start_s": 0.0, "duration_s": 14.999, "entries": 26762,
                                      "gap_s": 0.001}]
    s["rate_hz"] = 5000.0
    reasons = validity(s, scn)["reasons"]
    assert not any("descheduled" in r for r in reasons)
    assert "the slave fell up to 14999 ms behind its schedule over" in " ".join(reasons)
    s["stall_windows"]["longest"][0].update(duration_s=0.052, entries=80, gap_s=0.051)  # one pause of 51 ms
    assert "the slave was descheduled for 52 ms at 0.00 s" in validity(s, scn)["reasons"]


def test_a_different_region_is_never_valid_even_within_tolerance(scn):
    s = _summary()
    s["region"] = "marginal"
    assert not validity(s, scn)["valid"]


def test_host_late_packets_past_the_threshold_make_the_run_invalid(scn):
    s = _summary()
    s["host_late"]["s2m"] = {"packets": 100, "applied": 16000, "share": 100 / 16000}
    assert HOST_LATE_MAX_SHARE < 100 / 16000
    v = validity(s, scn)
    assert not v["valid"] and "reached the master after the tick that should have used them" in v["reasons"][0]
    assert v["host_late_packets"]["s2m"] == 100


def test_a_run_stopped_early_or_without_reference_says_so(scn):
    s = _summary()
    s["complete"], s["ran_s"], s["interrupted"] = False, 4.19, True
    assert validity(s, scn)["reasons"][0] == "the run stopped after 4.19 s of 20 s"
    s["interrupted"] = False  # every record there, ticks still owed when the time was up
    assert "fell behind the clock" in validity(s, scn)["reasons"][0]
    s = _summary()
    s["reference"] = {"available": False, "why": "no fate trace (fates.npz) in the run directory"}
    s["validity"] = v = validity(s, scn)
    assert not v["valid"] and "no fate trace" in v["reasons"][0]
    assert verdict(s)["region"] is None


def test_ise_F_has_a_wider_tolerance_above_1_kHz(scn):
    fast = load_scenario("S3", ["traffic.rate_hz=5000"])
    assert validity(_summary(ise_F=53.0 * 1.14), fast)["valid"]
    assert not validity(_summary(ise_F=53.0 * 1.14), scn)["valid"]


def test_frames_released_after_the_receiver_stopped_are_counted_exactly(tmp_path):
    """A run that fell behind the clock: the slave ended its grace at 6.5 s while the netem still
    released master frames; those it never took are explained, those it took at its final drain
    are not lost at all."""
    import numpy as np

    from common.records import read_columns_csv, write_columns_csv
    from testbed.summary import _released_after_stop

    seq = np.arange(10.0)
    write_columns_csv(tmp_path / "netem_releases.csv", {
        "direction": np.r_[np.zeros(10), np.ones(10)], "seq": np.r_[seq, seq], "offered_s": np.r_[seq, seq],
        "emulated_s": np.r_[seq, seq], "read_s": np.r_[seq, seq], "actual_s": np.r_[seq, seq] + 0.01})
    write_columns_csv(tmp_path / "slave_rx.csv", {"seq": np.r_[seq[:7], 8.0]})  # 8 taken at the final drain
    releases = read_columns_csv(tmp_path / "netem_releases.csv")
    rx = read_columns_csv(tmp_path / "slave_rx.csv")
    assert _released_after_stop(releases, rx, "m2s", 6.5) == 2  # 7 and 9
    assert _released_after_stop(releases, rx, "m2s", 20.0) == 0  # nothing released after the end
    assert _released_after_stop(releases, {}, "m2s", 6.5) == 0  # no receive trace: nothing to say


def test_a_complete_run_that_took_longer_than_its_duration_says_how_much():
    from testbed.summary import slower_text

    s = _summary()
    s["wall_ran_s"] = 20.0007  # on time: the last tick's send plus a period
    assert slower_text(s) is None
    s["wall_ran_s"] = 48.0
    assert slower_text(s) == ("completed 28.00 s late: its 20 s took 48.00 s of wall time "
                              "(this host ran it at 0.42x real time)")


def test_the_achieved_send_rate_is_over_the_time_the_ticks_took():
    from testbed.summary import achieved_rate_fraction

    assert achieved_rate_fraction(20000, 20000, 20.0007, 20.0, 1000.0) == 1.0  # on time
    assert achieved_rate_fraction(50000, 50000, 24.0, 10.0, 5000.0) == pytest.approx(10 / 24)  # late, in the grace
    assert achieved_rate_fraction(37800, 50000, 20.35, 10.0, 5000.0) == pytest.approx(37800 / (20.35 * 5000))
    assert achieved_rate_fraction(4000, 20000, 4.2, 20.0, 1000.0) == pytest.approx(4000 / 4200)  # stopped early
    assert achieved_rate_fraction(0, 20000, 0.0, 20.0, 1000.0) == 0.0


def test_a_live_view_behind_the_clock_says_its_pace_and_how_much_longer():
    from testbed.summary import behind_text

    stats = {"master": {"t_s": 10.0, "host": {"behind_s": 5.0}}, "slave": {"t_s": 10.0, "host": {"behind_s": 6.0}}}
    assert behind_text(stats, 20.0) == ("6.0 s behind the clock: this host cannot carry the rate in real time; "
                                        "at 0.40x, ~40 s more")  # the slower side: 4 s covered in 10 s
    assert behind_text(stats) == "6.0 s behind the clock: this host cannot carry the rate in real time"
    stats["slave"]["t_s"] = stats["master"]["t_s"] = 22.0
    assert behind_text(stats, 20.0).endswith("at 0.73x, ~5.5 s more")  # 16 s covered in 22 s
    stats["slave"]["host"]["behind_s"] = stats["master"]["host"]["behind_s"] = 0.05
    assert behind_text(stats, 20.0) is None  # a stall's worth


def test_a_run_behind_the_clock_on_one_shared_vcpu_is_told_the_placement_that_runs_it_faster():
    from testbed.summary import placement_hint

    s = _summary()
    s.update(wall_ran_s=48.0, cpus={"master": [1], "netem": [1], "slave": [1]}, host_cpus=[0, 1])
    assert "realtime.placement=spread" in placement_hint(s)
    assert placement_hint({**s, "wall_ran_s": 20.0007}) is None  # on time
    assert placement_hint({**s, "host_cpus": [1]}) is None  # nowhere else to go
    assert placement_hint({**s, "cpus": {"master": [0], "slave": [0], "netem": [1]}}) is None  # already spread


def test_the_host_line_tells_a_pause_from_a_schedule_that_slipped():
    from testbed.summary import _window_text

    pause = {"role": "slave", "start_s": 12.52, "duration_s": 0.052, "entries": 53, "gap_s": 0.050}
    slip = {"role": "slave", "start_s": 0.0, "duration_s": 6.52, "entries": 30000, "gap_s": 0.0004}
    assert _window_text(pause, 2e-4) == "slave 52.0 ms"
    assert _window_text(slip, 2e-4) == "slave 6520.0 ms (behind its schedule, not descheduled)"
