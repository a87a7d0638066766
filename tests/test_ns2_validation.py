"""``teleop channel`` (``dcf``) against NS2 2.35: a stored NS2 result (no ``ns`` needed) and the
tool's own pieces.

tests/data/ns2/small.json was written by ``teleop ns2 store`` (NS2 2.35, Debian package
ns2 2.35+dfsg): three cases, each a list of ``teleop channel`` options, three seeds each, 3 s of
traffic. The dcf side is the command's own function. The agreement rule is the validation's
(netem/ns2/compare.py): mean delivered loss within max(2 pp, NS2's range over its seeds), median
delay within max(5 %, 3 standard errors of the difference of the means from NS2's seed spread),
near saturation over 10 seeds per side. The full table is docs/ns2-validation.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from netem.channel_sim import offer_times
from netem.config import ChannelConfig, RadioParams
from netem.link import Direction
from netem.ns2 import compare
from netem.ns2.runner import find_ns, run_ns2
from netem.ns2.script import T0_S, Ns2Setup, tcl_script
from netem.ns2.trace import parse_trace
from teleop.cmd_ns2 import ChannelCommand

CMD = ChannelCommand()

STORED = Path(__file__).parent / "data" / "ns2" / "small.json"


def _stored_cases():
    _data, cases = compare.load_stored(str(STORED))
    return cases


@pytest.mark.parametrize("case", _stored_cases(), ids=lambda c: c[0].name)
def test_the_command_agrees_with_stored_ns2_result(case):
    c, ns2_side = case
    data, _ = compare.load_stored(str(STORED))
    rows = compare.run_case(c, CMD, data["seeds"], data["duration_s"], None, stored=ns2_side)
    assert [r.direction for r in rows] == list(ns2_side.runs[0])
    for row in rows:
        v = row.verdict()
        assert v["loss_ok"], (row.direction, v)
        assert v["delay_ok"], (row.direction, v)


def test_stored_result_is_small_and_covers_the_regimes():
    assert STORED.stat().st_size < 16_000
    cases = _stored_cases()
    assert [c.name for c, _side in cases] == list(compare.STORED)
    assert {c.setup(CMD, 1, 1.0).ways for c, _side in cases} == {"both", "m2s"}
    assert [c.options for c, _side in cases] == [c.options for c in compare.CASES if c.name in compare.STORED]


def test_a_case_is_the_command_and_ns2_gets_its_scenario():
    c = next(c for c in compare.CASES if c.name == "paper-2w-250-25m-ph0-s6")
    scn = c.scenario(CMD, 3, 2.0)
    s = c.setup(CMD, 3, 2.0)
    assert (s.interval_s, s.duration_s, s.ways, s.s2m_phase, s.seed) == (4e-3, 2.0, "both", 0.0, 3)
    assert s.cfg == scn.channel and s.cfg.radio.sigma_dB == 6.0 and s.cfg.radio.d_m == 25.0
    assert s.payload_B == scn.traffic.payload_B + 28 == 78  # NS2's packetSize_ is the IP packet
    assert s.t_end_s - T0_S == pytest.approx(2.0 + compare.DRAIN_S)
    r = compare.run_command(c, CMD, 3, 2.0)
    assert set(r.dirs) == {"m2s", "s2m"} and r.dirs["m2s"].sent == 500
    one = next(c for c in compare.CASES if c.name == "paper-s2m-1k-45m")
    assert one.setup(CMD, 1, 1.0).directions == ("s2m",)
    assert set(compare.run_command(one, CMD, 1, 0.5).dirs) == {"s2m"}


def test_script_carries_every_setting_in_ns2_units():
    cfg = ChannelConfig(model="dcf", radio=RadioParams(d_m=75.0, pt_mW=30.0, n=3.0))
    tcl = tcl_script(Ns2Setup(cfg, interval_s=2e-4, seed=7, s2m_phase=0.5), "x.tr")
    for line in ("$defaultRNG seed 7", "$prop seed predef 7", "$prop set pathlossExp_ 3.0",
                 "Phy/WirelessPhy set Pt_ 0.03", "Mac/802_11 set CWMin_ 1", "Mac/802_11 set CWMax_ 31",
                 "Mac/802_11 set ShortRetryLimit_ 2", "Mac/802_11 set RTSThreshold_ 10000",
                 "Mac/802_11 set dataRate_ 11000000.0", "LL set delay_ 2.5e-05", "-ifqLen 50",
                 "$n(1) set X_ 76.0", "$ns use-newtrace"):
        assert line in tcl, line
    assert "RXThresh_ 5.011872336272" in tcl  # -83 dBm in watts
    assert "Gt_ 1.584893" in tcl  # 2 dBi, linear as NS2 wants it
    assert "set c1 [flow 1 0 2 50 0.0002]" in tcl  # the s2m measured flow: node 1 -> 0, fid 2
    assert '$ns at 1.0001 "$c1 start"' in tcl  # half an interval after the master's
    one = tcl_script(Ns2Setup(cfg, ways="s2m"), "x.tr")
    assert "set c0 [flow 1 0 2 50 0.001]" in one and "flow 0 1" not in one


def test_trace_reader(tmp_path):
    lines = [
        "s -t 1.000000000 -Hs 0 -Hd -2 -Ni 0 -Nx 1.00 -Ny 1.00 -Nz 0.00 -Ne -1.000000 -Nl AGT -Nw --- -Ma 0 "
        "-Md 0 -Ms 0 -Mt 0 -Is 0.0 -Id 1.0 -It cbr -Il 50 -If 1 -Ii 40 -Iv 32 -Pn cbr -Pi 0 -Pf 0 -Po 0 ",
        "r -t 1.000353258 -Hs 1 -Hd -2 -Ni 1 -Nx 51.00 -Ny 1.00 -Nz 0.00 -Ne -1.000000 -Nl AGT -Nw --- -Ma 13a "
        "-Md 1 -Ms 0 -Mt 800 -Is 0.0 -Id 1.0 -It cbr -Il 50 -If 1 -Ii 40 -Iv 32 -Pn cbr -Pi 0 -Pf 1 -Po 0 ",
        "s -t 1.001000000 -Hs 0 -Hd -2 -Ni 0 -Nx 1.00 -Ny 1.00 -Nz 0.00 -Ne -1.000000 -Nl AGT -Nw --- -Ma 0 "
        "-Md 0 -Ms 0 -Mt 0 -Is 0.0 -Id 1.0 -It cbr -Il 50 -If 1 -Ii 41 -Iv 32 -Pn cbr -Pi 1 -Pf 0 -Po 0 ",
        "d -t 1.001025000 -Hs 0 -Hd -2 -Ni 0 -Nx 1.00 -Ny 1.00 -Nz 0.00 -Ne -1.000000 -Nl IFQ -Nw --- -Ma 0 "
        "-Md 0 -Ms 0 -Mt 800 -Is 0.0 -Id 1.0 -It cbr -Il 50 -If 1 -Ii 41 -Iv 32 -Pn cbr -Pi 1 -Pf 0 -Po 0 ",
        "s -t 0.100000000 -Hs 0 -Hd -2 -Ni 0 -Nx 1.00 -Ny 1.00 -Nz 0.00 -Ne -1.000000 -Nl AGT -Nw --- -Ma 0 "
        "-Md 0 -Ms 0 -Mt 0 -Is 0.1 -Id 1.1 -It cbr -Il 50 -If 0 -Ii 2 -Iv 32 -Pn cbr -Pi 0 -Pf 0 -Po 0 ",
    ]
    p = tmp_path / "t.tr"
    p.write_text("\n".join(lines) + "\n")
    flows = parse_trace(str(p))
    m = flows["m2s"]
    assert m.sent == 2 and m.delivered == 1 and m.queue_drops == 1  # the warm-up flow (fid 0) ignored
    assert m.delays_s() == pytest.approx([353.258e-6])
    assert m.send_times() - T0_S == pytest.approx([0.0, 1e-3])
    assert flows["s2m"].sent == 0


def test_explored_configurations_are_reproducible_and_not_the_tables():
    a, b = compare.explore_cases(8, 3), compare.explore_cases(8, 3)
    assert a == b and a != compare.explore_cases(8, 4)
    table = {c.options for c in compare.CASES}
    assert not any(c.options in table for c in a)
    for c in a:
        c.scenario(CMD, 1, 1.0)  # every drawn configuration is a valid command


@pytest.mark.slow
@pytest.mark.skipif(find_ns() is None, reason="ns (NS2 2.35) not installed; `make validate-ns2` installs it")
def test_live_ns2_sends_the_commands_instants_and_agrees():
    case = next(c for c in compare.CASES if c.name == "paper-2w-250-40m-s8")
    s = case.setup(CMD, 1, 1.0)
    flows = run_ns2(s).flows
    want = offer_times(case.scenario(CMD, 1, 1.0).traffic, 1.0)
    for d, label in ((Direction.M2S, "m2s"), (Direction.S2M, "s2m")):
        np.testing.assert_allclose(flows[label].send_times() - T0_S, want[d], rtol=0, atol=1e-9)
    rows = compare.run_case(case, CMD, [1, 2, 3], 3.0, compare.ns2_runner)
    for row in rows:
        v = row.verdict()
        assert v["loss_ok"] and v["delay_ok"], (row.direction, v)


def test_python_m_netem_ns2_points_to_the_teleop_command(capsys):
    from netem.ns2.__main__ import main

    assert main(["cases"]) == 2
    assert "teleop ns2" in capsys.readouterr().err


def _seeds(mean_ms: float, sd_ms: float, n: int, shift: int = 0) -> np.ndarray:
    """``n`` made-up per-seed medians with exactly this mean and sample standard deviation."""
    z = np.roll(np.linspace(-1.0, 1.0, n), shift) ** 3 + np.linspace(-0.5, 0.5, n)
    z = (z - z.mean()) / z.std(ddof=1)
    return mean_ms + sd_ms * z


def test_the_delay_rule_allows_ns2s_own_spread_near_saturation_and_no_real_offset():
    """Issue 27, item 17. Two-way 1 kHz near the medium's capacity, 10 seeds each: NS2 25.85 +- 1.60
    ms, dcf 26.78 +- 0.96 ms (+3.6 %): NS2's seeds alone move the mean by more than that."""
    ns2, dcf = _seeds(25.85, 1.60, 10), _seeds(26.78, 0.96, 10, shift=3)
    v = compare.delay_criterion(ns2, dcf)
    assert v["ns2_p50_ms"] == pytest.approx(25.85) and v["d_p50_ms"] == pytest.approx(0.93)
    assert v["p50_se_ms"] == pytest.approx(1.60 * np.sqrt(2 / 10))
    assert v["p50_bound_ms"] == pytest.approx(3 * 1.60 * np.sqrt(0.2)) and v["ok"]  # 2.15 ms, 8.3 %
    # a real 15 % offset with a tight spread fails...
    tight = compare.delay_criterion(_seeds(26.0, 0.2, 5), _seeds(29.9, 0.2, 5, shift=1))
    assert tight["p50_bound_ms"] == pytest.approx(0.05 * 26.0) and not tight["ok"]
    # ...and so does one behind the saturated spread, which ten seeds' range (the old spread term,
    # 19 % of the delay here) let through
    assert np.ptp(ns2) > 0.15 * 25.85
    assert not compare.delay_criterion(ns2, _seeds(25.85 * 1.15, 0.96, 10, shift=3))["ok"]
    # NaN (a seed with no delivery) is left out; without spread the 5 % floor judges alone
    v = compare.delay_criterion([10.0, np.nan, 10.0], [10.4, 10.4])
    assert v["ns2_p50_ms"] == 10.0 and v["p50_se_ms"] == 0.0 and v["p50_bound_ms"] == pytest.approx(0.5) and v["ok"]


