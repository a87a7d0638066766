"""The outside process of ``teleop run --external ROLE``: the TCP handshake that hands it the run's
settings and epoch (docs/wire.md, "Start"), and what the orchestrator needs to know of it."""

from __future__ import annotations

import contextlib
import json
import socket
import time
from typing import TYPE_CHECKING, Any

from common.errors import TeleopError
from common.roles import START_ORDER
from common.schemes.setup import field_names, report, run_params
from common.traffic import DRAIN_S
from common.wire import WIRE_VERSION
from testbed.external import external_role
from testbed.nodes import wire_limits
from testbed.scenario import Scenario

if TYPE_CHECKING:  # the orchestrator's own types, for the annotations only (it imports this module)
    from testbed.realtime import _Child, _Stop

EXTERNAL_TIMEOUT_S = 300.0  # a user starting the outside process by hand needs time
EXTERNAL_LINE_TIMEOUT_S = 10.0  # from connecting to HELLO, and from RUN to READY


def _started_roles(scn: Scenario) -> tuple[str, ...]:
    """The roles the orchestrator starts itself: all but an external one."""
    return tuple(r for r in START_ORDER if r != scn.realtime.external)


def _external_stats(scn: Scenario) -> dict[str, dict]:
    """A stand-in status line for an external role, which sends none: the dashboard shows its
    values as unknown instead of waiting for a third process."""
    role = external_role(scn)
    if role is None:
        return {}
    nan = float("nan")
    return {role: {"role": role, "external": True, "t_s": 0.0, "xm_m": nan, "xs_m": nan, "fm_N": nan, "u_V": nan}}


def external_run_line(scn: Scenario, role: str) -> str:
    """The RUN line: everything the outside process needs to take its role, as key=value words
    (floats in Python's shortest round-trip form, so t0_s + k * period_s are the testbed's floats)."""
    rt, tr = scn.realtime, scn.traffic
    own, netem = (rt.slave_port, rt.netem_slave_port) if role == "slave" else (rt.master_port, rt.netem_master_port)
    label = "s2m" if role == "slave" else "m2s"
    words = {"role": role, "wire_version": WIRE_VERSION, "host": rt.host, "port": own, "netem_port": netem,
             "rate_hz": repr(float(tr.rate_hz)), "period_s": repr(tr.period_s), "t0_s": repr(tr.t0_s(label)),
             "duration_s": repr(float(scn.duration_s)), "end_s": repr(scn.duration_s + DRAIN_S + 0.05),
             "sends": int(tr.sends(label)), "seed": scn.seed,
             "payload_B": tr.payload_B,  # the length of every state datagram, both ways (docs/wire.md)
             # the control scheme and the payload fields each way, in order (docs/wire.md section 3)
             "scheme": scn.control.scheme, "loss_handling": scn.control.loss_handling,
             "fields_m2s": ",".join(field_names(scn.control, "m2s")),
             "fields_s2m": ",".join(field_names(scn.control, "s2m")),
             # the run's own value limits, per payload field (both directions: what you send is
             # checked against them at the netem, what you get was): one JSON word, no spaces
             "limits": json.dumps(wire_limits(scn).fields(), separators=(",", ":")),
             # the settings the scheme's laws read (docs/schemes.md), and what the indices need of
             # this role that its fields do not carry: written after them (docs/wire.md, "Report fields")
             "params": json.dumps(run_params(scn.control), separators=(",", ":")),
             "report": ",".join(n for n, _k in report(scn.control, role))}  # type: ignore[arg-type]
    if role == "slave":  # the testbed slave's controller, for an outside slave that wants the same law
        words |= {"K_V_per_m": repr(scn.control.K_V_per_m), "u_max_V": repr(scn.control.u_max_V),
                  "watchdog_s": repr(scn.control.slave_watchdog_s)}
    else:
        words |= {"watchdog_s": repr(scn.control.master_watchdog_s)}
    # where the slave starts (the testbed's master starts there too): an outside master that starts
    # elsewhere commands a step at t = 0, so it is told as an outside slave is
    words["x0_m"] = repr(scn.plant.x0_m)
    return "RUN " + " ".join(f"{k}={v}" for k, v in words.items())


