"""`teleop schemes S3` with its defaults -- every combination, Bernoulli and dcf -- under 10 minutes.

The target is for the project's 2-core machine (issue 28): 38 combinations of scheme x loss handling
x send policy, each by the ramp, stepped and paper methods on Bernoulli loss (5 trials; 200 s ramp,
10 levels of 10 s, 10 s paper trials) and the stepped method in distance on dcf (8 distances x 3
trials of 10 s): 76 combination/channel results. The first row is the wall time against the 600 s
budget; the next give the cost per combination (and per channel) and the twin's throughput over
the whole run, in simulated seconds per wall second. The machine is shared: the load average
before and after the run is in the row's name (the noise of the figure: a neighbour taking a core
doubles it).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import tempfile
import time
from pathlib import Path

from bench.bench_charts import _all_cores
from bench.report import Row

BUDGET_S = 600.0


def rows() -> list[Row]:
    with _all_cores():
        return _rows()


def _sim_s(result: dict) -> dict[str, float]:
    """Simulated seconds of every trial the comparison ran, per channel (from its settings)."""
    st = result["settings"]
    levels = len(next(c for c in result["combinations"] if "bernoulli" in c["channels"])["channels"]["bernoulli"]
                 ["methods"]["stepped"]["loss"])
    per_b = st["trials"] * (st["ramp_s"] + levels * st["trial_s"] + st["trial_s"])
    per_d = st["dcf_trials"] * len(st["distances_m"]) * st["trial_s"]
    n = len(result["combinations"])
    return {"bernoulli": n * per_b, "dcf": n * per_d}


def measure(argv: list[str]) -> tuple[float, dict, tuple[float, float]]:
    from teleop.cli import main

    with tempfile.TemporaryDirectory(prefix="bench-compare-") as tmp:
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            rc = main(["schemes", "S3", *argv, "--quiet", "--out", str(Path(tmp) / "cmp")])
        wall = time.perf_counter() - t0
        load1 = os.getloadavg()[0]
        if rc:
            raise RuntimeError(f"bench_compare: teleop schemes exited with {rc}")
        result = json.loads((Path(tmp) / "cmp" / "comparison.json").read_text())
    return wall, result, (load0, load1)


def _rows() -> list[Row]:
    wall, result, (l0, l1) = measure([])
    n = len(result["combinations"])
    sim = _sim_s(result)
    load = f"load {l0:.1f} -> {l1:.1f}"
    return [
        Row(f"schemes S3 default: {n} combinations x 2 channels, wall, {os.cpu_count()} cores, {load}", wall, "s",
            "600 s target", BUDGET_S, target=f"<= {BUDGET_S:g}"),
        Row("  per combination (both channels)", wall / n, "s", "whole run", wall),
        Row("  twin throughput, every trial of the run", sum(sim.values()) / wall, "x", "real time", 1.0),
        Row("  of the simulated time, on dcf", sim["dcf"], "s", "all channels", sum(sim.values())),
    ]
