"""``teleop survey``: measure a real link with the run's own traffic, and keep every packet's fate.

Two hosts, one ``--listen``ing (the slave's side), one connecting (the master's side). A TCP
connection carries the control: the traffic's settings, an NTP-style clock exchange before and
after the traffic, the start instant, and at the end the listener's record of what it received.
The traffic itself is UDP, exactly what the testbed sends: one datagram of ``traffic.payload_B``
bytes per tick in the project's wire format (common/wire.py; zero fields), the master's at
``k / rate_hz`` and the slave's ``slave_phase`` of a period later, for the directions the scenario
names. A relay in between (the project's own netem, in the tests) sees a run's datagrams.

Clocks (CLOCK_MONOTONIC on each host): each exchange gives t1 (client sends), t2 (listener
receives), t3 (listener replies), t4 (client receives); offset = ((t2 - t1) + (t3 - t4)) / 2
(listener minus client), round trip = (t4 - t1) - (t3 - t2). Of each round of exchanges the one
with the smallest round trip is kept (its offset is within half its round trip of the truth);
the drift is the change of offset between the round before and the round after the traffic.

A packet's fate, in the client's time from the traffic's start: sent at its intended tick;
delivered at that tick plus its one-way delay (receive instant minus the datagram's own send
stamp, moved onto one clock by the offset at that instant), or lost; duplicates and reordering are
counted (a duplicate is not a second fate). The survey directory (never an existing one):

    fates.npz     a run's fate trace (netem/trace.py): replay it with channel.model=trace
    survey.json   settings, clocks, link quality, distances, what happened (a vanished peer)
    summary.json  per direction: loss, loss-burst lengths, duplicates, reordering, delay percentiles
    measurements.csv  with distances: d_m, sent, received per distance (the input of teleop fit)
"""

from __future__ import annotations

import contextlib
import json
import math
import shutil
import socket
import struct
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import TeleopError
from common.messages import MasterState, SlaveState
from common.traffic import TrafficParams
from common.wire import HEAD_B, encode_master, encode_slave
from netem.fates import DELIVERED, DROP_PHY, OUTCOMES
from netem.trace import write_trace_columns

PORT = 47100
SYNC_ROUNDS = 32
START_AHEAD_S = 0.5  # the traffic starts this long after the start message (both sides ready)
DRAIN_S = 0.5  # listened for after the last tick
PEER_SILENT_S = 2.0  # no control reply for this long: the peer is gone
_HEAD = struct.Struct("<2sBBIq")  # magic, version, type, seq, t_send_ns: what a survey reads back


class PeerGoneError(TeleopError):
    """The other host stopped answering."""

    exit_code = 1


def _now_ns() -> int:
    return time.monotonic_ns()


class _Control:
    """Newline-delimited JSON over TCP."""

    def __init__(self, sock: socket.socket) -> None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(PEER_SILENT_S)
        self.sock = sock
        self._buf = b""

    def send(self, msg: dict[str, Any]) -> None:
        try:
            self.sock.sendall(json.dumps(msg).encode() + b"\n")
        except OSError as e:
            raise PeerGoneError(f"the peer is gone ({e})") from None

    def recv(self, timeout_s: float = PEER_SILENT_S) -> dict[str, Any]:
        self.sock.settimeout(timeout_s)
        while b"\n" not in self._buf:
            try:
                chunk = self.sock.recv(1 << 20)
            except (TimeoutError, OSError) as e:
                raise PeerGoneError(f"the peer stopped answering ({e or 'timed out'})") from None
            if not chunk:
                raise PeerGoneError("the peer closed the connection")
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        return json.loads(line)