class _External:
    """The outside process of an external role, met on one TCP connection on realtime.host:
    it says ``HELLO <role> <wire version>``, is told ``RUN key=value ...``, answers ``READY`` when
    its UDP socket is bound, and is given ``START <t0_ns>`` with the other processes (and ``STOP``
    if the run is interrupted). A client that says anything else is told ``ERROR <why>`` and
    dropped, and the orchestrator goes on waiting for the right one."""

    def __init__(self, scn: Scenario, log) -> None:
        self.role = scn.realtime.external
        self.scn = scn
        self.log = log
        self.info: dict[str, Any] = {"role": self.role}
        self.conn: socket.socket | None = None
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.listener.bind((scn.realtime.host, scn.realtime.external_port))
        except OSError as e:
            self.listener.close()
            raise TeleopError(f"realtime.external_port {scn.realtime.external_port}: cannot listen on "
                              f"{scn.realtime.host} ({e.strerror})") from None
        self.listener.listen(4)
        self.port = self.listener.getsockname()[1]

    def wait_ready(self, children: dict[str, _Child], stop: _Stop) -> None:
        self.log(f"waiting for the external {self.role}: HELLO {self.role} {WIRE_VERSION} on tcp "
                 f"{self.scn.realtime.host}:{self.port} (docs/wire.md)")
        deadline = time.monotonic() + EXTERNAL_TIMEOUT_S
        self.listener.settimeout(0.5)
        while True:
            if stop.stopping:
                raise TeleopError(f"stopped while waiting for the external {self.role}")
            for r, c in children.items():
                if c.proc.poll() is not None:
                    raise TeleopError(f"{r} stopped while waiting for the external {self.role}: {c.last_error()}")
            if time.monotonic() > deadline:
                raise TeleopError(f"no external {self.role} said HELLO on tcp port {self.port} "
                                  f"within {EXTERNAL_TIMEOUT_S:g} s")
            try:
                conn, addr = self.listener.accept()
            except TimeoutError:
                continue
            if self._greet(conn):
                self.conn = conn
                self.info["peer"] = f"{addr[0]}:{addr[1]}"
                self.info["waited_s"] = EXTERNAL_TIMEOUT_S - (deadline - time.monotonic())
                return

    def _greet(self, conn: socket.socket) -> bool:
        conn.settimeout(EXTERNAL_LINE_TIMEOUT_S)
        fh = conn.makefile("rw", encoding="ascii", errors="replace", newline="\n")
        expect = ["HELLO", self.role, str(WIRE_VERSION)]
        waiting_for = f"{' '.join(expect)} within {EXTERNAL_LINE_TIMEOUT_S:g} s of connecting"
        try:
            words = fh.readline().split()
            if words[:3] != expect:
                return self._refuse(conn, fh, f"expected {' '.join(expect)}, got {' '.join(words)[:80] or 'nothing'}")
            self.info["hello"] = " ".join(words)
            fh.write(external_run_line(self.scn, self.role) + "\n")
            fh.flush()
            waiting_for = f"READY within {EXTERNAL_LINE_TIMEOUT_S:g} s of RUN"
            words = fh.readline().split()
            if words[:1] != ["READY"]:
                return self._refuse(conn, fh, f"expected READY, got {' '.join(words)[:80] or 'nothing'}")
        except TimeoutError:  # a client that says nothing is told why it is dropped, as any other
            return self._refuse(conn, fh, f"expected {waiting_for}")
        except (OSError, ValueError):
            conn.close()
            return False
        self.fh = fh
        return True

    def _refuse(self, conn: socket.socket, fh, why: str) -> bool:
        """``ERROR <why>`` to the client, then drop it; the orchestrator waits for another."""
        with contextlib.suppress(OSError, ValueError):
            fh.write(f"ERROR {why}\n")
            fh.flush()
        self.log(f"external {self.role}: refused a client: {why}; waiting for another")
        with contextlib.suppress(OSError):
            conn.close()
        return False

    def start(self, t0_ns: int) -> None:
        self._say(f"START {t0_ns}")
        self.log(f"external {self.role} started ({self.info.get('hello')})")

    def _say(self, line: str) -> None:
        with contextlib.suppress(OSError, ValueError):
            self.fh.write(line + "\n")
            self.fh.flush()

    def close(self, interrupted: bool) -> None:
        if self.conn is not None:
            if interrupted:
                self._say("STOP")
            with contextlib.suppress(OSError, ValueError):
                self.fh.close()
                self.conn.close()
        self.listener.close()


def _open_external(scn: Scenario, log) -> _External | None:
    return _External(scn, log) if external_role(scn) is not None else None
