"""A study on a recorded link: its trials are blocks of the trace (testbed/repetitions.py), not seeds.

The trace here is made of two halves with very different loss, so the blocks differ as recorded
and an interval across them must show it; a trace study must be deterministic; a study asking more
blocks than the trace holds is refused; a non-pf scheme replays the same fates.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from analysis.executors import SerialExecutor
from analysis.loss_application import LossApplication
from analysis.thresholds import Plan, find_thresholds, mean_ci
from common.errors import ConfigError
from testbed.repetitions import repetitions
from testbed.scenario import load_scenario

BLOCK_S = 2.0
RATE_HZ = 1000  # S3's


@pytest.fixture
def halves(tmp_path):
    """8 s at 1000 packets/s, 2 ms one way: no loss for 4 s, then 2 of every 5 packets lost."""
    rows = ["seq,t_send_s,t_recv_s"]
    for k in range(int(4 * BLOCK_S * RATE_HZ)):
        lost = k >= 2 * BLOCK_S * RATE_HZ and k % 5 < 2
        rows.append(f"{k},{k / RATE_HZ:.6f},{'lost' if lost else f'{k / RATE_HZ + 0.002:.6f}'}")
    p = tmp_path / "halves.csv"
    p.write_text("\n".join(rows) + "\n")
    return p


def _sets(path, *more):
    return ["channel.model=trace", f"channel.trace.path={path}", *more]


def test_the_trials_of_a_trace_study_are_its_disjoint_blocks_and_a_longer_study_is_refused(halves):
    scn = load_scenario("S3", _sets(halves), duration_s=BLOCK_S)
    reps = repetitions(scn, 1, 4, BLOCK_S)
    d = reps.describe()
    assert d["kind"] == "blocks" and d["blocks_held"] == 4 and d["offsets_s"] == [0.0, 2.0, 4.0, 6.0]
    assert reps.seeds == [1, 2, 3, 4] and not reps.repeats
    with pytest.raises(ConfigError, match="holds 4 block"):
        repetitions(scn, 1, 5, BLOCK_S)
    looped = repetitions(load_scenario("S3", _sets(halves, "channel.trace.end=loop"), duration_s=BLOCK_S), 1, 6,
                         BLOCK_S)
    assert [r.block for r in looped.trials] == [0, 1, 2, 3, 0, 1] and looped.repeats
    assert "blocks repeat" in looped.text()
    # a drawn channel: seeds, as before
    assert repetitions(load_scenario("S3", duration_s=BLOCK_S), 7, 3, BLOCK_S).seeds == [7, 8, 9]


def _sim(*argv, cwd):
    return subprocess.run([sys.executable, "-m", "teleop", "sim", "S3", "--duration", str(BLOCK_S), *argv],
                          cwd=cwd, capture_output=True, text=True, timeout=120)


def test_teleop_sim_on_a_trace_gives_the_interval_across_its_blocks_as_recorded(halves, tmp_path):
    argv = ["--trials", "4", "--json", *(a for s in _sets(halves, "control.scheme=wave") for a in ("--set", s))]
    r = _sim(*argv, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    per = [t["loss"] for t in out["trials"]]
    # blocks 0, 1 are the clean half, 2, 3 the lossy one (400 of every 1000 lost): as recorded
    assert [p["m2s"] for p in per] == [0.0, 0.0, 0.4, 0.4] and [p["s2m"] for p in per] == [0.0, 0.0, 0.4, 0.4]
    assert out["loss"]["m2s"] == mean_ci([0.0, 0.0, 0.4, 0.4]) | {"ci": out["loss"]["m2s"]["ci"]}
    lo, hi = out["loss"]["m2s"]["ci"]
    assert lo < 0.0 < 0.4 < hi  # n = 4, sd 0.23: the interval spans both halves
    assert out["repetitions"]["offsets_s"] == [0.0, 2.0, 4.0, 6.0] and out["scheme"]["name"] == "wave"
    # deterministic: the same study again gives the same trials, index for index
    again = json.loads(_sim(*argv, cwd=tmp_path).stdout)
    assert [t["indices"] for t in again["trials"]] == [t["indices"] for t in out["trials"]]
    refused = _sim(*argv[:1], "5", *argv[2:], cwd=tmp_path)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1 and "holds 4 block(s)" in refused.stderr


def test_teleop_thresholds_on_a_trace_adds_its_loss_on_top_and_its_interval_is_across_blocks(halves):
    sets = _sets(halves, "control.scheme=wave")
    scn = load_scenario("S3", sets, duration_s=BLOCK_S)
    plan = Plan("S3", overrides=tuple(sets), methods=("stepped",), trials=4, levels=(0.0, 0.3), trial_s=BLOCK_S,
                loss=LossApplication(on_trace=True), system=scn)
    res = find_thresholds(plan, scn.indices.thresholds, SerialExecutor())
    st = res["methods"]["stepped"]
    assert st["repetitions"]["offsets_s"] == [0.0, 2.0, 4.0, 6.0]
    # the lossy blocks' curves are not the clean blocks': the trials are the trace's, not copies
    curves = np.array(st["curves"]["iae_x"]["per_trial"])
    assert curves[2, 0] > curves[0, 0] and curves[3, 0] > curves[1, 0]
    f = st["F_M"]
    assert f["n"] == 4 and f["mean"] == pytest.approx(np.mean([0.3 if v is None else v for v in f["per_trial"]]))
    assert find_thresholds(plan, scn.indices.thresholds, SerialExecutor()) == res  # deterministic


def test_the_added_loss_on_a_trace_is_drawn_on_top_of_its_fates_and_none_at_zero(halves):
    from netem.channel_sim import run_channel
    from netem.link import Direction

    def stats(*more, seed=1):
        scn = load_scenario("S3", _sets(halves, *more), duration_s=4 * BLOCK_S)
        return run_channel(scn.channel, scn.traffic, seed, 4 * BLOCK_S).model.stats[Direction.M2S]

    assert stats().lost == {"phy": 1600}
    st = stats("channel.loss=0.25")
    added = st.lost["added"]
    assert st.lost["phy"] == 1600 and abs(added - 0.25 * 6400) < 4 * np.sqrt(6400 * 0.25 * 0.75)
    assert stats("channel.loss=0.25", seed=2).lost["added"] != added  # the seed draws it
