"""The ``device`` operator source: a real PHANToM Omni / Touch (or ``teleop bridge-sim``) over the
UDP bridge of common/bridge.py drives x_m, and F_m goes back to it as the force command.

Core (``DeviceSource``, sans I/O, time in): per master tick the shell hands it every waiting
datagram with its kernel arrival time (``on_datagram``), the master core asks it for the intention
(``intention(t)``: the newest accepted state's position along ``axis``, mapped with
``master.scale`` and ``master.offset_m``), and after the tick ``reply(t, F_m)`` returns one force
command per state accepted since the last tick, each echoing its state's seq and timestamp and
carrying this tick's force. So the echo means "computed from this state or a newer one", and the
device's round-trip time is the whole loop latency: sampling -> master tick -> rendering.

Safety, master side:
- the force is clamped to ``force_max_N`` (the master core has clamped it to control.f_max_N too);
- no accepted state for ``watchdog_s``: x_m is held, the commanded force is zero, the trip is
  counted and logged, and the source re-locks on the next state from any address and any seq (a
  restarted bridge starts again at seq 0 with a new clock);
- out-of-order and duplicate states (serial-number order on seq) are ignored; so are stale ones:
  a state whose transit (arrival minus device timestamp) exceeds the smallest transit seen by more
  than ``stale_s``. The two clocks need not agree: only differences of transits matter, and the
  smallest transit is let creep up by DRIFT (200 ppm) so clock drift never makes good data stale;
- a datagram that does not decode (short, oversized, wrong magic, wrong version, wrong type,
  non-finite) is counted by kind (``bad_<kind>``) and its first occurrence logged (a version
  mismatch loudly); a state from another address than the locked peer is counted as foreign.
  Every datagram that arrived after the run's epoch is either refused (``bad_*``) or ``received``,
  and every received one is exactly one of accepted, foreign, out_of_order or stale.

The force along ``axis`` is ``-F_m``: the device renders -F_m in the direction in which x_m grows
(master/device.py, Eq. 2), so a positive F_m (the slave pressing on the spring) pushes the hand back.

Shell glue (``BridgePort``): the master's bridge socket, drained at each tick like the netem
socket (not registered with the event loop) with the kernel's arrival stamps, and the replies sent
after the tick. A state that arrived after the tick's intended instant (the tick ran late) waits
for the next tick, so x_m(t) depends only on what had arrived by t. It also keeps the run's
bridge.csv (one row per tick) and bridge.log (the notices: lock, re-locks, watchdog trips,
refusals; the number suppressed after the first 20 at the end).
"""

from __future__ import annotations

import contextlib
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.bridge.protocol import (
    BRIDGE_VERSION,
    FLAG_CLAMPED,
    BridgeError,
    DeviceState,
    ForceCommand,
    Notices,
    decode_state,
    encode_force,
    seq_gap,
    seq_newer,
)
from common.errors import ConfigError
from common.schema import spec

AXES = {"x": (0, 1.0), "y": (1, 1.0), "z": (2, 1.0), "-x": (0, -1.0), "-y": (1, -1.0), "-z": (2, -1.0)}
DRIFT = 200e-6  # the smallest transit may grow this fast (s/s): clock drift between device and master
MAX_REPLIES_PER_TICK = 32  # more states in one tick (a host stall): the oldest go unanswered (counted)
BRIDGE_TRACE_COLUMNS = ("t_s", "dev_seq", "dev_age_s", "x_dev_m", "fcmd_N", "replies", "tripped")
BRIDGE_TRACE_FMT = "%.9g,%d,%.9g,%.9g,%.9g,%d,%d\n"  # integers as integers: a uint32 seq has 10 digits
BRIDGE_TRACE_FILE = "bridge.csv"
BRIDGE_LOG_FILE = "bridge.log"


@dataclass(frozen=True)
class DeviceSourceParams:
    axis: str = field(default="x", metadata=spec(doc="bridge-frame (REP-103) axis driving x_m: x y z -x -y -z"))
    force_max_N: float = field(default=3.3, metadata=spec(gt=0, doc="clamp of every force command sent"))
    watchdog_s: float = field(default=0.05, metadata=spec(gt=0, doc="no state this long: hold x_m, zero force"))
    stale_s: float = field(default=0.02, metadata=spec(gt=0, doc="transit this much above the fastest: dropped"))
    valid_s: float = field(default=0.02, metadata=spec(gt=0, le=4000, doc="device may apply a command this long "
                                                                         "after the state it answers"))

    def check(self, path: str) -> None:
        if self.axis not in AXES:
            raise ConfigError(f"{path}.axis", self.axis, f"expected one of {', '.join(AXES)}")


