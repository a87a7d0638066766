"""The two builds of the dcf kernel (netem/models/dcf_kernel.py): the ahead-of-time one runs only
when built from the current source, and gives what the JIT gives."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from netem.models import dcf_kernel

TIMING = ("load_s", "run_s", "wall_s", "packets_per_wall_s", "kernel")


def test_a_build_from_another_source_is_not_run(monkeypatch):
    if dcf_kernel.AOT is None:
        pytest.skip("no ahead-of-time build here (make builds it)")
    assert dcf_kernel._load_aot() is dcf_kernel.AOT
    monkeypatch.setattr(dcf_kernel, "source_digest", lambda: dcf_kernel.AOT.source_digest() + 1)
    assert dcf_kernel._load_aot() is None
    monkeypatch.setattr(dcf_kernel, "source_digest", lambda: dcf_kernel.AOT.source_digest())
    monkeypatch.setenv(dcf_kernel.FORCE_JIT_ENV, "jit")
    assert dcf_kernel._load_aot() is None


def test_the_decorator_leaves_functions_as_written_for_the_aot_build(monkeypatch):
    monkeypatch.setattr(dcf_kernel, "AOT", object())

    def f(x):
        return x + 1

    assert dcf_kernel.jit_decorator()(f) is f
    assert dcf_kernel.jit_decorator()(cache=True, inline="always")(f) is f


def _channel(env_kernel: str | None, argv: list[str]) -> dict:
    env = dict(os.environ)
    env.pop(dcf_kernel.FORCE_JIT_ENV, None)
    if env_kernel:
        env[dcf_kernel.FORCE_JIT_ENV] = env_kernel
    p = subprocess.run([sys.executable, "-m", "teleop", "channel", *argv, "--json"], env=env,
                       capture_output=True, text=True, check=True, timeout=300)
    return json.loads(p.stdout)


@pytest.mark.slow  # the JIT compiles the kernel (~17 s) unless numba's cache is warm
@pytest.mark.parametrize("over", [
    ["--set", "channel.radio.d_m=25", "--rate-hz", "1000"],  # saturated, two way
    ["--set", "channel.radio.d_m=130", "--set", "traffic.directions=m2s", "--set", "channel.mac.cw_min=1"],
])
def test_aot_and_jit_give_the_same_channel(over):
    if dcf_kernel.AOT is None:
        pytest.skip("no ahead-of-time build here (make builds it)")
    argv = ["S5", "--set", "channel.model=dcf", "--duration", "3", *over]
    aot, jit = _channel(None, argv), _channel("jit", argv)
    assert (aot["kernel"], jit["kernel"]) == ("aot", "jit")
    for k in TIMING:
        aot.pop(k), jit.pop(k)
    assert aot == jit
