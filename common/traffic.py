"""The traffic of the bilateral loop (the ``traffic`` block), defined once for every shell.

Both cores tick at ``rate_hz`` (the control rate): the master at ``k / rate_hz``, the slave
``slave_phase`` of a period later, at ``(k + slave_phase) / rate_hz`` (computed as ``t0 + k *
period``, the cores' own expression). Each tick of a sending station offers one datagram;
``directions`` says which stations send (``both``; ``m2s``: the master only, no force feedback;
``s2m``: the slave only). One rate serves both directions on purpose: a datagram is a core's
state at its tick, so a direction cannot send faster or slower than its core ticks.

One packet size: ``payload_B`` is the UDP payload of every datagram. What a link carries follows
from it with the headers explicit: the IP packet is ``payload_B + 8 (UDP) + 20 (IPv4)`` bytes
(`ip_packet_B`); that is NS2's packet ``size`` (an NS2 UDP agent adds no headers of its own, so
NS2's CBR ``packetSize_`` *is* the IP packet), which the 802.11 models give ``channel.mac.packet_B``
and put 34 B of MAC header + FCS and the PLCP preamble around (netem/mac_params.py).

The twin, the real-time testbed and ``teleop channel`` all read it from here. In the real-time
testbed it is also the length of the datagrams on the sockets: the 48-byte state message, then
zero padding up to ``payload_B`` (common/wire.py), so what the model charges airtime for is what
the processes send. That needs ``payload_B >= 48``, which `teleop run` (testbed/nodes.py
``check_packet_size``) checks; the twin and ``teleop channel`` only model the size and take any.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from common.schema import spec

UDP_HEADER_B = 8
IPV4_HEADER_B = 20
DIRECTION_LABELS = ("m2s", "s2m")
#: How long the channel runs past the traffic's last offer, in the real-time netem and in
#: `teleop channel` alike (what is still queued then is in flight, not delivered later).
DRAIN_S = 0.25
#: Instants closer than this count as one, in the twin and in the receivers of the testbed alike:
#: t0 + 5 ms of delay and the tick k * 1 ms it lands on differ only by float rounding, and must not
#: slip a whole tick apart.
SIMULTANEOUS_S = 1e-12


def tick_times(t0_s: float, period_s: float, t_end_s: float, k0: int = 0, n_max: int | None = None) -> np.ndarray:
    """A core's tick instants ``t0 + k * period`` from tick ``k0`` on, before ``t_end_s`` (less
    `SIMULTANEOUS_S`: k * period a rounding error short of the end is not a tick), computed with
    the cores' own float expression (master/core.py, slave/core.py), so they are the same floats;
    at most ``n_max`` of them (the netem plans a chunk at a time: not the rest of the run each time)."""
    n = max(0, math.ceil((t_end_s - t0_s) / period_s) - k0 + 1)
    if n_max is not None:
        n = min(n, n_max)
    # t0 + k * period in one array (k exact as a float up to 2**53: the same floats as int k's)
    t = np.arange(k0, k0 + n, dtype=np.float64)
    np.add(t0_s, np.multiply(t, period_s, out=t), out=t)
    return t[:int(np.searchsorted(t, t_end_s - SIMULTANEOUS_S, "left"))]  # ascending: those before it


@dataclass(frozen=True)
class TrafficParams:
    rate_hz: float = field(default=1000.0, metadata=spec(
        gt=0, le=20000, doc="ticks/s of both cores = packets/s of each sending direction"))
    payload_B: int = field(default=50, metadata=spec(
        ge=1, doc="UDP payload of each datagram; the IP packet is 28 B more (Table IV: 50); teleop run needs >= 48"))
    slave_phase: float = field(default=0.5, metadata=spec(ge=0, lt=1, doc="slave tick offset, in periods"))
    directions: Literal["both", "m2s", "s2m"] = field(
        default="both", metadata=spec(doc="which stations send: both, m2s (master only) or s2m (slave only)"))

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def slave_t0_s(self) -> float:
        """The slave's first tick. Half a period after the master's by default, so a master packet
        (~0.1-0.2 ms on loopback) reaches the slave before the tick that uses it, and the reply
        reaches the master before its next tick: the real-time testbed then has the twin's
        information flow (one period round trip), instead of losing a tick to the race. It also
        keeps the two stations of an 802.11 link from contending at the same instants."""
        return self.slave_phase * self.period_s

    @property
    def ip_packet_B(self) -> int:
        """The IP packet a datagram makes: what an 802.11 MAC (and NS2's ``size``) carries."""
        return self.payload_B + UDP_HEADER_B + IPV4_HEADER_B

    def sends(self, label: str) -> bool:
        """Whether direction ``label`` (m2s or s2m) carries traffic."""
        return self.directions in ("both", label)

    @property
    def sending(self) -> tuple[str, ...]:
        """The labels of the directions that send, m2s first."""
        return tuple(d for d in DIRECTION_LABELS if self.sends(d))

    def t0_s(self, label: str) -> float:
        """The first tick of the station sending in direction ``label``."""
        return 0.0 if label == "m2s" else self.slave_t0_s
