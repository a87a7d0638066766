"""Where the testbed's three processes run: which vCPUs they share, decided from how often they wake.

On these VMs a wake-up is what costs (docs/realtime.md), so the placement follows the wake-up rate
the traffic and the channel imply (`wakeups_per_s`), unless ``realtime.placement`` says otherwise.
"""

from __future__ import annotations

import os

from common.roles import START_ORDER


def wakeups_per_s(rate_hz: float, on_arrival: bool) -> float:
    """How often the three processes wake: the master and the slave once per tick each, the netem
    once per datagram (each way), and once more per release when the channel holds frames."""
    return 2 * rate_hz + 2 * rate_hz * (1 if on_arrival else 2)


def placement_cpus(rt, rate_hz: float, on_arrival: bool = True) -> dict[str, set[int]] | None:
    """Which vCPUs each process runs on.

    On these VMs a wake-up is what costs (~30 us of CPU, ~40 us more when it crosses vCPUs), so the
    three share one vCPU at low rates: every hand-off is then a context switch instead of a
    cross-vCPU wake-up, and with the netem's hot thread above the others (SCHED_FIFO, or nice
    without the right to it) a datagram is relayed the moment it is sent (1 kHz, zero-delay
    channel: latency p50 21-26 us shared, 38-39 us spread). Above ``realtime.shared_max_wakeups``
    (10 000/s: 2.5 kHz each way) the master and the slave (which wake only on their own timers)
    share one vCPU and the netem gets the other: at 5 kHz, with the ticks compiled, the netem's
    housekeeping on the shared vCPU (at SCHED_FIFO) made 2.4-4.2 % of the ticks a period late,
    against 0.6-1.0 % with it apart, at the same CPU (0.34-0.41 core; docs/realtime.md,
    "Placement and priority"). A channel that holds frames makes the netem wake twice per packet,
    which spreads sooner. ``realtime.placement`` overrides; a user's taskset is respected."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    fits = wakeups_per_s(rate_hz, on_arrival) <= rt.shared_max_wakeups
    shared = rt.placement == "shared" or (rt.placement == "auto" and fits)
    if shared or len(cpus) < 2:
        return {r: {cpus[-1]} for r in START_ORDER}
    return {"master": {cpus[0]}, "slave": {cpus[0]}, "netem": {cpus[1]}}


def placement_warning(rt, rate_hz: float, on_arrival: bool) -> str | None:
    """A forced ``shared`` placement beyond the wake-up budget: the one vCPU will not keep up."""
    wakeups = wakeups_per_s(rate_hz, on_arrival)
    if rt.placement == "shared" and wakeups > rt.shared_max_wakeups:
        return (f"realtime.placement=shared: {wakeups:.0f} wake-ups/s on one vCPU, more than "
                f"realtime.shared_max_wakeups={rt.shared_max_wakeups:.0f}; expect more ticks to run late")
    return None
