"""``dcf`` against NS2 2.35: a stored NS2 result (no ``ns`` needed) and the tool's own pieces.

tests/data/ns2/small.json was written once by ``python -m netem.ns2 store`` (NS2 2.35, Debian
package ns2 2.35+dfsg): three cases, three seeds each, 3 s of measured traffic. The agreement rule
is the validation's (netem/ns2/compare.py): mean delivered loss within max(2 pp, NS2's range over
its seeds), median delay within max(5 %, NS2's range). The full table is docs/ns2-validation.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from netem.config import ChannelConfig, RadioParams
from netem.ns2 import compare
from netem.ns2.drive import cbr_times, run_dcf
from netem.ns2.runner import find_ns
from netem.ns2.script import T0_S, Ns2Setup, tcl_script
from netem.ns2.trace import parse_trace

STORED = Path(__file__).parent / "data" / "ns2" / "small.json"


def _stored_cases():
    _data, cases = compare.load_stored(str(STORED))
    return cases


@pytest.mark.parametrize("case", _stored_cases(), ids=lambda c: c[0].name)
def test_dcf_agrees_with_stored_ns2_result(case):
    c, cfg, ns2_side = case
    data, _ = compare.load_stored(str(STORED))
    rows = compare.run_case(c, data["seeds"], data["duration_s"], None, stored=ns2_side, cfg=cfg)
    for row in rows:
        v = row.verdict()
        assert v["loss_ok"], (row.direction, v)
        assert v["delay_ok"], (row.direction, v)


def test_stored_result_is_small_and_covers_the_regimes():
    assert STORED.stat().st_size < 16_000
    names = [c.name for c, _cfg, _side in _stored_cases()]
    assert names == list(compare.STORED)
    ways = {c.two_way for c, _cfg, _side in _stored_cases()}
    assert ways == {True, False}


def test_script_carries_every_setting_in_ns2_units():
    cfg = ChannelConfig(model="dcf", radio=RadioParams(d_m=75.0, pt_mW=30.0, n=3.0))
    tcl = tcl_script(Ns2Setup(cfg, interval_s=2e-4, seed=7), "x.tr")
    for line in ("$defaultRNG seed 7", "$prop seed predef 7", "$prop set pathlossExp_ 3.0",
                 "Phy/WirelessPhy set Pt_ 0.03", "Mac/802_11 set CWMin_ 1", "Mac/802_11 set CWMax_ 31",
                 "Mac/802_11 set ShortRetryLimit_ 2", "Mac/802_11 set RTSThreshold_ 10000",
                 "Mac/802_11 set dataRate_ 11000000.0", "LL set delay_ 2.5e-05", "-ifqLen 50",
                 "$n(1) set X_ 76.0", "$ns use-newtrace"):
        assert line in tcl, line
    assert "RXThresh_ 5.011872336272" in tcl  # -83 dBm in watts
    assert "Gt_ 1.584893" in tcl  # 2 dBi, linear as NS2 wants it
    assert "set c1 [flow 1 0 2 50 0.0002]" in tcl  # the s2m measured flow: node 1 -> 0, fid 2


def test_cbr_times_are_ns2s():
    s = Ns2Setup(ChannelConfig(model="dcf"), interval_s=1e-3, duration_s=0.01)
    t = cbr_times(s)
    assert len(t) == 10 and t[0] == 0.0
    assert np.allclose(np.diff(t), 1e-3, atol=1e-12)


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


def test_dcf_driver_batch_equals_incremental():
    c = compare.CASES[0]
    s = c.setup(3, 0.5)
    a, b = run_dcf(s, 3), run_dcf(s, 3, batch=True)
    for d in s.directions:
        assert a.dirs[d].delivered == b.dirs[d].delivered
        assert np.array_equal(a.dirs[d].delays_s, b.dirs[d].delays_s)


@pytest.mark.slow
@pytest.mark.skipif(find_ns() is None, reason="ns (NS2 2.35) not installed; `make validate-ns2` installs it")
def test_live_ns2_agrees_on_a_saturated_two_way_link():
    case = next(c for c in compare.CASES if c.name == "paper-2w-1ms-25m")
    rows = compare.run_case(case, [1, 2, 3], 3.0, compare.ns2_runner)
    for row in rows:
        v = row.verdict()
        assert v["loss_ok"] and v["delay_ok"], (row.direction, v)
