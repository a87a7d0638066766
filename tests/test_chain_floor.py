"""bench/chain_floor.py, the bare three-process chain `make bench` measures the testbed's timing
against: it runs the testbed's placement and schedule and accounts for every datagram (its
timing figures belong to the bench, not to an assert)."""

from __future__ import annotations

import pytest

from bench.chain_floor import chain_floor, late_share_criterion


@pytest.mark.parametrize("wait", [True, False])
def test_the_bare_chain_relays_every_tick_of_both_sides(testbed_ports, wait):
    out = chain_floor(1000.0, 0.3, wait=wait, ports_=tuple(testbed_ports))
    assert out["master"]["ticks"] == out["slave"]["ticks"] == 300
    assert out["netem"]["relayed"] == 600  # each side's every tick, through the relay, none lost
    assert out["netem"]["scheduling"] in ("fifo:3", "normal")
    assert 0.0 <= out["late_share"] <= 1.0 and out["cpu_cores"] > 0
    if not wait:
        assert out["master"]["waits"] == out["slave"]["waits"] == 0


def test_work_put_back_in_is_spent_at_every_tick(testbed_ports):
    """``work_us`` reaches the tickers and the relay: 2 ms of work per tick at 1 kHz makes every
    tick a period late (the work is wall time too, so this holds on any host), and the relay,
    slowed by its own, still forwards every datagram."""
    out = chain_floor(1000.0, 0.1, wait=True, ports_=tuple(testbed_ports), work_us=(2000.0, 100.0))
    assert out["master"]["ticks"] == out["slave"]["ticks"] == 100
    assert out["master"]["late_ticks"] == out["slave"]["late_ticks"] == 100 and out["late_share"] == 1.0
    assert out["netem"]["relayed"] == 200


def test_the_5khz_late_tick_target_is_a_ratio_to_the_bare_chain_of_the_same_runs():
    """Issue 27, item 16: on a 2-vCPU VM whose bare chain is 1.0-1.5 % late, a testbed at 0.8-1.7 %
    costs what the design costs there, and meets the target an absolute "< 1 %" said it missed."""
    c = late_share_criterion([0.008, 0.013, 0.017, 0.011, 0.015], [0.010, 0.012, 0.015, 0.013, 0.011])
    assert c["testbed"] == pytest.approx(0.013) and c["floor"] == pytest.approx(0.012)
    assert c["ratio"] == pytest.approx(0.013 / 0.012) and c["bound"] == pytest.approx(1.5 * 0.012 + 0.001)
    assert c["ok"] and c["runs"] == (5, 5)
    # twice the chain's late ticks is the testbed's own cost, however low both are
    assert not late_share_criterion([0.006, 0.007, 0.0065], [0.003, 0.0032, 0.0028])["ok"]
    # at the bound exactly: met; one tick in 10 000 more: missed
    assert late_share_criterion([0.004], [0.002])["ok"]
    assert not late_share_criterion([0.0041], [0.002])["ok"]


def test_the_late_tick_target_takes_medians_and_allows_noise_over_a_silent_chain():
    # one run with a 32 ms host stall in it (160 ticks of 20 000) moves no median
    assert late_share_criterion([0.003, 0.011, 0.0035], [0.003, 0.0025, 0.0028])["ok"]
    # a quiet host's chain with no late tick: a ratio does not exist, the slack judges alone
    c = late_share_criterion([0.0004, 0.0009, 0.0], [0.0, 0.0, 0.0])
    assert c["ratio"] is None and c["bound"] == pytest.approx(0.001) and c["ok"]
    assert not late_share_criterion([0.002, 0.0015, 0.003], [0.0, 0.0, 0.0])["ok"]
    with pytest.raises(ValueError):
        late_share_criterion([], [0.01])
