#!/usr/bin/env python3
"""A reference external master for `teleop run --external master`, written from docs/wire.md alone.

Python standard library only, nothing from the project: what a haptic station's own software would
do. The operator is a scripted stroke (raised cosine from --home to --peak and back, every
--cycle seconds, after a 0.5 s hold); the master sends its position and velocity each tick (a
datagram of RUN's payload_B bytes: the 48-byte message, then zeros) on absolute deadlines at the
run's rate, takes slave packets causally (at the first tick at or after their intended arrival,
newest seq only) and ignores fate notices. The law is the run's scheme (RUN's `scheme`, gains from
RUN's `params`):
* `pf`: it sends x_m, v_m and renders no force itself: the testbed computes the master's force with
  Eq. 16 from the slave data the netem delivered to it.
* `wave` (docs/schemes.md): the received wave w_s through the first-order filter (a missing wave is
  zero), F_m,sl = b v_m - sqrt(2b) y, u_m = sqrt(2b) v_m - y; it sends u_m, x_m and reports the force
  it renders, F_m = sat(H F_m,sl, f_max) (zero before any slave wave and after watchdog_s without one).

    teleop run S3 --external master &
    python tools/external_master.py [--host 127.0.0.1] [--port 47100]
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
FIELD = struct.Struct("<d")  # a further field (our report field, docs/wire.md section 4)
MAGIC, VERSION = b"TE", 4
MASTER_STATE, SLAVE_STATE, FATE_NOTICE = 1, 2, 3
EPS = 1e-12
_buf = bytearray()


class Pf:
    """Sends (x_m, v_m); the testbed renders its force (Eq. 16), so none here."""

    def __init__(self, params: dict, period: float) -> None:
        pass

    def take(self, _xs: float, _fs: float) -> None:
        pass

    def step(self, x: float, v: float, _fresh: bool, _starved: bool) -> tuple[float, tuple[float, float]]:
        return math.nan, (x, v)


class Wave:
    """The wave master of docs/schemes.md (loss: a missing wave is zero); sends (u_m, x_m)."""

    def __init__(self, params: dict, period: float) -> None:
        w = params["wave"]
        self.b = w["b_Ns_per_m"]
        self.a = math.exp(-2.0 * math.pi * w["filter_Hz"] * period) if w["filter_Hz"] > 0 else 0.0
        self.H, self.f_max = params["H"], params["f_max_N"]
        self.y, self.w_s, self.taken = 0.0, 0.0, False

    def take(self, w_s: float, _xs: float) -> None:
        self.w_s, self.taken = w_s, True

    def step(self, x: float, v: float, fresh: bool, starved: bool) -> tuple[float, tuple[float, float]]:
        s2b = math.sqrt(2.0 * self.b)
        self.y = self.a * self.y + (1.0 - self.a) * (self.w_s if fresh else 0.0)
        f_sl = self.b * v - s2b * self.y
        fm = 0.0 if not self.taken or starved else max(-self.f_max, min(self.f_max, self.H * f_sl))
        return fm, (s2b * v - self.y, x)


LAWS: dict[str, type[Pf] | type[Wave]] = {"pf": Pf, "wave": Wave}


def _line(ctl: socket.socket) -> str:
    while b"\n" not in _buf:
        chunk = ctl.recv(4096)
        if not chunk:
            raise SystemExit("external_master: teleop closed the connection")
        _buf.extend(chunk)
    i = _buf.index(b"\n")
    line = bytes(_buf[:i]).decode("ascii")
    del _buf[:i + 1]
    return line


def handshake(host: str, port: int, wait_s: float) -> tuple[socket.socket, dict[str, str]]:
    """Connect (retrying while teleop is not yet listening), HELLO, and read RUN."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            ctl = socket.create_connection((host, port), timeout=10.0)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise SystemExit(f"external_master: nothing listening on tcp {host}:{port}") from None
            time.sleep(0.2)
    ctl.sendall(f"HELLO master {VERSION}\n".encode())
    words = _line(ctl).split()
    if not words or words[0] != "RUN":
        raise SystemExit(f"external_master: refused: {' '.join(words)}")
    return ctl, dict(w.split("=", 1) for w in words[1:])


