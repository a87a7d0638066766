"""A bare UDP echo peer in its own process: the baseline the datagram benchmarks are compared with."""

from __future__ import annotations

import socket
import subprocess
import sys

_ECHO = r"""
import socket
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    data, addr = s.recvfrom(64)
    if data == b"stop": break
    s.sendto(data, addr)
"""


def start_echo() -> tuple[subprocess.Popen, int]:
    """Start the echo process; returns it and the UDP port it answers on (127.0.0.1)."""
    p = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    return p, int(p.stdout.readline())


def stop_echo(p: subprocess.Popen, port: int) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.sendto(b"stop", ("127.0.0.1", port))
    s.close()
    p.wait(timeout=5)
    if p.stdout:
        p.stdout.close()


def blocking_rtt_us(port: int, n: int = 4000) -> float:
    """Median round trip (us) of a blocking send/receive ping-pong with the echo process."""
    import time

    import numpy as np

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rtts = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        s.sendto(b"x" * 32, ("127.0.0.1", port))
        s.recvfrom(64)
        rtts.append(time.perf_counter_ns() - t0)
    s.close()
    return float(np.median(rtts)) / 1e3