@dataclass
class _Receiver:
    """Every datagram of the peer's direction: (seq, send stamp, receive instant), duplicates apart."""

    sock: socket.socket
    size_B: int
    seq: list[int] = field(default_factory=list)
    t_send_ns: list[int] = field(default_factory=list)
    t_recv_ns: list[int] = field(default_factory=list)
    duplicates: int = 0
    reordered: int = 0
    stop: threading.Event = field(default_factory=threading.Event)

    def run(self) -> None:
        seen: set[int] = set()
        newest = -1
        self.sock.settimeout(0.1)
        while not self.stop.is_set():
            try:
                data = self.sock.recv(65535)
            except (TimeoutError, BlockingIOError):
                continue
            except OSError:
                return
            t = _now_ns()
            if len(data) < HEAD_B:
                continue
            magic, _v, _ty, seq, t_ns = _HEAD.unpack_from(data)
            if magic != b"TE":
                continue
            if seq in seen:
                self.duplicates += 1
                continue
            seen.add(seq)
            if seq < newest:
                self.reordered += 1
            newest = max(newest, seq)
            self.seq.append(seq)
            self.t_send_ns.append(t_ns)
            self.t_recv_ns.append(t)

    def record(self) -> dict[str, Any]:
        return {"seq": self.seq, "t_send_ns": self.t_send_ns, "t_recv_ns": self.t_recv_ns,
                "duplicates": self.duplicates, "reordered": self.reordered}


UNDER_WAY_S = 0.5  # the listener says "traffic under way" once it has sent this long (a peer may watch for it)


def _send_ticks(sock: socket.socket, dest: tuple[str, int], traffic: TrafficParams, label: str, start_ns: int,
                duration_s: float, stop: threading.Event, sent: list[int], under_way=None) -> None:
    """One datagram per tick of ``label`` at ``start + t0 + k period`` (this host's clock);
    ``under_way()`` once ``UNDER_WAY_S`` of them went out."""
    P, t0 = traffic.period_s, traffic.t0_s(label)
    n = max(0, math.ceil((duration_s - t0) / P - 1e-9))
    master = label == "m2s"
    for k in range(n):
        if stop.is_set():
            return
        tick = t0 + k * P
        due = start_ns + int(round(tick * 1e9))
        while (left := due - _now_ns()) > 0:
            time.sleep(min(left * 1e-9, 0.0005) if left > 200_000 else 0)
        data = (encode_master(MasterState(k, tick, 0.0, 0.0), _now_ns(), traffic.payload_B) if master
                else encode_slave(SlaveState(k, tick, 0.0, 0.0), _now_ns(), traffic.payload_B))
        try:
            sock.sendto(data, dest)
        except OSError:
            continue  # a full buffer or no route: the packet is lost, as on the link
        sent[0] = k + 1
        if under_way is not None and tick >= UNDER_WAY_S:
            under_way()
            under_way = None


def _exchange(ctl: _Control, rounds: int) -> dict[str, Any]:
    """NTP-style rounds (client side): the minimum-RTT exchange's offset and its uncertainty."""
    best: tuple[int, int, int] | None = None  # rtt, offset, t4
    rtts = []
    for _ in range(rounds):
        t1 = _now_ns()
        ctl.send({"op": "sync", "t1": t1})
        r = ctl.recv()
        t4 = _now_ns()
        rtt = (t4 - t1) - (r["t3"] - r["t2"])
        off = ((r["t2"] - t1) + (r["t3"] - t4)) // 2
        rtts.append(rtt)
        if best is None or rtt < best[0]:
            best = (rtt, off, t4)
    assert best is not None
    return {"offset_ns": best[1], "rtt_min_ns": best[0], "uncertainty_ns": best[0] // 2, "at_ns": best[2],
            "rtt_median_ns": int(np.median(rtts)), "exchanges": rounds}


def link_quality() -> dict[str, Any]:
    """What the operating system says about the wireless link, where it says anything."""
    out: dict[str, Any] = {}
    with contextlib.suppress(OSError):
        out["proc_net_wireless"] = Path("/proc/net/wireless").read_text().splitlines()[2:]
    iw = shutil.which("iw")
    if iw:
        try:
            dev = subprocess.run([iw, "dev"], capture_output=True, text=True, timeout=2).stdout
            for name in [ln.split()[1] for ln in dev.splitlines() if ln.strip().startswith("Interface")]:
                dump = subprocess.run([iw, "dev", name, "station", "dump"], capture_output=True, text=True,
                                      timeout=2).stdout
                out.setdefault("iw_station_dump", {})[name] = [ln.strip() for ln in dump.splitlines()
                                                              if "signal" in ln]
        except (OSError, subprocess.SubprocessError, IndexError):
            pass
    return out


