"""What the live views of ``teleop run`` show, from the processes' STAT lines.

`RunView` turns the sequence of status batches the orchestrator hands its ``show`` callback
(testbed/realtime.py, one call per STAT line, every ``realtime.status_s`` per process) into what
both views draw: the errors in the master's view, the loss per direction per status window, the
offered rate over the last second, the running indices and the region so far. The terminal
dashboard (teleop/dashboard.py) and the Foxglove WebSocket server of ``teleop run --foxglove``
(`FoxglovePublisher`, docs/live.md) are two consumers of it; cmd_run.py hands each batch to both.

The Foxglove topics reuse the names and fields of ``teleop export --mcap`` where they mean the same
(``/master.xm_m``, ``/slave.xs_m``, ``/loss.m2s``, ...), so tools/foxglove-live-layout.json shows a
live run and an exported one alike. foxglove-sdk (~50 MB with its Rust core) is the optional extra
``live``, imported only for ``--foxglove``.
"""

from __future__ import annotations

import ipaddress
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from common.errors import ConfigError, TeleopError
from common.roles import PERIODIC_ROLES
from testbed.indices import INDEX_NAMES, Thresholds
from testbed.summary import HOST_LATE_MAX_SHARE, behind_text

DIRECTIONS = ("m2s", "s2m")
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
RATE_WINDOW_S = 1.0  # the offered rate is counted over this much of the run's traffic
HISTORY = 600  # samples kept per trace for the sparklines (150 s at the default 4 per second)


def parse_endpoint(text: str) -> tuple[str, int]:
    """``--foxglove [HOST:PORT]``: ``HOST:PORT``, ``:PORT``, ``PORT``, ``HOST`` or ``[v6]:PORT``."""
    text = text.strip()
    host, port_s = DEFAULT_HOST, ""
    if text.startswith("["):  # [::1]:8765
        inside, _, rest = text[1:].partition("]")
        host, port_s = inside, rest.removeprefix(":")
    elif text.isdigit():
        port_s = text
    elif text.count(":") == 1:
        h, port_s = text.split(":")
        host = h or DEFAULT_HOST
    elif text:
        host = text
    try:
        port = int(port_s) if port_s else DEFAULT_PORT
    except ValueError:
        raise ConfigError("--foxglove", text, "expected HOST:PORT, :PORT or PORT") from None
    if not 0 <= port <= 65535:
        raise ConfigError("--foxglove", text, "the port must be in 0..65535")
    if not host:
        raise ConfigError("--foxglove", text, "expected HOST:PORT, :PORT or PORT")
    return host, port


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a name other than localhost: it may resolve to anything


def _num(v: Any) -> float | None:
    """A finite float, or None (JSON null) for missing and NaN values."""
    if v is None:
        return None
    f = float(v)
    return f if math.isfinite(f) else None


@dataclass
class _Direction:
    loss_window: float | None = None  # lost / offered since the netem's previous line
    rate_per_s: float | None = None
    history: deque = field(default_factory=lambda: deque(maxlen=HISTORY))
    _prev: tuple[int, int] | None = None  # (offered, lost) at the previous line
    _counts: deque = field(default_factory=deque)  # (run time clipped to the traffic, offered)


