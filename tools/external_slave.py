#!/usr/bin/env python3
"""A reference external slave for `teleop run --external slave`, written from docs/wire.md alone.

Python standard library only, nothing from the project: it is what a rig's controller would do.
The plant is a first-order actuator (a valve-driven cylinder whose velocity follows the valve
input, v = kv * u) pushing a viscous load, so the force it senses is F_s = load * v. The
controller is the run's scheme (RUN's `scheme`, gains from RUN's `params`):
* `pf`: the paper's Eq. 15, u = sat(K (x_m* - x_s)); it sends x_s, F_s.
* `wave` (docs/schemes.md): the received wave u_m through the first-order filter (a missing wave
  is zero: that keeps the channel passive), the velocity command v_sd = (sqrt(2b) y - F_s) / b
  integrated into the set point x_sd with the bounded drift correction towards the received x_m,
  u = sat(K (x_sd - x_s)); it sends w_s = y - sqrt(2/b) F_s, x_s, and reports F_s (RUN's `report`).
It ticks on absolute deadlines at the run's rate and phase (each datagram RUN's payload_B bytes:
the 48-byte message, then zeros), applies master packets causally (at the first tick at or after
their intended arrival, newest seq only), nulls the valve when no master command came for
watchdog_s, and ignores fate notices.

    teleop run S3 --external slave &
    python tools/external_slave.py [--host 127.0.0.1] [--port 47100]
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import struct
import sys
import time

MESSAGE = struct.Struct("<2sBBIqdddd")  # docs/wire.md section 4: the head and two fields, little-endian
FIELD = struct.Struct("<d")  # a further field (a report field of ours, docs/wire.md section 4)
MAGIC, VERSION = b"TE", 4
MASTER_STATE, SLAVE_STATE, FATE_NOTICE = 1, 2, 3
EPS = 1e-12


def handshake(host: str, port: int, wait_s: float) -> tuple[socket.socket, dict[str, str]]:
    """Connect (retrying while teleop is not yet listening), HELLO, and read RUN."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            ctl = socket.create_connection((host, port), timeout=10.0)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise SystemExit(f"external_slave: nothing listening on tcp {host}:{port}") from None
            time.sleep(0.2)
    ctl.sendall(f"HELLO slave {VERSION}\n".encode())
    words = _line(ctl).split()
    if not words or words[0] != "RUN":
        raise SystemExit(f"external_slave: refused: {' '.join(words)}")
    return ctl, dict(w.split("=", 1) for w in words[1:])


class Pf:
    """Eq. 15 on the newest x_m; sends (x_s, F_s)."""

    def __init__(self, params: dict, period: float) -> None:
        self.K, self.u_max = params["K_V_per_m"], params["u_max_V"]

    def start(self, x0: float) -> None:
        self.xm = x0

    def take(self, xm: float, _vm: float) -> None:
        self.xm = xm

    def step(self, x: float, f: float, _fresh: bool, starved: bool) -> tuple[float, tuple[float, float]]:
        u = 0.0 if starved else max(-self.u_max, min(self.u_max, self.K * (self.xm - x)))
        return u, (x, f)


