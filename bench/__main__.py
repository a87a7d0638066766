"""``make bench``: run every benchmark and print one table (bench/report.py)."""

from __future__ import annotations

import importlib

from bench.report import print_table

BENCHES = ("bench.bench_twin", "bench.bench_channel", "bench.bench_dgram", "bench.bench_charts", "bench.bench_compare",
           "bench.bench_realtime", "bench.bench_soak")


def main() -> int:
    rows = []
    for name in BENCHES:
        mod = importlib.import_module(name)
        rows.extend(mod.rows())
    print_table(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
