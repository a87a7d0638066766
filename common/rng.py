"""Named, independent random streams from one seed.

Every consumer gets its own ``numpy.random.Generator`` derived from (seed, fixed stream index), so
adding draws to one stream (say, a longer operator script) never shifts another (the channel's
packet fates). Indices are fixed forever: append new names, never reorder.
"""

from __future__ import annotations

import numpy as np

STREAMS = ("operator", "channel_m2s", "channel_s2m", "mac", "sweep")


def stream(seed: int, name: str) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(STREAMS.index(name),))))