class RunView:
    """The live state of one run, updated with each status batch (``update``)."""

    def __init__(self, duration_s: float, H: float, thresholds: Thresholds | None = None) -> None:
        self.duration_s = duration_s
        self.H = H
        self.th = thresholds or Thresholds()
        self.stats: dict[str, dict[str, Any]] = {}
        self.dirs = {d: _Direction() for d in DIRECTIONS}
        self.ex_mm: deque = deque(maxlen=HISTORY)  # x_m - x_s as the master holds it
        self.eF_N: deque = deque(maxlen=HISTORY)  # F_m / H - F_s as the master holds it
        self._seen: dict[str, int] = {}

    def update(self, stats: dict[str, dict[str, Any]]) -> set[str]:
        """Take the orchestrator's batch (the latest line of each role); returns the roles whose line
        is new since the last call (the orchestrator calls once per line, with the whole dict)."""
        new = {r for r, s in stats.items() if self._seen.get(r) != id(s)}
        self._seen = {r: id(s) for r, s in stats.items()}
        self.stats = stats
        if "master" in new:
            e = self.errors()
            if e is not None:
                self.ex_mm.append(e[0] * 1e3)
                self.eF_N.append(e[1])
        if "netem" in new:
            self._netem(stats["netem"])
        return new

    def _netem(self, n: dict[str, Any]) -> None:
        # Traffic stops at duration_s: a line written during the drain after it would spread the
        # last window's packets over time that had none (the "664 /s" at the end).
        t = min(n.get("t_s", 0.0), self.duration_s)
        for d, st in self.dirs.items():
            x = n.get(d, {})
            off, lost = x.get("offered", 0), x.get("lost", 0)
            if st._prev is not None and off > st._prev[0]:
                st.loss_window = (lost - st._prev[1]) / (off - st._prev[0])
                st.history.append(st.loss_window)
            st._prev = (off, lost)
            q = st._counts
            if not q or t > q[-1][0]:
                q.append((t, off))
            while len(q) > 2 and q[1][0] <= t - RATE_WINDOW_S:
                q.popleft()
            if len(q) >= 2 and q[-1][0] > q[0][0]:
                st.rate_per_s = (q[-1][1] - q[0][1]) / (q[-1][0] - q[0][0])

    @property
    def t_s(self) -> float:
        # an external master has no clock line of its own (its stand-in says 0): the slave's then
        clock = "slave" if self.stats.get("master", {}).get("external") else "master"
        return max(0.0, self.stats.get(clock, {}).get("t_s", 0.0))

    def external(self) -> dict[str, Any] | None:
        """What is known, live, of an external role (realtime.external), which sends no status line:
        the datagrams the netem took from it (``sent``), the frames it released to it
        (``received``) and its last values as the testbed's role received them (``rx``); None
        without one."""
        for role in PERIODIC_ROLES:
            if self.stats.get(role, {}).get("external"):
                n = self.stats.get("netem", {})
                tx, to = ("m2s", "s2m") if role == "master" else ("s2m", "m2s")
                peer = self.stats.get("slave" if role == "master" else "master", {})
                rx = ({"xm_m": peer.get("xm_rx_m")} if role == "master"
                      else {"xs_m": peer.get("xs_rx_m"), "fs_N": peer.get("fs_rx_N")})
                return {"role": role, "sent": n.get(tx, {}).get("offered"), "received": n.get(to, {}).get("delivered"),
                        "rx": rx}
        return None

    def errors(self) -> tuple[float, float] | None:
        """(e_x in m, e_F in N) in the master's view, the errors its running indices integrate."""
        m = self.stats.get("master", {})
        xs, fs = m.get("xs_rx_m"), m.get("fs_rx_N")
        if xs is None or fs is None:
            return None
        return m.get("xm_m", 0.0) - xs, m.get("fm_N", 0.0) / self.H - fs

    def running(self) -> dict[str, float]:
        r = self.stats.get("master", {}).get("running", {})
        return {n: r[n] for n in INDEX_NAMES if n in r}

    def index_region(self) -> str:
        region = "acceptable"
        for name, v in self.running().items():
            lo, hi = self.th.for_index(name)
            if v > hi:
                return "unacceptable"
            if v > lo:
                region = "marginal"
        return region

    def host_limited(self) -> bool:
        shares = [h.get("host_late", 0) / h["received"] for h in self.hosts().values() if h.get("received")]
        return bool(shares) and max(shares) > HOST_LATE_MAX_SHARE

    def verdict(self) -> tuple[str, str]:
        """(region so far, why): host-limited once too many packets missed their tick (the twin
        then judges the run at the end, testbed/summary.py); said too when the schedule has fallen
        behind the clock (the run is then slower than real time, and may not cover its duration)."""
        if self.host_limited():
            return "host-limited", "the twin's verdict for these packet fates comes at the end"
        why = "running indices, master's view"
        behind = behind_text(self.stats, self.duration_s)
        return self.index_region(), why if behind is None else f"{why}; {behind}"

    def hosts(self) -> dict[str, dict[str, Any]]:
        """The testbed's own roles' timing health (an external role has none to show: ``external``)."""
        return {r: self.stats[r].get("host", {}) for r in PERIODIC_ROLES
                if r in self.stats and not self.stats[r].get("external")}