def listen(port: int = PORT, bind: str = "0.0.0.0", data_to: tuple[str, int] | None = None,
           accept_s: float = 60.0, log=print) -> dict[str, Any]:
    """Serve one survey: the slave's side. Returns what it recorded (also sent to the client)."""
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    udp.bind((bind, port))
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind((bind, port))
    srv.listen(1)
    srv.settimeout(accept_s)
    log(f"READY survey listening on {bind}:{port}", flush=True)
    try:
        conn, addr = srv.accept()
    except TimeoutError:
        raise PeerGoneError(f"no survey client within {accept_s:g} s") from None
    ctl = _Control(conn)
    hello = ctl.recv()
    traffic = TrafficParams(**hello["traffic"])
    duration_s = float(hello["duration_s"])
    dest = data_to or (addr[0], int(hello["data_port"]))
    rx = _Receiver(udp, traffic.payload_B)
    th = threading.Thread(target=rx.run, daemon=True)
    th.start()
    ctl.send({"op": "ok"})
    stop, sent = threading.Event(), [0]
    sender: threading.Thread | None = None
    try:
        while True:
            m = ctl.recv(timeout_s=duration_s + 30.0)
            if m["op"] == "sync":
                t2 = _now_ns()
                ctl.send({"op": "sync", "t1": m["t1"], "t2": t2, "t3": _now_ns()})
            elif m["op"] == "start":
                start_ns = int(m["start_client_ns"]) + int(m["offset_ns"])  # onto this host's clock
                if traffic.sends("s2m"):
                    def said() -> None:
                        log(f"survey: traffic under way ({UNDER_WAY_S:g} s sent)", flush=True)

                    sender = threading.Thread(target=_send_ticks, args=(udp, dest, traffic, "s2m", start_ns,
                                                                        duration_s, stop, sent, said), daemon=True)
                    sender.start()
                ctl.send({"op": "started"})
            elif m["op"] == "report":
                rec = {"op": "report", "sent": sent[0], "received": rx.record(), "link": link_quality()}
                ctl.send(rec)
                return rec
    except PeerGoneError as e:
        log(f"survey: {e}; what was received is kept in memory only (the client writes the survey)")
        return {"sent": sent[0], "received": rx.record(), "vanished": str(e)}
    finally:
        stop.set()
        rx.stop.set()
        if sender is not None:
            sender.join(timeout=2)
        conn.close()
        srv.close()
        udp.close()


def survey(host: str, traffic: TrafficParams, duration_s: float, port: int = PORT, data_port: int = 0,
           data_to: tuple[str, int] | None = None, distance: list[tuple[float, float]] | None = None,
           log=print) -> dict[str, Any]:
    """The master's side: run the survey against a listener at ``host:port``; what both recorded."""
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    udp.bind(("0.0.0.0", data_port))
    try:
        conn = socket.create_connection((host, port), timeout=10)
    except OSError as e:
        udp.close()
        raise TeleopError(f"{host}:{port}: no survey listener ({e.strerror or e}); start `teleop survey --listen` "
                          "there first") from None
    ctl = _Control(conn)
    rx = _Receiver(udp, traffic.payload_B)
    th = threading.Thread(target=rx.run, daemon=True)
    th.start()
    out: dict[str, Any] = {"traffic": _traffic_plain(traffic), "duration_s": duration_s, "host": host,
                           "port": port, "distance": distance, "link_client": link_quality()}
    stop, sent = threading.Event(), [0]
    sender = None
    try:
        ctl.send({"op": "hello", "traffic": _traffic_plain(traffic), "duration_s": duration_s,
                  "data_port": udp.getsockname()[1]})
        ctl.recv()
        before = _exchange(ctl, SYNC_ROUNDS)
        out["clock_before"] = before
        start_ns = _now_ns() + int(START_AHEAD_S * 1e9)
        out["start_ns"] = start_ns
        ctl.send({"op": "start", "start_client_ns": start_ns, "offset_ns": before["offset_ns"]})
        ctl.recv()
        if traffic.sends("m2s"):
            sender = threading.Thread(target=_send_ticks, args=(udp, data_to or (host, port), traffic, "m2s",
                                                                start_ns, duration_s, stop, sent), daemon=True)
            sender.start()
        # the control stays quiet during the traffic (it shares the link); then the peer must answer
        end = start_ns + int((duration_s + DRAIN_S) * 1e9)
        while _now_ns() < end:
            time.sleep(0.05)
        out["clock_after"] = _exchange(ctl, SYNC_ROUNDS)
        ctl.send({"op": "report"})
        rep = ctl.recv(timeout_s=30.0)
        out["peer"] = {"sent": rep["sent"], "received": rep["received"], "link": rep.get("link")}
    except PeerGoneError as e:
        out["vanished"] = str(e)
        out["vanished_after_s"] = (_now_ns() - out.get("start_ns", _now_ns())) * 1e-9
        log(f"survey: {e}; keeping what this side recorded")
    finally:
        stop.set()
        if sender is not None:
            sender.join(timeout=2)
        time.sleep(0.05)
        rx.stop.set()
        th.join(timeout=1)
        conn.close()
        udp.close()
    out["sent"] = sent[0]
    out["received"] = rx.record()
    return out