def test_a_case_near_saturation_runs_more_seeds_on_both_sides():
    near = next(c for c in compare.CASES if c.name == "paper-2w-1k-25m")  # needs ~139 % of the medium
    light = next(c for c in compare.CASES if c.name == "paper-2w-250-40m-s8")  # ~56 %, no queue drops
    seen: list[int] = []

    def ns2(setup):  # a stand-in for NS2: the command's own result for the seed
        seen.append(setup.seed)
        return 0.0, compare.run_command(near if setup.label == near.name else light, CMD, setup.seed, 0.2).dirs

    rows = compare.run_case(near, CMD, [1, 2, 3], 0.2, ns2)
    assert seen == list(range(1, compare.SATURATED_SEEDS + 1)) == list(range(1, 11))
    assert rows[0].verdict()["seeds"] == (10, 10)
    seen.clear()
    assert compare.run_case(light, CMD, [1, 2, 3], 0.2, ns2)[0].verdict()["seeds"] == (3, 3) and seen == [1, 2, 3]
    # a queue that filled makes a case near saturation whatever the load estimate said
    full = compare.Side([{"m2s": compare.DirResult(100, 90, 4, 6, np.zeros(0))}])
    assert not compare.near_saturation(light, CMD, 0.2) and compare.near_saturation(light, CMD, 0.2, full)