# -- Foxglove ---------------------------------------------------------------------------------------

_NUM = {"type": ["number", "null"]}
_INT = {"type": "integer"}


def _obj(title: str, description: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "description": description, "type": "object",
            "properties": {"t_s": {"type": "number", "description": "run time, s"}, **props}}


_DIR = {"type": "object", "properties": {"offered": _INT, "delivered": _INT, "lost": _INT, "in_flight": _INT,
                                         "rate_per_s": _NUM, "delay_p50_us": _NUM, "loss_window": _NUM}}
_HOST = {"type": "object", "properties": {"ticks": _INT, "late_ticks": _INT, "received": _INT, "host_late": _INT,
                                          "waits": _INT, "behind_s": _NUM, "send_error_p99_us": _NUM,
                                          "send_error_max_us": _NUM}}

# topic -> JSON Schema. /master, /slave and /loss carry the fields of `teleop export --mcap` too.
SCHEMAS: dict[str, dict[str, Any]] = {
    "/master": _obj("master", "the master's state and what it holds of the slave's (its status line)",
                    {"xm_m": _NUM, "fm_N": _NUM, "xs_rx_m": _NUM, "fs_rx_N": _NUM,
                     "ex_m": {**_NUM, "description": "x_m - x_s, master's view"},
                     "eF_N": {**_NUM, "description": "F_m/H - F_s, master's view"}}),
    "/slave": _obj("slave", "the slave's state (its status line)",
                   {"xs_m": _NUM, "fs_N": _NUM, "u_V": _NUM, "xm_rx_m": _NUM, "watchdog": {"type": "boolean"}}),
    "/loss": _obj("loss", "loss per direction since the netem's previous status line, and the last drawn "
                          "received power", {"m2s": _NUM, "s2m": _NUM, "rx_dBm": _NUM}),
    "/channel": _obj("channel", "the channel's state: counts per direction, distance, power, relay lateness",
                     {"m2s": _DIR, "s2m": _DIR, "d_m": _NUM, "mean_dBm": _NUM, "rx_dBm": _NUM,
                      "release_error_p99_us": _NUM, "release_error_max_us": _NUM}),
    "/host": _obj("host", "how the host keeps up: ticks a period late, packets late for their tick",
                  {"master": _HOST, "slave": _HOST}),
    "/indices": _obj("indices", "running indices, master's view, in Table III's units (integrals per "
                                "normalise_to_s)", {n: _NUM for n in INDEX_NAMES}),
    "/verdict": _obj("verdict", "the region so far; final: the run's verdict from summary.json",
                     {"region": {"type": "string"}, "why": {"type": "string"}, "final": {"type": "boolean"},
                      "source": {"type": ["string", "null"]},
                      "indices": {"type": ["object", "null"], "properties": {n: _NUM for n in INDEX_NAMES}}}),
}


