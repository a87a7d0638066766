"""A netem started on its own between two hosts: its addresses (``--bind``, ``--master-host``,
``--slave-host``; docs/realtime.md). Light on purpose: ``teleop --help`` builds these arguments."""

from __future__ import annotations

import argparse
import ipaddress
from dataclasses import dataclass

from common.errors import ConfigError


@dataclass(frozen=True)
class NetemHosts:
    """Where a netem started on its own sits between two hosts (``--bind``, ``--master-host``,
    ``--slave-host``): the local address its two ports bind (0.0.0.0: every interface), and the
    addresses of the master and the slave, the only sources it takes datagrams from and where it
    relays them. Numeric addresses. By default all three are ``realtime.host`` (the one-machine
    testbed, loopback); `teleop run` never sets them."""

    bind: str
    master: str
    slave: str

    @staticmethod
    def parse(bind: str | None, master: str | None, slave: str | None, default: str) -> NetemHosts:
        out = []
        for flag, v in (("--bind", bind), ("--master-host", master), ("--slave-host", slave)):
            v = default if v is None else v
            try:
                ipaddress.ip_address(v)
            except ValueError:
                raise ConfigError(flag, v, "expected a numeric IP address (e.g. 10.0.0.2)") from None
            out.append(v)
        if len({":" in v for v in out[1:]}) > 1:
            raise ConfigError("--slave-host", out[2], f"not of the master's address family ({out[1]})")
        return NetemHosts(*out)



def add_netem_host_args(p: argparse.ArgumentParser) -> None:
    """A netem started on its own between two hosts (netem.node.NetemHosts): docs/realtime.md."""
    p.add_argument("--bind", default=None, metavar="IP",
                   help="the local address the netem's two ports bind (default realtime.host; 0.0.0.0: every one)")
    p.add_argument("--master-host", default=None, metavar="IP",
                   help="the master's address: datagrams taken only from it, relayed to it (default realtime.host)")
    p.add_argument("--slave-host", default=None, metavar="IP",
                   help="the slave's address (default realtime.host)")