def _traffic_plain(tr: TrafficParams) -> dict[str, Any]:
    return {"rate_hz": tr.rate_hz, "payload_B": tr.payload_B, "directions": tr.directions,
            "slave_phase": tr.slave_phase}


def _offset_at(rec: dict[str, Any], t_ns: np.ndarray) -> np.ndarray:
    """Listener minus client clock at client instants ``t_ns``: the offset before, moved by the drift."""
    b, a = rec["clock_before"], rec.get("clock_after")
    if a is None or a["at_ns"] == b["at_ns"]:
        return np.full(len(t_ns), float(b["offset_ns"]))
    drift = (a["offset_ns"] - b["offset_ns"]) / (a["at_ns"] - b["at_ns"])
    return b["offset_ns"] + drift * (t_ns - b["at_ns"])


def fate_columns(rec: dict[str, Any]) -> dict[str, np.ndarray]:
    """Both directions' fates as FateLog columns (client time from the traffic's start)."""
    tr = TrafficParams(**rec["traffic"])
    parts = []
    for d, label in ((0, "m2s"), (1, "s2m")):
        if not tr.sends(label):
            continue
        if label == "m2s" and "peer" not in rec:
            continue  # the listener's record never came: this direction's fates are unknown
        got = rec["peer"]["received"] if label == "m2s" else rec["received"]
        n = rec["sent"] if label == "m2s" else rec["peer"]["sent"] if "peer" in rec else (max(got["seq"]) + 1
                                                                                           if got["seq"] else 0)
        seq = np.arange(n, dtype=np.int64)
        tick = tr.t0_s(label) + seq * tr.period_s
        t_del = np.full(n, np.nan)
        k = np.asarray(got["seq"], dtype=np.int64)
        keep = k < n
        k = k[keep]
        ts = np.asarray(got["t_send_ns"], dtype=np.float64)[keep]
        tr_ns = np.asarray(got["t_recv_ns"], dtype=np.float64)[keep]
        # m2s: sent on the client's clock, received on the listener's; s2m the other way round
        delay = (tr_ns - _offset_at(rec, ts)) - ts if label == "m2s" else tr_ns - (ts - _offset_at(rec, tr_ns))
        t_del[k] = tick[k] + delay * 1e-9
        lost = np.isnan(t_del)
        parts.append({"direction": np.full(n, d, np.uint8), "seq": seq, "t_enqueue_s": tick,
                      "attempts": np.ones(n, np.uint16),
                      "outcome": np.where(lost, OUTCOMES.index(DROP_PHY), OUTCOMES.index(DELIVERED)).astype(np.uint8),
                      "t_deliver_s": t_del, "t_mac_s": np.full(n, np.nan), "rx_offset": np.zeros(n, np.int64),
                      "rx_dBm": np.zeros(0, np.float32), "ack_dBm": np.zeros(0, np.float32)})
    from netem.trace import concat_columns, time_order

    return time_order(concat_columns(parts)) if parts else concat_columns([])


def burst_lengths(lost: np.ndarray) -> dict[int, int]:
    """Runs of consecutive losses: length -> how many."""
    out: dict[int, int] = {}
    run = 0
    for x in [*lost.tolist(), False]:
        if x:
            run += 1
        elif run:
            out[run] = out.get(run, 0) + 1
            run = 0
    return dict(sorted(out.items()))