class DeviceSource:
    """Pure core of the device source; also an ``OperatorSource`` for the master core."""

    def __init__(self, p: DeviceSourceParams, scale: float, offset_m: float) -> None:
        self.p = p
        self.scale = scale
        self.offset_m = offset_m
        self._i, self._sign = AXES[p.axis]
        self.counters: dict[str, int] = {}
        self.notices = Notices()
        self.peer: tuple | None = None
        self.last: DeviceState | None = None
        self.t_rx_s = float("-inf")
        self.tripped = False
        self.driver = "wait"  # what drove x_m at the last intention(): wait | device | hold
        self.fcmd_N = 0.0  # the force component along the axis in the last reply (0: none sent)
        self._transit_min = float("inf")
        self._transit_t = 0.0
        self._pending: list[tuple[DeviceState, float]] = []  # (state, arrival) accepted since the last reply
        self._tx_seq = 0
        self._replies = 0
        self._versions: set[int] = set()

    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    # --- input ----------------------------------------------------------------------------------
    def on_datagram(self, data: bytes, addr: tuple, now_s: float) -> None:
        if now_s < 0.0:  # queued before the run's epoch: the device streams before START
            self.count("before_start")
            return
        try:
            msg = decode_state(data)
        except BridgeError as e:
            self._refuse(e, data, addr)
            return
        self.count("received")
        locked = self.peer is not None and not self._expired(now_s)
        if locked and tuple(addr[:2]) != self.peer:
            self.count("foreign")
            self.notices.once("foreign", f"bridge: ignoring states from {_fmt(addr)}: locked on {_fmt(self.peer)} "
                                         "(logged once; counted)")
            return
        transit = now_s - msg.t_dev_ns * 1e-9
        if locked:
            assert self.last is not None
            if not seq_newer(msg.seq, self.last.seq):
                self.count("out_of_order")
                return
            base = min(self._transit_min + DRIFT * max(0.0, now_s - self._transit_t), transit)
            if transit - base > self.p.stale_s:
                self.count("stale")
                return
            self._transit_min, self._transit_t = base, now_s
            self.count("uplink_gap", seq_gap(msg.seq, self.last.seq))
        else:
            if self.peer is not None:
                self.count("relocks")
                self.notices.say(f"bridge: re-locked on {_fmt(addr)} at seq {msg.seq}, t {now_s:.3f} s")
            else:
                self.notices.say(f"bridge: locked on device {_fmt(addr)} at seq {msg.seq}, t {now_s:.3f} s")
            self.peer = tuple(addr[:2])
            self._transit_min, self._transit_t = transit, now_s
            self.tripped = False
        self.count("accepted")
        self.last = msg
        self.t_rx_s = now_s
        self._pending.append((msg, now_s))

    def _refuse(self, e: BridgeError, data: bytes, addr: tuple) -> None:
        self.count(f"bad_{e.kind}")
        if e.kind == "version":
            v = data[2]
            if v not in self._versions:
                self._versions.add(v)
                self.notices.say(f"bridge: REFUSING version {v} datagrams from {_fmt(addr)}: this master speaks "
                                 f"version {BRIDGE_VERSION}; update the bridge (logged once; counted)")
            return
        self.notices.once(e.kind, f"bridge: refused a datagram from {_fmt(addr)} ({e.kind}): {e.detail} "
                                  "(logged once; counted)")

    def _expired(self, now_s: float) -> bool:
        return now_s - self.t_rx_s > self.p.watchdog_s

    # --- the master core's view -----------------------------------------------------------------
    def intention(self, t_s: float) -> tuple[float, float]:
        s = self.last
        if s is None:
            self.driver = "wait"
            return self.offset_m, 0.0
        k = self.scale * self._sign
        if self._expired(t_s):
            if not self.tripped:
                self.tripped = True
                self.count("watchdog_trips")
                self.notices.say(f"bridge: no device state for {self.p.watchdog_s * 1e3:g} ms at t {t_s:.3f} s: "
                                 "holding x_m, force zero")
            self.driver = "hold"
            return self.offset_m + k * s.pos[self._i], 0.0
        self.driver = "device"
        return self.offset_m + k * s.pos[self._i], k * s.vel[self._i]

    def next_deadline_s(self) -> float | None:
        """When the watchdog fires if nothing arrives (None: not locked, or already tripped)."""
        return None if self.last is None or self.tripped else self.t_rx_s + self.p.watchdog_s

    # --- output ---------------------------------------------------------------------------------
    def reply(self, now_s: float, fm_N: float, sent_s: float | None = None, core_clamped: bool = False) -> list[bytes]:
        """One FORCE_COMMAND per state accepted since the last call, carrying this tick's force
        (computed at ``now_s``); ``sent_s`` is when they go out, for ``hold_us`` (default now_s).
        ``core_clamped``: the master core clamped F_m (control.f_max_N), which flag bit 0 says too."""
        pending, self._pending = self._pending, []
        if len(pending) > MAX_REPLIES_PER_TICK:
            self.count("superseded", len(pending) - MAX_REPLIES_PER_TICK)
            pending = pending[-MAX_REPLIES_PER_TICK:]
        if self.tripped or self._expired(now_s):
            self.fcmd_N = 0.0
            self._replies = 0
            return []
        fmax = self.p.force_max_N
        f = -self._sign * fm_N
        flags = FLAG_CLAMPED if core_clamped else 0
        if f > fmax or f < -fmax:
            f = fmax if f > 0 else -fmax
            flags = FLAG_CLAMPED
        vec = [0.0, 0.0, 0.0]
        vec[self._i] = f
        force = (vec[0], vec[1], vec[2])
        valid_us = int(round(self.p.valid_s * 1e6))
        t_ns = int(round(now_s * 1e9))
        sent = now_s if sent_s is None else sent_s
        out = []
        for s, t_rx in pending:
            hold_us = int(round(max(0.0, sent - t_rx) * 1e6))
            out.append(encode_force(ForceCommand(self._tx_seq, s.seq, valid_us, s.t_dev_ns, t_ns, force, flags,
                                                 hold_us)))
            self._tx_seq += 1
        self.count("replies", len(out))
        if flags and out:
            self.count("clamped")  # ticks whose commands said so
        self.fcmd_N = f if out else self.fcmd_N
        self._replies = len(out)
        return out

    def trace_row(self, t_s: float) -> tuple:
        """The per-tick record (BRIDGE_TRACE_COLUMNS), after ``reply``."""
        s = self.last
        if s is None:
            return (t_s, -1, float("nan"), float("nan"), 0.0, 0, 0)
        return (t_s, s.seq, t_s - self.t_rx_s, self._sign * s.pos[self._i], 0.0 if self.tripped else self.fcmd_N,
                self._replies, int(self.tripped))

    def stats(self) -> dict[str, Any]:
        c = self.counters
        return {"counters": dict(c), "peer": None if self.peer is None else _fmt(self.peer),
                "refused": {k[4:]: v for k, v in c.items() if k.startswith("bad_")},
                "versions_refused": sorted(self._versions), "watchdog_trips": c.get("watchdog_trips", 0),
                "notices": self.notices.stats(),
                "axis": self.p.axis, "force_max_N": self.p.force_max_N, "watchdog_s": self.p.watchdog_s}


