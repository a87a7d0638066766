"""testbed/heap.py: with the twin's request made, a freed trial's memory is reused, not faulted in
again (the ~800 page faults a 10 s trial paid; bench/bench_twin.py)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

# Allocates and frees a trial's worth of arrays twice (1 MB of rows, a dozen 80 kB temporaries),
# and counts the minor page faults of the second round: with malloc keeping what it freed, that
# round touches only pages it already had.
_PROBE = """
import json, resource, sys
import numpy as np
if sys.argv[1] == "keep":
    from testbed.heap import keep_freed_memory
    assert keep_freed_memory() and keep_freed_memory()  # agreed, and once is enough
def trial():
    rows = np.ones((10_000, 13))
    tmp = [np.ones(10_000) for _ in range(12)]
    return float(rows.sum() + sum(t.sum() for t in tmp))
trial()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    trial()
print(json.dumps(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before))
"""


def _faults(mode: str) -> int:
    p = subprocess.run([sys.executable, "-c", _PROBE, mode], capture_output=True, text=True, timeout=60, check=True)
    return int(json.loads(p.stdout))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="mallopt is glibc's")
def test_a_freed_trial_is_reused_not_faulted_in_again() -> None:
    fresh, kept = _faults("default"), _faults("keep")
    # ten rounds of ~2 MB each: ~5000 faults when every round gets fresh pages
    assert fresh > 2000, fresh
    assert kept < fresh / 20, (kept, fresh)
