"""The short soak: 5 kHz each way through the real processes; memory flat, nothing unexplained."""

from __future__ import annotations

from testbed.realtime import run_realtime


def test_short_soak_at_5_khz_keeps_memory_flat_and_loses_nothing_unexplained(tmp_path, port_overrides):
    # The grace as it was (10 s): behind the clock a 5 kHz run would otherwise take up to 40 s of the
    # suite's time, and what this checks is accounting, which a run cut short keeps too.
    s = run_realtime("S3", [*port_overrides, "channel.model=bernoulli", "channel.loss=0.1", "traffic.rate_hz=5000",
                            "realtime.late_grace_s=10"], seed=5, duration_s=10.0, out_dir=tmp_path)
    # A gross leak only: 10 s on a loaded host is too short and too noisy for "flat" (a few MB of
    # allocator and page-cache noise); bench/bench_soak.py measures flatness over minutes.
    for role, m in s["memory"].items():
        assert m["end_kB"] - m["after_warmup_kB"] < max(0.25 * m["after_warmup_kB"], 20_000), (role, m)
    for d, p in s["packets"].items():
        # Accounting, not timing: on a loaded host the senders may fall behind 5 kHz (the rate is a
        # benchmark's figure), but every packet that was sent is accounted for.
        assert p["sent"] > 5_000, d
        assert p["unexplained"] == 0, d
        sigma = (0.1 * 0.9 / p["sent"]) ** 0.5
        assert abs(p["lost_in_channel"] / p["sent"] - 0.1) < 5 * sigma  # binomial, on what was sent
