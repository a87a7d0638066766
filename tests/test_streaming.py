"""Bounded memory on long runs: histogram percentiles, fate logs streamed to disk in chunks."""

from __future__ import annotations

import numpy as np
import pytest

from common.histogram import FOLD_AT, LogHistogram, Samples
from netem.channel_sim import run_channel
from netem.trace import concat_columns, read_trace, write_trace, write_trace_columns
from testbed.scenario import load_scenario


def test_histogram_percentiles_within_its_one_percent_bins():
    x = np.random.default_rng(1).lognormal(-9, 1.5, 200_000)  # ~100 us, spread over decades
    h = LogHistogram()
    for part in np.array_split(x, 7):
        h.add_many(part)
    for q in (1, 50, 90, 99, 99.9):
        assert h.percentile(q) == pytest.approx(np.percentile(x, q), rel=0.011)
    assert h.n == x.size and h.max == x.max()
    s = h.summary_us()
    assert s["p50"] == pytest.approx(np.percentile(x, 50) * 1e6, rel=0.011)


def test_samples_fold_keeps_memory_constant():
    s = Samples()
    for _ in range(50):
        for i in range(1000):
            s.append(1e-5 * (1 + i % 7))
        s.fold()
        assert len(s.buf) == 0
    assert s.hist.n == 50_000
    assert s.summary_us()["max"] == pytest.approx(70.0)


def test_zero_and_negative_samples_land_in_the_first_bin():
    h = LogHistogram()
    h.add_many([0.0, -1e-9, 1e-3])
    assert h.percentile(0) == -1e-9 and h.percentile(100) == pytest.approx(1e-3)


def test_a_fate_log_streamed_in_chunks_reads_back_as_one(tmp_path):
    scn = load_scenario("S3", ["channel.model=retry", "duration_s=1"])
    whole = run_channel(scn.channel, scn.traffic, 2, scn.duration_s).fates
    ref = whole.to_arrays()
    streamed = run_channel(scn.channel, scn.traffic, 2, scn.duration_s).fates
    # Take the log apart as the netem does (every few thousand records), then join.
    n = len(streamed)
    cols = streamed.to_arrays()
    chunks = []
    for lo in range(0, n, 700):
        hi = min(n, lo + 700)
        r0, r1 = cols["rx_offset"][lo], (cols["rx_offset"][hi] if hi < n else len(cols["rx_dBm"]))
        ch = {k: cols[k][lo:hi] for k in cols if k not in ("rx_dBm", "ack_dBm")}
        ch["rx_offset"] = ch["rx_offset"] - r0
        ch["rx_dBm"], ch["ack_dBm"] = cols["rx_dBm"][r0:r1], cols["ack_dBm"][r0:r1]
        chunks.append(ch)
    write_trace_columns(tmp_path / "a.npz", concat_columns(chunks), {"x": 1})
    write_trace(tmp_path / "b.npz", whole, {"x": 1})
    a, b = read_trace(tmp_path / "a.npz"), read_trace(tmp_path / "b.npz")
    for name in ("seq", "direction", "outcome", "rx_offset", "rx_dBm", "t_deliver_s"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert np.array_equal(ref["rx_offset"], b.rx_offset)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()


def test_take_arrays_empties_the_log():
    scn = load_scenario("S3", ["duration_s=0.2"])
    fates = run_channel(scn.channel, scn.traffic, 1, scn.duration_s).fates
    cols = fates.take_arrays()
    assert len(cols["seq"]) == 400 and len(fates) == 0 and fates.rx_dBm == []


def test_a_status_line_folds_no_more_than_a_flush_and_its_max_sees_every_sample():
    s = Samples()
    assert s.live() == (None, None)
    s.extend(np.full(100, 1e-5))
    s.extend(np.array([5e-3]))
    assert s.live() == (None, 5e-3)  # nothing folded yet (fewer than FOLD_AT wait), the max seen
    s.extend(np.full(FOLD_AT, 2e-5))
    p99, worst = s.live()
    assert p99 == pytest.approx(2e-5, rel=0.011) and worst == 5e-3 and s.pending() == 0
