"""The trial every study runs (``run_trial(keep_traces=False)``): folded segment by segment, with
shortcuts that must stay the full computation's numbers.

* without traces the summary is the one with traces (the pieces are the one run);
* with both measured shifts 0 the delay-aligned indices are reported as the paper's, not folded
  again: the folded ones are those very numbers;
* the energy audit's minimum is found without merging the two ports' ticks: it is the merged
  definition's (`stored_energy`) on any tick sets, interleaved or not, with equal instants or not;
* the offer order of the planned fates is a merge of the two cores' ticks: it is the sort it
  replaced;
* the index accumulator, in one piece, is `compute_indices` to the bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from common.traffic import SIMULTANEOUS_S, tick_times
from netem.link import Direction
from testbed.energy import audit, stored_energy, stored_energy_min
from testbed.indices import IndexAccumulator, IndexParams, compute_indices
from testbed.scenario import load_scenario
from testbed.twin import _alternate, _offer_positions, aligned_indices, indices_from_traces, run_trial

# 25 s: three segments (twin.SEGMENT_S = 10 s), so two boundaries are crossed
CASES = {
    "no delay": ["duration_s=25"],
    "phase 0": ["duration_s=25", "traffic.slave_phase=0"],
    "loss": ["duration_s=25", "channel.model=bernoulli", "channel.loss=0.3"],
    "4ch": ["duration_s=25", "control.scheme=4ch", "traffic.payload_B=56"],
    "delay": ["duration_s=25", "channel.model=delay", "channel.delay_s=0.0125"],
    "wave, delay": ["duration_s=25", "control.scheme=wave", "channel.model=delay", "channel.delay_s=0.03"],
}


def _close(a: dict, b: dict, rel: float) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], dict):
            _close(a[k], b[k], rel)
        elif isinstance(a[k], float):
            assert a[k] == pytest.approx(b[k], rel=rel, abs=1e-12), k
        else:
            assert a[k] == b[k], k


@pytest.mark.parametrize("sets", CASES.values(), ids=CASES.keys())
def test_a_trial_without_traces_is_the_trial_with_them(sets):
    scn = load_scenario("S3", sets)
    folded, kept = run_trial(scn, seed=3, keep_traces=False).summary(), run_trial(scn, seed=3).summary()
    assert folded["packets"] == kept["packets"]
    assert folded["region"] == kept["region"]
    # the same samples; only the sums' grouping differs across the boundaries
    _close(folded["indices"], kept["indices"], 1e-9)
    _close(folded["indices_aligned"], kept["indices_aligned"], 1e-9)  # a constant delay: the same shift
    _close(folded["energy"], kept["energy"], 1e-9)
    if "delay" in " ".join(sets):
        assert min(folded["indices_aligned"]["shift_s"].values()) > 0  # the shifted look-ups were exercised


@pytest.mark.parametrize("sets", [CASES["no delay"], CASES["phase 0"], CASES["loss"], CASES["4ch"]],
                         ids=["no delay", "phase 0", "loss", "4ch"])
def test_the_zero_shift_shortcut_is_the_folded_aligned_indices(sets, monkeypatch):
    from testbed import twin

    scn = load_scenario("S3", sets)
    monkeypatch.setattr(twin, "ALIGNED_SHORTCUT", False)
    folded = run_trial(scn, seed=2, keep_traces=False).summary()["indices_aligned"]
    monkeypatch.setattr(twin, "ALIGNED_SHORTCUT", True)
    short = run_trial(scn, seed=2, keep_traces=False).summary()
    assert folded["shift_s"] == {"m2s": 0.0, "s2m": 0.0}
    assert short["indices_aligned"] == folded  # to the bit, not approximately
    assert {k: v for k, v in folded.items() if k != "shift_s"} == short["indices"]


@pytest.mark.parametrize("sets", [["duration_s=4"], ["duration_s=4", "traffic.slave_phase=0"],
                                  ["duration_s=4", "channel.model=bernoulli", "channel.loss=0.3"]])
def test_aligned_indices_with_zero_shifts_are_the_papers_to_the_bit(sets):
    # what lets run_trial and the reference hand the paper's indices over as the aligned ones
    scn = load_scenario("S3", sets)
    res = run_trial(scn, seed=5)
    paper = indices_from_traces(scn, res.master, res.slave)
    assert aligned_indices(scn, res.master, res.slave, 0.0, 0.0) == paper
    assert aligned_indices(scn, res.master, res.slave, 0.0, 0.0, paper=paper) is paper
    assert aligned_indices(scn, res.master, res.slave, 0.004, 0.0, paper=paper) != paper


def _tick_sets() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    P = 1e-3
    rng = np.random.default_rng(11)
    tm = tick_times(0.0, P, 2.0)
    shared = np.sort(rng.choice(tm, 400, replace=False))
    return {
        "interleaved": (tm, tick_times(0.5 * P, P, 2.0)),  # the twin's: one slave tick per master tick
        "equal instants": (tm, tm.copy()),  # phase 0
        "one master tick more": (tm, tick_times(0.3 * P, P, 2.0 - 0.5 * P)),
        "some equal": (tm, np.sort(np.concatenate((shared, shared[:-1] + 0.4 * P)))),
        "slave first": (tm + 0.7 * P, tm),
        "random": (np.sort(rng.uniform(0, 2, 1500)), np.sort(rng.uniform(0, 2, 900))),
        "random, shared": (np.sort(np.concatenate((shared, rng.uniform(0, 2, 300)))), shared),
        "one master tick": (tm[:1], tm[:5] + 0.2 * P),
        "one slave tick": (tm[:5], tm[2:3]),
    }


def _powers(kind: str, n_m: int, n_s: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Port powers: random, or a channel that only fills (its minimum at the first instant, where
    counting a tick too few or too many at equal instants shows)."""
    if kind == "slave gives back":
        return np.zeros(n_m), np.full(n_s, -1.0)
    if kind == "master takes in":
        return np.ones(n_m), np.zeros(n_s)
    rng = np.random.default_rng(seed)
    return rng.normal(0, 1, n_m), rng.normal(0.01, 1, n_s)