class FoxglovePublisher:
    """A Foxglove WebSocket server (foxglove-sdk) fed with the run's status batches.

    Message times are the run's wall-clock epoch plus each line's run time, so a live view and
    the MCAP export of the same run share one time axis."""

    def __init__(self, host: str, port: int, duration_s: float, H: float, thresholds: Thresholds | None = None,
                 name: str = "teleop run") -> None:
        try:
            import foxglove
        except ImportError:
            raise TeleopError("--foxglove needs the foxglove-sdk package: pip install 'teleop-emulator[live]'") \
                from None
        self.view = RunView(duration_s, H, thresholds)
        self._ctx = foxglove.Context()  # not the global one: nothing else in the process logs to it
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port, context=self._ctx)
        except Exception as e:  # the SDK raises its own error types (port in use, bad address)
            raise TeleopError(f"--foxglove {host}:{port}: cannot start the server: {e}") from None
        self.port = self.server.port
        self.channels = {t: foxglove.Channel(t, schema=s, context=self._ctx) for t, s in SCHEMAS.items()}
        self._epoch_ns: int | None = None

    def _log(self, topic: str, t_s: float, msg: dict[str, Any]) -> None:
        if self._epoch_ns is None:
            self._epoch_ns = time.time_ns() - int(t_s * 1e9)
        self.channels[topic].log({"t_s": t_s, **msg}, log_time=self._epoch_ns + int(t_s * 1e9))

    def update(self, stats: dict[str, dict[str, Any]]) -> None:
        v = self.view
        new = v.update(stats)
        if "master" in new:
            m = stats["master"]
            e = v.errors()
            self._log("/master", m.get("t_s", 0.0), {
                "xm_m": _num(m.get("xm_m")), "fm_N": _num(m.get("fm_N")), "xs_rx_m": _num(m.get("xs_rx_m")),
                "fs_rx_N": _num(m.get("fs_rx_N")), "ex_m": None if e is None else _num(e[0]),
                "eF_N": None if e is None else _num(e[1])})
            self._log("/indices", m.get("t_s", 0.0), {k: _num(x) for k, x in v.running().items()})
            region, why = v.verdict()
            self._log("/verdict", m.get("t_s", 0.0), {"region": region, "why": why, "final": False,
                                                      "source": None, "indices": None})
            self._log("/host", m.get("t_s", 0.0), v.hosts())
        if "slave" in new:
            s = stats["slave"]
            self._log("/slave", s.get("t_s", 0.0), {"xs_m": _num(s.get("xs_m")), "fs_N": _num(s.get("fs_N")),
                                                    "u_V": _num(s.get("u_V")), "xm_rx_m": _num(s.get("xm_rx_m")),
                                                    "watchdog": bool(s.get("watchdog", False))})
        if "netem" in new:
            n = stats["netem"]
            t = n.get("t_s", 0.0)
            radio = n.get("radio", {})
            self._log("/loss", t, {**{d: v.dirs[d].loss_window for d in DIRECTIONS},
                                   "rx_dBm": _num(radio.get("rx_dBm"))})
            rel = n.get("release_error_us", {})
            self._log("/channel", t, {
                **{d: {**{k: n.get(d, {}).get(k, 0) for k in ("offered", "delivered", "lost", "in_flight")},
                       "delay_p50_us": _num(n.get(d, {}).get("delay_p50_us")),
                       "rate_per_s": v.dirs[d].rate_per_s, "loss_window": v.dirs[d].loss_window}
                   for d in DIRECTIONS},
                "d_m": _num(radio.get("d_m")), "mean_dBm": _num(radio.get("mean_dBm")),
                "rx_dBm": _num(radio.get("rx_dBm")), "release_error_p99_us": _num(rel.get("p99")),
                "release_error_max_us": _num(rel.get("max"))})

    def final(self, summary: dict[str, Any]) -> None:
        """The run's verdict (summary.json's), once the run has been judged."""
        verdict = summary.get("verdict") or {}
        region = verdict.get("region") or summary.get("region") or "unknown"
        ind = verdict.get("indices") or summary.get("indices") or {}
        why = "the run's verdict (summary.json)"
        silent = verdict.get("peer_silent")
        if silent:  # no verdict: not the wall-clock region over part of the run as if it were one
            region, why = "none", f"the external {silent['role']} went silent at {silent['from_s']:.2f} s"
        # stamped after every live line, so "the latest verdict" in Foxglove is this one
        t_last = max([s.get("t_s", 0.0) for s in self.view.stats.values()] + [summary.get("ran_s") or 0.0])
        self._log("/verdict", t_last, {
            "region": region, "why": why, "final": True,
            "source": verdict.get("source"), "indices": {n: _num(ind.get(n)) for n in INDEX_NAMES}})

    def stop(self, linger_s: float = 0.3) -> None:
        time.sleep(linger_s)  # the last messages are queued per client: let them go out
        self.server.stop()


def combine(*consumers: Callable[[dict[str, dict[str, Any]]], None] | None):
    """One ``show`` callback for the orchestrator from several (None ones skipped); None if none."""
    live = [c for c in consumers if c is not None]
    if not live:
        return None

    def show(stats: dict[str, dict[str, Any]]) -> None:
        for c in live:
            c(stats)

    return show