def _fmt(addr: tuple | None) -> str:
    return "?" if not addr else f"{addr[0]}:{addr[1]}"


class BridgePort:
    """Shell glue for the master node: bind, drain at each tick, send the replies, and keep the
    run's bridge.csv and bridge.log in ``run_dir`` (the master's stderr is not kept by ``teleop run``)."""

    def __init__(self, source: DeviceSource, host: str, port: int, rcvbuf_B: int, run_dir: Path) -> None:
        from common.records import CsvRecorder  # numpy: not on the CLI's start-up path
        from common.rt.loop import KernelRxStamps, open_udp

        self.source = source
        try:
            self.sock = open_udp(host, port, rcvbuf_B)
        except OSError as e:
            raise ConfigError("realtime.bridge_port", port, f"cannot bind {host}:{port} ({e.strerror})") from None
        self.port = self.sock.getsockname()[1]
        self.rx = KernelRxStamps(self.sock)
        self._held: deque[tuple[bytes, tuple, float]] = deque()  # arrived, not yet due: (data, addr, t)
        self.trace = CsvRecorder(run_dir / BRIDGE_TRACE_FILE, BRIDGE_TRACE_COLUMNS, row_fmt=BRIDGE_TRACE_FMT)
        self._log = (run_dir / BRIDGE_LOG_FILE).open("w", buffering=1)  # line-buffered: rare, and kept on a kill

    def drain(self, of_ns: Callable[[int], float], until_s: float) -> None:
        """Hand the core every state that had arrived by the tick's intended instant ``until_s``;
        a late tick (host stall) keeps later arrivals for the next tick, so x_m(t) is causal.

        Arrivals are kept in the order the socket queued them (the order of their kernel stamps),
        so a tick stops at the first one later than its instant and each state costs one visit. The
        held states used to be re-read whole at every tick: a master behind its schedule (it runs
        the ticks it owes back to back) then paid for the whole backlog at each of them, fell
        further behind and never caught up (in an hour's soak on a loaded host, 12 s into the run
        the master fell to a few ticks a second and stayed there: bench/bench_bridge_soak.py)."""
        src = self.source
        held = self._held
        for data, addr, t_ns in self.rx.recv_all():
            held.append((data, addr, of_ns(t_ns)))
        while held and held[0][2] <= until_s:
            data, addr, t = held.popleft()
            src.on_datagram(data, addr, t)

    def reply(self, now_s: float, fm_N: float, sent_s: float | None = None, core_clamped: bool = False) -> None:
        src = self.source
        out = src.reply(now_s, fm_N, sent_s, core_clamped)
        if out and src.peer is not None:
            for data in out:
                try:
                    self.sock.sendto(data, src.peer)
                except OSError:
                    src.count("send_errors")
        self._write_notices()
        self.trace.append(src.trace_row(now_s))

    def _write_notices(self) -> None:
        for text in self.source.notices.take():
            self._log.write(text + "\n")

    def flush(self) -> None:
        self.trace.flush()

    def close(self) -> None:
        self._write_notices()
        last = self.source.notices.closing_line()
        if last is not None:
            self._log.write(f"bridge: {last}: see the bridge counters in master.json\n")
        self._log.close()
        self.trace.close()
        with contextlib.suppress(OSError):
            self.sock.close()
