"""Channel models, chosen by name (python-can's backend registry).

Each entry maps a name to a factory ``(cfg: ChannelConfig, rngs: dict[Direction, Generator],
rate_hz: float) -> ChannelModel``. Per-direction generators keep one direction's fates
independent of the other direction's traffic, so the real-time netem (which sees the two
directions interleaved by the kernel) and the virtual-time twin draw the same fates.
"""

from __future__ import annotations

from collections.abc import Callable

from netem.models.burst import make_burst
from netem.models.dcf import make_dcf
from netem.models.phy import make_phy
from netem.models.retry import make_retry
from netem.models.simple import make_bernoulli, make_delay, make_ideal

REGISTRY: dict[str, Callable] = {
    "ideal": make_ideal,
    "delay": make_delay,
    "bernoulli": make_bernoulli,
    "phy": make_phy,
    "retry": make_retry,
    "burst": make_burst,
    "dcf": make_dcf,
}