def test_background_stations_in_the_script_where_dcf_puts_them():
    """One node per background station at dcf's position (netem.models.dcf.positions), a warm-up
    flow, then its CBR flow to its destination with flow id 10 + station; a saturated one at twice
    the rate its MAC can serve; a Poisson group is refused (no such source written)."""
    from common.errors import ConfigError
    from netem.config import StationGroup
    from netem.ns2.script import BG_FID0, saturating_interval_s

    groups = (StationGroup(count=2, traffic="cbr", rate_hz=25.0, packet_B=1000, offset_m=3.0),
              StationGroup(count=1, traffic="saturated", to="slave", packet_B=500))
    cfg = ChannelConfig(model="dcf", radio=RadioParams(d_m=40.0), stations=groups)
    tcl = tcl_script(Ns2Setup(cfg), "x.tr")
    assert "create-god 5" in tcl
    assert "$n(2) set X_ 21.0; $n(2) set Y_ 4.0" in tcl and "$n(3) set Y_ 5.0" in tcl  # 1 m apart
    assert f"set b2 [flow 2 0 {BG_FID0 + 2} 1000 0.04]" in tcl
    assert '$ns at 1.02 "$b3 start"' in tcl  # staggered over one interval, as dcf staggers them
    assert f"set b4 [flow 4 1 {BG_FID0 + 4} 500 {saturating_interval_s(cfg.mac, 500)!r}]" in tcl
    poisson = ChannelConfig(model="dcf", stations=(StationGroup(traffic="poisson", rate_hz=5.0),))
    with pytest.raises(ConfigError, match="Poisson"):
        tcl_script(Ns2Setup(poisson), "x.tr")


def test_contention_cases_are_the_issue_s_and_leave_the_table_alone():
    names = [c.name for c in compare.CONTENTION_CASES]
    for n in (1, 2, 5, 10):
        assert f"bg{n}-ns2-1w-250-30m" in names and f"bg{n}-ns2-2w-250-30m" in names
    assert len(compare.CASES) == 26 and not set(names) & {c.name for c in compare.CASES}
    for c in compare.CONTENTION_CASES:
        assert c.scenario(CMD, 1, 1.0).channel.stations  # every one a valid command with stations


@pytest.mark.slow
@pytest.mark.skipif(find_ns() is None, reason="ns (NS2 2.35) not installed; `make validate-ns2` installs it")
@pytest.mark.parametrize("name", ["bg5-ns2-2w-250-30m", "bg2-paper-2w-250-30m"])
def test_live_ns2_with_contending_stations_agrees(name):
    case = next(c for c in compare.CONTENTION_CASES if c.name == name)
    for row in compare.run_case(case, CMD, [1, 2, 3], 5.0, compare.ns2_runner):
        v = row.verdict()
        assert v["loss_ok"] and v["delay_ok"], (row.direction, v)