@pytest.mark.parametrize("power", ["random", "slave gives back", "master takes in"])
@pytest.mark.parametrize("name", list(_tick_sets()))
def test_the_stored_energy_minimum_is_the_merged_definitions(name, power):
    tm, ts = _tick_sets()[name]
    pm, ps = _powers(power, len(tm), len(ts), len(name))
    want = float(stored_energy(tm, pm, ts, ps, 1e-3)[1].min())
    assert stored_energy_min(tm, pm, ts, ps, 1e-3) == want  # the same floats: the same minimum, to the bit
    # and where one port ticks twice at one instant (not a core's ticks) the merged definition is computed
    tm2, pm2 = np.sort(np.concatenate((tm, tm[:1]))), np.concatenate((pm, [0.3]))
    assert stored_energy_min(tm2, pm2, ts, ps, 1e-3) == float(stored_energy(tm2, pm2, ts, ps, 1e-3)[1].min())


def test_the_audit_of_no_tick_is_zero():
    assert stored_energy_min(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), 1e-3) is None
    empty = {k: np.zeros(0) for k in ("t_s", "fport_N", "vport_m_per_s")}
    assert audit(empty, empty, 1e-3).stored_min_J == 0.0


@pytest.mark.parametrize("name", list(_tick_sets()))
def test_the_offer_order_is_the_sort_it_replaced(name):
    tm, ts = _tick_sets()[name]
    t = np.concatenate((tm, ts))
    d = np.concatenate((np.full(len(tm), int(Direction.M2S)), np.full(len(ts), int(Direction.S2M))))
    order = np.lexsort((d, t))  # time order, the master's first at equal instants
    for alternating in (False, True) if _alternate(tm, ts) else (False,):
        pos_m, pos_s = _offer_positions(tm, ts, alternating)
        merged = np.empty(len(t))
        merged[pos_m], merged[pos_s] = tm, ts
        np.testing.assert_array_equal(merged, t[order])
        mine = np.zeros(len(t), dtype=bool)
        mine[pos_m] = True
        np.testing.assert_array_equal(mine, d[order] == int(Direction.M2S))
    assert _alternate(tm, ts) == (name in ("interleaved", "equal instants", "one master tick more"))


def test_the_offer_order_of_one_core_alone_is_its_ticks():
    tm = tick_times(0.0, 1e-3, 1.0)
    assert _offer_positions(tm, tm[:0], False) == (slice(0, len(tm)), slice(len(tm), len(tm)))
    assert _offer_positions(tm[:0], tm, True) == (slice(0, 0), slice(0, len(tm)))


@pytest.mark.parametrize("seed", range(6))
def test_the_accumulator_in_one_piece_is_compute_indices_to_the_bit(seed):
    # the accumulator shares the differences of t among its trapezoids and its rates: the same
    # expressions, so the same floats (any cut is held to rel 1e-9 in tests/test_indices.py)
    rng = np.random.default_rng(seed)
    n = 500
    t = np.cumsum(rng.uniform(1e-3, 2e-3, n))
    xm = np.cumsum(rng.normal(0, 1e-3, n) * (rng.random(n) < 0.3))
    xs = xm + rng.normal(0, 1e-4, n)
    fs = np.cumsum(rng.normal(0, 1, n) * (rng.random(n) < 0.3))
    fm = (fs + rng.normal(0, 1, n)) * 1e-3
    p = IndexParams()
    acc = IndexAccumulator(1e-3, p)
    acc.add(t, xm, xs, fm, fs)
    assert acc.result() == compute_indices(t, xm, xs, fm, fs, 1e-3, p)


@pytest.mark.parametrize("seed", range(20))
def test_tick_times_are_the_ticks_before_the_end(seed):
    rng = np.random.default_rng(seed)
    t0, period = float(rng.uniform(0, 1e-3)), float(rng.choice([1e-3, 2e-4, 1 / 3000]))
    k0 = int(rng.integers(0, 50))
    t_end = t0 + (k0 + int(rng.integers(0, 2000))) * period + float(rng.choice([0.0, 1e-13, 0.3 * period]))
    t = t0 + np.arange(k0, k0 + max(0, int(np.ceil((t_end - t0) / period)) - k0 + 1)) * period
    np.testing.assert_array_equal(tick_times(t0, period, t_end, k0), t[t < t_end - SIMULTANEOUS_S])
