"""bench/chain_floor.py, the bare three-process chain `make bench` measures the testbed's timing
against: it runs the testbed's placement and schedule and accounts for every datagram (its
timing figures belong to the bench, not to an assert)."""

from __future__ import annotations

import pytest

from bench.chain_floor import chain_floor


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