class Wave:
    """The wave slave of docs/schemes.md (loss: a missing wave is zero); sends (w_s, x_s)."""

    def __init__(self, params: dict, period: float) -> None:
        w = params["wave"]
        self.b, self.T = w["b_Ns_per_m"], period
        self.a = math.exp(-2.0 * math.pi * w["filter_Hz"] * period) if w["filter_Hz"] > 0 else 0.0
        self.gain, self.vmax = w["drift_gain_per_s"], w["drift_max_m_per_s"]
        self.K, self.u_max = params["K_V_per_m"], params["u_max_V"]

    def start(self, x0: float) -> None:
        self.xm, self.xsd, self.y, self.u_m, self.taken = x0, x0, 0.0, 0.0, False

    def take(self, u_m: float, xm: float) -> None:
        self.u_m, self.xm, self.taken = u_m, xm, True

    def step(self, x: float, f: float, fresh: bool, starved: bool) -> tuple[float, tuple[float, float]]:
        s2b = math.sqrt(2.0 * self.b)
        self.y = self.a * self.y + (1.0 - self.a) * (self.u_m if fresh else 0.0)
        v_sd = (s2b * self.y - f) / self.b
        w_s = self.y - s2b / self.b * f
        if starved:
            self.xsd = x
            return 0.0, (w_s, x)
        self.xsd += v_sd * self.T
        if self.gain > 0.0 and self.taken:
            self.xsd += self.T * max(-self.vmax, min(self.vmax, self.gain * (self.xm - self.xsd)))
        return max(-self.u_max, min(self.u_max, self.K * (self.xsd - x))), (w_s, x)


LAWS: dict[str, type[Pf] | type[Wave]] = {"pf": Pf, "wave": Wave}


_buf = bytearray()


