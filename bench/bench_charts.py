"""`teleop thresholds` (stepped sweep, 10 trials per level) plus `teleop charts`: under 2 minutes.

The target is for the project's 2-core machine: the whole pipeline a user runs to get charts for
their system -- 20 constant-loss levels x 10 seeded 10 s trials in virtual time on every core, then
Table V, Fig. 11 and Fig. 2 -- must finish in 120 s. The first row reports the wall time against
that budget (ratio = wall / 120 s; met when the wall time is <= 120 s); the others give context.
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
import time
from pathlib import Path

from bench.report import Row

BUDGET_S = 120.0


@contextlib.contextmanager
def _all_cores():
    """Undo an earlier benchmark's pinning (bench_twin pins this process to one core) meanwhile."""
    if not hasattr(os, "sched_setaffinity"):
        yield
        return
    before = os.sched_getaffinity(0)
    with contextlib.suppress(OSError):
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, before)


def rows() -> list[Row]:
    with _all_cores():
        return _rows()


def _rows() -> list[Row]:
    from teleop.cli import main

    with tempfile.TemporaryDirectory(prefix="bench-charts-") as tmp:
        out = Path(tmp)
        sink = io.StringIO()
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(sink):
            rc1 = main(["thresholds", "S3", "--method", "stepped", "--trials", "10", "--json",
                        "--out", str(out / "th")])
        t1 = time.perf_counter()
        with contextlib.redirect_stdout(sink):
            rc2 = main(["charts", "--thresholds", str(out / "th" / "thresholds.json"), "--out", str(out / "charts"),
                        "--json"])
        t2 = time.perf_counter()
    if rc1 or rc2:
        raise RuntimeError(f"bench_charts: teleop exited with {rc1}, {rc2}")
    wall = t2 - t0
    trials = 20 * 10
    return [
        Row(f"thresholds (stepped, 20 levels x 10 trials of 10 s) + charts, wall, {os.cpu_count()} cores", wall,
            "s", "120 s target", BUDGET_S, target=f"<= {BUDGET_S:g}"),
        Row("  of which charts (Table V, Fig. 11 x2, Fig. 2; PNG+SVG)", t2 - t1, "s", "whole pipeline", wall),
        Row("  thresholds trial throughput", trials * 10.0 / (t1 - t0), "x", "real time", 1.0),
    ]
