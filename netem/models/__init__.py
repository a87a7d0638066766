"""Channel models, chosen by name (python-can's backend registry).

Each entry maps a name to a factory ``(cfg: ChannelConfig, rngs: dict[Direction, Generator],
rate_hz: float) -> ChannelModel``. Per-direction generators keep one direction's fates
independent of the other direction's traffic, so the real-time netem (which sees the two
directions interleaved by the kernel) and the virtual-time twin draw the same fates.

A factory's module is imported when the model is first asked for, not with this package: ``dcf``
brings numba (~0.3-0.5 s of imports and cache loading), which a ``phy`` run must not pay for.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Mapping

# name -> (module, factory)
_FACTORIES = {
    "ideal": ("netem.models.simple", "make_ideal"),
    "delay": ("netem.models.simple", "make_delay"),
    "bernoulli": ("netem.models.simple", "make_bernoulli"),
    "phy": ("netem.models.phy", "make_phy"),
    "retry": ("netem.models.retry", "make_retry"),
    "burst": ("netem.models.burst", "make_burst"),
    "dcf": ("netem.models.dcf", "make_dcf"),
    "trace": ("netem.models.trace", "make_trace"),
}


class _Registry(Mapping[str, Callable]):
    """A read-only name -> factory mapping that imports a factory's module on first use."""

    def __getitem__(self, name: str) -> Callable:
        module, attr = _FACTORIES[name]
        return getattr(importlib.import_module(module), attr)

    def __iter__(self) -> Iterator[str]:
        return iter(_FACTORIES)

    def __len__(self) -> int:
        return len(_FACTORIES)


REGISTRY: Mapping[str, Callable] = _Registry()