def summarize(rec: dict[str, Any], cols: dict[str, np.ndarray]) -> dict[str, Any]:
    dirs = {}
    for d, label in ((0, "m2s"), (1, "s2m")):
        m = cols["direction"] == d
        if not m.any():
            continue
        lost = cols["outcome"][m] != OUTCOMES.index(DELIVERED)
        delay_ms = (cols["t_deliver_s"][m] - cols["t_enqueue_s"][m])[~lost] * 1e3
        got = rec["received"] if label == "s2m" else rec["peer"]["received"]
        bursts = burst_lengths(lost)
        nb = sum(bursts.values())
        dirs[label] = {
            "sent": int(m.sum()), "delivered": int((~lost).sum()), "lost": int(lost.sum()),
            "loss": float(lost.mean()), "duplicated": got["duplicates"], "reordered": got["reordered"],
            "loss_bursts": {str(k): v for k, v in bursts.items()},
            "mean_burst": (sum(k * v for k, v in bursts.items()) / nb) if nb else None,
            "delay_ms": ({q: float(np.percentile(delay_ms, p)) for q, p in
                          (("p50", 50), ("p90", 90), ("p99", 99), ("max", 100))} | {"min": float(delay_ms.min())}
                         if len(delay_ms) else None)}
    b, a = rec["clock_before"], rec.get("clock_after")
    clock = {"offset_before_us": b["offset_ns"] / 1e3, "uncertainty_before_us": b["uncertainty_ns"] / 1e3}
    if a is not None:
        clock |= {"offset_after_us": a["offset_ns"] / 1e3, "uncertainty_after_us": a["uncertainty_ns"] / 1e3,
                  "drift_ppm": (a["offset_ns"] - b["offset_ns"]) / (a["at_ns"] - b["at_ns"]) * 1e6}
    return {"directions": dirs, "clock": clock, "complete": "vanished" not in rec,
            **({"vanished": rec["vanished"], "vanished_after_s": rec["vanished_after_s"]}
               if "vanished" in rec else {})}


def distance_at(schedule: list[tuple[float, float]], t_s: np.ndarray) -> np.ndarray:
    ts, ds = zip(*schedule, strict=True)
    return np.interp(t_s, ts, ds)


def measurements(cols: dict[str, np.ndarray], schedule: list[tuple[float, float]]) -> list[tuple[float, int, int]]:
    """(d_m, sent, received) per distinct distance of the schedule (every direction's packets)."""
    d = np.round(distance_at(schedule, cols["t_enqueue_s"]), 3)
    ok = cols["outcome"] == OUTCOMES.index(DELIVERED)
    return [(float(x), int((d == x).sum()), int((ok & (d == x)).sum())) for x in np.unique(d)]


def write_survey(out: Path, rec: dict[str, Any]) -> dict[str, Any]:
    """The survey directory (``out`` must be new or empty: the caller checks, common/outdir.py)."""
    if "start_ns" not in rec:
        raise PeerGoneError(f"the peer vanished before the traffic started ({rec.get('vanished')}): nothing recorded")
    out.mkdir(parents=True, exist_ok=True)
    cols = fate_columns(rec)
    write_trace_columns(out / "fates.npz", cols, {"source": "teleop survey", "model": "survey",
                                                   "traffic": rec["traffic"], "duration_s": rec["duration_s"]})
    summary = summarize(rec, cols)
    if rec.get("distance"):
        rows = measurements(cols, rec["distance"])
        with (out / "measurements.csv").open("w") as fh:
            fh.write("d_m,sent,received\n" + "".join(f"{d:g},{s},{r}\n" for d, s, r in rows))
        summary["measurements"] = [{"d_m": d, "sent": s, "received": r} for d, s, r in rows]
    meta = {k: v for k, v in rec.items() if k not in ("received", "peer")}
    meta["peer"] = {k: v for k, v in rec.get("peer", {}).items() if k != "received"}
    (out / "survey.json").write_text(json.dumps(meta, indent=1, sort_keys=True))
    (out / "summary.json").write_text(json.dumps(summary, indent=1, sort_keys=True))
    return summary