def _line(ctl: socket.socket) -> str:
    while b"\n" not in _buf:
        chunk = ctl.recv(4096)
        if not chunk:
            raise SystemExit("external_slave: teleop closed the connection")
        _buf.extend(chunk)
    i = _buf.index(b"\n")
    line = bytes(_buf[:i]).decode("ascii")
    del _buf[:i + 1]
    return line


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--host", default="127.0.0.1", help="where teleop run listens (realtime.host)")
    ap.add_argument("--port", type=int, default=47100, help="teleop run's tcp port (realtime.external_port)")
    ap.add_argument("--kv", type=float, default=0.05, help="actuator velocity per valve volt, m/s/V")
    ap.add_argument("--load", type=float, default=500.0, help="viscous load, N s/m (F_s = load * v)")
    ap.add_argument("--wait", type=float, default=60.0, help="how long to retry connecting, s")
    # Faults, to see what the testbed makes of them (tests/test_external.py); a real slave has none.
    ap.add_argument("--stop-sending-at", type=float, default=math.inf, metavar="S",
                    help="fault: send nothing from run time S on (still ticking, the socket open)")
    ap.add_argument("--skip-seq", type=int, action="append", default=[], metavar="K",
                    help="fault: do not send tick K's datagram (repeatable)")
    ap.add_argument("--repeat-seq", type=int, action="append", default=[], metavar="K",
                    help="fault: send tick K's datagram twice (repeatable)")
    ap.add_argument("--nan-seq", type=int, action="append", default=[], metavar="K",
                    help="fault: send F_s = NaN in tick K's datagram (repeatable)")
    a = ap.parse_args()

    ctl, run = handshake(a.host, a.port, a.wait)
    scheme = run.get("scheme", "pf")
    if scheme not in LAWS:
        print(f"external_slave: the run's scheme is {scheme}; this slave speaks {', '.join(LAWS)}", file=sys.stderr)
        return 2
    period, t0 = float(run["period_s"]), float(run["t0_s"])
    duration, end = float(run["duration_s"]), float(run["end_s"])
    watchdog = float(run["watchdog_s"])
    sends = run.get("sends", "1") == "1"
    # the run's value limits per field (JSON); beyond them the testbed refuses a datagram
    limits = json.loads(run.get("limits", "{}"))
    rx_limits = [limits.get(n, 100.0) for n in run.get("fields_m2s", "xm_m,vm_m_per_s").split(",")[:2]]
    report = [n for n in run.get("report", "").split(",") if n]
    size = int(run["payload_B"])  # every state datagram, both ways: the message and zeros up to this
    pad = bytes(size - MESSAGE.size - FIELD.size * len(report))
    law: Pf | Wave = LAWS[scheme](json.loads(run.get("params", "{}")), period)
    udp_host = run["host"]
    netem = (udp_host, int(run["netem_port"]))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind((udp_host, int(run["port"])))  # send from this very port: the netem checks it
    sock.setblocking(False)
    ctl.sendall(b"READY\n")
    words = _line(ctl).split()
    if words[:1] != ["START"]:
        raise SystemExit(f"external_slave: expected START, got {' '.join(words)}")
    epoch_ns = int(words[1])
    ctl.setblocking(False)

    def now_s() -> float:
        return (time.monotonic_ns() - epoch_ns) * 1e-9

    x, v = float(run.get("x0_m", "0")), 0.0  # at rest where the testbed's slave would start
    law.start(x)  # before the first command: hold the initial position
    newest = -1  # newest master seq applied
    t_rx = 0.0  # intended arrival of the last command taken (the start counts as one)
    pending: list[tuple[float, int, float, float]] = []  # (t_due, seq, field 0, field 1) drained, not yet due
    counts = {"sent": 0, "received": 0, "refused": 0, "notices": 0, "stale": 0, "late_ticks": 0}

    def drain() -> None:
        while True:
            try:
                data, addr = sock.recvfrom(max(2048, size + 1))  # longer than any datagram taken
            except BlockingIOError:
                return
            n = len(data)
            if addr[:2] != netem or n not in (size, MESSAGE.size):
                counts["refused"] += 1
                continue
            magic, ver, mtype, seq, _, t_tick, t_due, fa, fb = MESSAGE.unpack_from(data)  # padding unread
            in_range = mtype != MASTER_STATE or (abs(fa) <= rx_limits[0] and abs(fb) <= rx_limits[1])
            if magic != MAGIC or ver != VERSION or not (t_due >= t_tick) or not in_range:
                counts["refused"] += 1
            elif mtype == FATE_NOTICE and n == MESSAGE.size:  # a notice is 48 bytes
                counts["notices"] += 1  # allowed to ignore (docs/wire.md section 6)
            elif mtype == MASTER_STATE and n == size:
                counts["received"] += 1
                pending.append((t_due, seq, fa, fb))
            else:
                counts["refused"] += 1

    k = 0
    stopped = False
    while not stopped:
        t = t0 + k * period  # the testbed's own float expression (docs/wire.md section 5)
        if t >= duration - EPS:
            break
        delay = t - now_s()
        if delay > 3e-4:
            time.sleep(delay - 2e-4)  # sleep most of the way, then a short spin for the edge
        while now_s() < t:
            pass
        if now_s() - t > period:
            counts["late_ticks"] += 1
        drain()
        pending.sort()
        fresh = False
        while pending and pending[0][0] <= t + EPS:
            t_due, seq, fa, fb = pending.pop(0)
            if seq <= newest:
                counts["stale"] += 1
                continue
            newest, t_rx, fresh = seq, t_due, True
            law.take(fa, fb)
        f = a.load * v
        u, out = law.step(x, f, fresh, t - t_rx > watchdog)
        if sends and t < a.stop_sending_at and k not in a.skip_seq:
            if k in a.nan_seq:
                out = (out[0], math.nan)
            msg = MESSAGE.pack(MAGIC, VERSION, SLAVE_STATE, k & 0xFFFFFFFF, time.monotonic_ns(), t, t, *out)
            msg += b"".join(FIELD.pack(f) for _ in report)  # fs_N: the only report a slave has
            for _ in range(2 if k in a.repeat_seq else 1):
                sock.sendto(msg + pad, netem)
                counts["sent"] += 1
        v = a.kv * u  # first-order actuator, u held over the period
        x += v * period
        k += 1
        try:
            stopped = b"STOP" in ctl.recv(4096)
        except BlockingIOError:
            pass
        except OSError:
            stopped = True
    while not stopped and now_s() < end:  # take what the netem still releases
        drain()
        time.sleep(0.01)
    sock.close()
    ctl.close()
    print("external_slave: " + "  ".join(f"{k} {n}" for k, n in counts.items()), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
