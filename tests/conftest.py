from __future__ import annotations

import socket

import pytest


def free_udp_ports(n: int) -> list[int]:
    """n distinct UDP ports free on 127.0.0.1 right now (bound together, then released)."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


@pytest.fixture
def testbed_ports() -> list[int]:
    """Free ports for master, netem (master side), netem (slave side), slave."""
    return free_udp_ports(4)


@pytest.fixture
def port_overrides(testbed_ports) -> list[str]:
    names = ("master_port", "netem_master_port", "netem_slave_port", "slave_port")
    return [f"realtime.{k}={p}" for k, p in zip(names, testbed_ports, strict=True)]
