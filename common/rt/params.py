"""Real-time settings of a scenario (the ``realtime`` block): addresses, ports, timing knobs."""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass, field

from common.errors import ConfigError
from common.schema import spec

EXTERNAL_ROLES = ("none", "master", "slave")


LATE_GRACE_MIN_S = 30.0
TESTBED_PORTS = ("master_port", "netem_master_port", "netem_slave_port", "slave_port")  # the UDP ports of the three


@dataclass(frozen=True)
class RealtimeParams:
    host: str = field(default="127.0.0.1", metadata=spec(doc="address every process binds and sends to"))
    # 0: an ephemeral port, for a role run on its own (tests); `teleop run` needs real ones
    # (RealtimeParams.check_testbed_ports)
    master_port: int = field(default=47101, metadata=spec(ge=0, le=65535, doc="master's own port"))
    netem_master_port: int = field(default=47102, metadata=spec(ge=0, le=65535, doc="netem port facing the master"))
    netem_slave_port: int = field(default=47103, metadata=spec(ge=0, le=65535, doc="netem port facing the slave"))
    slave_port: int = field(default=47104, metadata=spec(ge=0, le=65535, doc="slave's own port"))
    spin_us: float = field(default=40.0, metadata=spec(ge=0, le=1000, doc="netem: busy-wait before each release"))
    tick_spin_us: float = field(default=0.0, metadata=spec(ge=0, le=1000, doc="master/slave: busy-wait per tick"))
    rcvbuf_B: int = field(default=4 << 20, metadata=spec(ge=65536, doc="SO_RCVBUF of every socket"))
    start_delay_s: float = field(default=0.3, metadata=spec(ge=0, le=10, doc="from all-ready to the common start"))
    placement: str = field(default="auto", metadata=spec(doc="auto | shared (one vCPU) | spread (netem apart)"))
    priority: str = field(default="auto", metadata=spec(doc="auto | fifo | normal: SCHED_FIFO for the hot threads "
                                                            "(netem above master/slave) when allowed"))
    shared_max_wakeups: float = field(default=10000.0, metadata=spec(gt=0, doc="auto: share one vCPU while the three "
                                                                       "processes wake at most this often per second"))
    late_grace_s: float | None = field(default=None, metadata=spec(ge=0, le=86400, doc=(
        "how much longer than its duration a run that fell behind the clock may take to finish its "
        "ticks (with conservative sync a slow host makes a run slow, not wrong); default: twice the "
        "duration, at least 30 s; 0: stop on time")))
    # Housekeeping more often than every 10 ms would be due all the time: the hot loop runs a
    # callback a whole period overdue before its next deadline, so the ticks would never come
    # (flush_s = 1e-9 ran nothing)
    # Each flush costs ~1 ms of a hot thread in ~12 steps, mostly fixed cost: 0.25 s rather than
    # 0.1 s took the 5 kHz ticks a period late from 0.6-1.0 % to 0.5-0.8 % (docs/realtime.md).
    flush_s: float = field(default=0.25, metadata=spec(ge=0.01, doc="how often traces are flushed to disk"))
    status_s: float = field(default=0.25, metadata=spec(ge=0.01, doc="how often processes report to the dashboard"))
    wait_budget_ms: float = field(default=100.0, metadata=spec(ge=0, le=10000, doc=(
        "master/slave: longest wait for the fate of a packet the twin's tick would have had "
        "(conservative sync, docs/realtime.md); 0: never wait; a device-driven master never waits")))
    bridge_host: str = field(default="127.0.0.1", metadata=spec(doc="master binds this for the device bridge "
                                                                    "(operator.source=device); 0.0.0.0: any host"))
    bridge_port: int = field(default=47110, metadata=spec(ge=0, le=65535, doc="master's device-bridge port"))
    external: str = field(default="none", metadata=spec(doc=(
        "none | master | slave: that role is an outside process speaking docs/wire.md, which "
        "`teleop run --external ROLE` waits for instead of starting it")))
    external_port: int = field(default=47100, metadata=spec(ge=0, le=65535, doc=(
        "TCP port on realtime.host where `teleop run --external` waits for the outside process's "
        "HELLO (the start handshake, docs/wire.md)")))

    def grace_s(self, duration_s: float) -> float:
        """``late_grace_s`` for a run of ``duration_s``: by default a run may take three times its
        duration (at least 30 s more) to finish its ticks -- at 5 kHz this 2-vCPU VM runs at
        0.41-0.49x real time -- and is stopped after that, saying what it covered."""
        if self.late_grace_s is not None:
            return self.late_grace_s
        return max(LATE_GRACE_MIN_S, 2.0 * duration_s)

    def check_testbed_ports(self, path: str = "realtime") -> None:
        """The three processes send to each other's configured ports and take datagrams only from
        them: an ephemeral port (0), which nobody else would know, cannot work there."""
        for name in TESTBED_PORTS:
            if getattr(self, name) == 0:
                raise ConfigError(f"{path}.{name}", 0, "the testbed's processes must know each other's ports: "
                                                       "give a real one (1-65535)")

    def check(self, path: str) -> None:
        ports = {name: getattr(self, name) for name in TESTBED_PORTS}
        seen: dict[int, str] = {}
        for name, port in ports.items():
            if port and port in seen:
                raise ConfigError(f"{path}.{name}", port, f"same port as {seen[port]}")
            seen[port] = name
        if self.placement not in ("auto", "shared", "spread"):
            raise ConfigError(f"{path}.placement", self.placement, "expected auto, shared or spread")
        if self.priority not in ("auto", "fifo", "normal"):
            raise ConfigError(f"{path}.priority", self.priority, "expected auto, fifo or normal")
        if self.external not in EXTERNAL_ROLES:
            raise ConfigError(f"{path}.external", self.external, "expected none, master or slave")
        # Resolved here, once, as the scenario is loaded: every process compares the source address
        # of each datagram with (host, port), and the kernel reports numbers, never "localhost".
        object.__setattr__(self, "host", loopback_address(f"{path}.host", self.host))


def loopback_address(path: str, host: str) -> str:
    """``host`` as a numeric loopback address ("localhost" -> "127.0.0.1"); anything that is not
    (or does not resolve to) loopback is refused: the testbed runs on one machine."""
    why = "the testbed runs on one machine: use a loopback address (127.0.0.1 or ::1)"
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:
        try:
            infos = socket.getaddrinfo(host, None, type=socket.SOCK_DGRAM)
        except (socket.gaierror, UnicodeError):
            raise ConfigError(path, host, f"not an address, and it does not resolve; {why}") from None
        found = sorted({ipaddress.ip_address(i[4][0]) for i in infos}, key=lambda a: (a.version, int(a)))
        loop = [a for a in found if a.is_loopback]
        if not loop:
            raise ConfigError(path, host, f"resolves to {', '.join(map(str, found))}; {why}") from None
        addr = loop[0]  # IPv4 first: what the kernel reports for a socket bound to 127.0.0.1
    if not addr.is_loopback:
        raise ConfigError(path, host, why)
    return str(addr)
