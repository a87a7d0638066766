"""The datagram path: plain ``DatagramProtocol`` vs asyncio-dgram, on the stdlib loop and uvloop.

A ping-pong over loopback between two processes, each side driven by the loop under test: the
round-trip time is what one hop of the testbed pays per datagram. Baseline (same run): the same
ping-pong with plain blocking sockets, no event loop at all.
"""

from __future__ import annotations

import asyncio
import socket
import subprocess
import sys
import time

import numpy as np

from bench.report import Row

N = 4000
_ECHO = r"""
import socket
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    data, addr = s.recvfrom(64)
    if data == b"stop": break
    s.sendto(data, addr)
"""


def _echo_server() -> tuple[subprocess.Popen, int]:
    p = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    return p, int(p.stdout.readline())


def _stop(p: subprocess.Popen, port: int) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.sendto(b"stop", ("127.0.0.1", port))
    s.close()
    p.wait(timeout=5)
    if p.stdout:
        p.stdout.close()


def blocking_rtt_us(port: int) -> float:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rtts = []
    for _ in range(N):
        t0 = time.perf_counter_ns()
        s.sendto(b"x" * 32, ("127.0.0.1", port))
        s.recvfrom(64)
        rtts.append(time.perf_counter_ns() - t0)
    s.close()
    return float(np.median(rtts)) / 1e3


async def protocol_rtt_us(port: int) -> float:
    loop = asyncio.get_running_loop()
    rtts: list[int] = []
    done = loop.create_future()

    class P(asyncio.DatagramProtocol):
        def connection_made(self, tr):
            self.tr = tr
            self.t0 = time.perf_counter_ns()
            tr.sendto(b"x" * 32)

        def datagram_received(self, data, addr):
            rtts.append(time.perf_counter_ns() - self.t0)
            if len(rtts) >= N:
                done.set_result(None)
                return
            self.t0 = time.perf_counter_ns()
            self.tr.sendto(b"x" * 32)

    tr, _ = await loop.create_datagram_endpoint(P, remote_addr=("127.0.0.1", port))
    await done
    tr.close()
    return float(np.median(rtts)) / 1e3


async def dgram_rtt_us(port: int) -> float:
    import asyncio_dgram

    stream = await asyncio_dgram.connect(("127.0.0.1", port))
    rtts = []
    for _ in range(N):
        t0 = time.perf_counter_ns()
        await stream.send(b"x" * 32)
        await stream.recv()
        rtts.append(time.perf_counter_ns() - t0)
    stream.close()
    return float(np.median(rtts)) / 1e3


def _run(coro_fn, port: int, use_uvloop: bool) -> float:
    loop: asyncio.AbstractEventLoop
    if use_uvloop:
        import uvloop

        loop = uvloop.new_event_loop()
    else:
        from common.rtloop import new_event_loop

        loop = new_event_loop()
    try:
        return loop.run_until_complete(coro_fn(port))
    finally:
        loop.close()


def rows() -> list[Row]:
    p, port = _echo_server()
    try:
        base = blocking_rtt_us(port)
        out = []
        variants = [("DatagramProtocol, stdlib select loop", protocol_rtt_us, False)]
        try:
            import asyncio_dgram  # noqa: F401

            variants.append(("asyncio-dgram, stdlib select loop", dgram_rtt_us, False))
        except ImportError:
            pass
        try:
            import uvloop  # noqa: F401

            variants.append(("DatagramProtocol, uvloop", protocol_rtt_us, True))
        except ImportError:
            pass
        for name, fn, uv in variants:
            out.append(Row(f"loopback round trip: {name}", _run(fn, port, uv), "us", "blocking sockets", base))
        return out
    finally:
        _stop(p, port)


if __name__ == "__main__":
    from bench.report import print_table

    print_table(rows())
