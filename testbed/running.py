"""The dashboard's running indices, from the master's trace as it is written.

The index definition itself (testbed/indices.py `IndexAccumulator`: the twin's, for a record that
comes in pieces) on the master's view -- x_m against the x_s* it holds, F_m/H against the F_s* it
holds -- read from the trace's blocks (common/records.py) at each of the master's status lines.
The orchestrator does it, so the master's real-time thread does none of it (a batch of rows cost
it ~0.3 ms at every flush at 5 kHz, in numpy, on the vCPU the three share: docs/realtime.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from common.errors import InputFileError
from common.records import block_path
from testbed.indices import IndexAccumulator, IndexParams

_COLUMNS = ("t_s", "xm_m", "xs_rx_m", "fm_N", "fs_rx_N")


class RunningIndices:
    """``update()``: the indices of the master's view so far (None until there is a window)."""

    def __init__(self, trace_csv: Path, H: float, params: IndexParams) -> None:
        self.blocks = block_path(trace_csv)
        self.acc = IndexAccumulator(H, params)
        self._at: int | None = None  # where the next row starts in the block file (after the header)
        self._pick: list[int] = []
        self._width = 0

    def update(self) -> dict[str, float] | None:
        rows = self._new_rows()
        if rows is not None and len(rows):
            t, xm, xs, fm, fs = (rows[:, i] for i in self._pick)
            held = ~np.isnan(xs)  # nothing received yet: no error to integrate
            if held.any():
                self.acc.add(t[held], xm[held], xs[held], fm[held], fs[held])
        try:
            return self.acc.result().as_dict()
        except InputFileError:  # no window yet
            return None

    def _new_rows(self) -> np.ndarray | None:
        try:
            with self.blocks.open("rb") as fh:
                if self._at is None:
                    head = fh.readline()
                    if not head.endswith(b"\n"):
                        return None
                    columns = json.loads(head)["columns"]
                    self._pick = [columns.index(c) for c in _COLUMNS]
                    self._width = len(columns)
                    self._at = len(head)
                fh.seek(self._at)
                data = fh.read()
        except (OSError, ValueError, KeyError):
            return None  # not written yet, or gone (the process wrote its CSV): nothing new
        n = len(data) // (8 * self._width)  # whole rows only: the rest is still being written
        self._at += n * 8 * self._width
        return np.frombuffer(data[:n * 8 * self._width], np.float64).reshape(n, self._width)
