"""The dashboard's running indices, from the master's trace as it is written.

The index definition itself (testbed/indices.py `IndexAccumulator`: the twin's, for a record that
comes in pieces) on the master's view -- x_m against the x_s* it holds, F_m/H against the F_s* it
holds -- read from the trace's blocks (common/records.py) at each of the master's status lines.
The orchestrator does it, so the master's real-time thread does none of it (a batch of rows cost
it ~0.3 ms at every flush at 5 kHz, in numpy, on the vCPU the three share: docs/realtime.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.errors import InputFileError
from common.records import BlockTail, block_path
from testbed.indices import IndexAccumulator, IndexParams

_COLUMNS = ("t_s", "xm_m", "xs_rx_m", "fm_N", "fs_rx_N")


class RunningIndices:
    """``update()``: the indices of the master's view so far (None until there is a window)."""

    def __init__(self, trace_csv: Path, H: float, params: IndexParams) -> None:
        self.tail = BlockTail(block_path(trace_csv))
        self.acc = IndexAccumulator(H, params)

    def update(self) -> dict[str, float] | None:
        rows = self.tail.read_new()
        if rows is not None and len(rows):
            assert self.tail.head is not None
            columns = self.tail.head["columns"]
            t, xm, xs, fm, fs = (rows[:, columns.index(c)] for c in _COLUMNS)
            held = ~np.isnan(xs)  # nothing received yet: no error to integrate
            if held.any():
                self.acc.add(t[held], xm[held], xs[held], fm[held], fs[held])
        try:
            return self.acc.result().as_dict()
        except InputFileError:  # no window yet
            return None