def stroke(t: float, home: float, peak: float, cycle: float) -> tuple[float, float]:
    """The operator's intended (x_m, v_m) at t: hold 0.5 s, then raised-cosine strokes."""
    if t < 0.5:
        return home, 0.0
    w = 2 * math.pi / cycle
    ph = w * (t - 0.5)
    amp = peak - home
    return home + 0.5 * amp * (1 - math.cos(ph)), 0.5 * amp * w * math.sin(ph)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--host", default="127.0.0.1", help="where teleop run listens (realtime.host)")
    ap.add_argument("--port", type=int, default=47100, help="teleop run's tcp port (realtime.external_port)")
    ap.add_argument("--home", type=float, default=None,
                    help="stroke start, m (slave frame; default: RUN's x0_m, where the slave starts)")
    ap.add_argument("--peak", type=float, default=0.34, help="stroke turning point, m")
    ap.add_argument("--cycle", type=float, default=2.0, help="stroke period, s")
    ap.add_argument("--wait", type=float, default=60.0, help="how long to retry connecting, s")
    # A fault, to see what the testbed makes of it (tests/test_external.py); a real master has none.
    ap.add_argument("--stop-sending-at", type=float, default=math.inf, metavar="S",
                    help="fault: send nothing from run time S on (still ticking, the socket open)")
    a = ap.parse_args()

    ctl, run = handshake(a.host, a.port, a.wait)
    scheme = run.get("scheme", "pf")
    if scheme not in LAWS:
        print(f"external_master: the run's scheme is {scheme}; this master speaks {', '.join(LAWS)}", file=sys.stderr)
        return 2
    period, t0 = float(run["period_s"]), float(run["t0_s"])
    law: Pf | Wave = LAWS[scheme](json.loads(run.get("params", "{}")), period)
    report = [n for n in run.get("report", "").split(",") if n]
    watchdog = float(run["watchdog_s"])
    duration, end = float(run["duration_s"]), float(run["end_s"])
    sends = run.get("sends", "1") == "1"
    home = float(run.get("x0_m", "0.3")) if a.home is None else a.home
    size = int(run["payload_B"])  # every state datagram, both ways: the message and zeros up to this
    pad = bytes(size - MESSAGE.size - FIELD.size * len(report))
    udp_host = run["host"]
    netem = (udp_host, int(run["netem_port"]))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind((udp_host, int(run["port"])))  # send from this very port: the netem checks it
    sock.setblocking(False)
    ctl.sendall(b"READY\n")
    words = _line(ctl).split()
    if words[:1] != ["START"]:
        raise SystemExit(f"external_master: expected START, got {' '.join(words)}")
    epoch_ns = int(words[1])
    ctl.setblocking(False)
    counts = {"sent": 0, "received": 0, "refused": 0, "notices": 0, "stale": 0, "late_ticks": 0}
    pending: list[tuple[float, int, float, float]] = []  # (t_due, seq, field 0, field 1) drained, not yet due
    newest, t_rx = -1, -math.inf  # the newest slave seq taken, and its intended arrival

    def now_s() -> float:
        return (time.monotonic_ns() - epoch_ns) * 1e-9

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
            if magic != MAGIC or ver != VERSION or not (t_due >= t_tick):
                counts["refused"] += 1
            elif mtype == FATE_NOTICE and n == MESSAGE.size:  # a notice is 48 bytes
                counts["notices"] += 1  # allowed to ignore (docs/wire.md section 6)
            elif mtype == SLAVE_STATE and n == size:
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
            time.sleep(delay - 2e-4)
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
        x, v = stroke(t, home, a.peak, a.cycle)
        fm, out = law.step(x, v, fresh, t - t_rx > watchdog)
        if sends and t < a.stop_sending_at:
            msg = MESSAGE.pack(MAGIC, VERSION, MASTER_STATE, k & 0xFFFFFFFF, time.monotonic_ns(), t, t, *out)
            msg += b"".join(FIELD.pack(fm) for _ in report)  # fm_N: the only report a master has
            sock.sendto(msg + pad, netem)
            counts["sent"] += 1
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
    print("external_master: " + "  ".join(f"{k} {n}" for k, n in counts.items()), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
