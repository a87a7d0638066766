"""The one wire protocol between master, netem and slave: fixed little-endian binary layout.

A state datagram (MASTER_STATE, SLAVE_STATE) is the 32-byte head below, then the run's control
scheme's payload fields for its direction as float64 (k of them, at most ``MAX_FIELDS``:
common/schemes/, docs/wire.md section 3), then zero bytes up to the run's packet size,
``traffic.payload_B`` (common/traffic.py): the datagrams on the sockets have the size the channel
models charge airtime for. The padding carries nothing and receivers do not read it (not even to
check it is zero); a state datagram of any other length is refused (``short`` / ``oversized``). A
FATE_NOTICE is outside the emulated link (netem -> receiver, no airtime) and stays the bare 48 bytes
whatever the run's size; so does a SILENT_TICK (sender -> netem: a tick the deadband codec kept home).

    offset size  field
    0      2     magic   b"TE"
    2      1     version (WIRE_VERSION)
    3      1     type    (MSG_MASTER_STATE | MSG_SLAVE_STATE | MSG_FATE_NOTICE | MSG_SILENT_TICK)
    4      4     seq     uint32, per sender, +1 per message
    8      8     t_send_ns  int64, sender's CLOCK_MONOTONIC at send (ns); one clock on one host
    16     8     t_tick_s   float64, the sender's *intended* tick instant (s since the run's epoch)
    24     8     t_due_s    float64, the intended arrival at the receiver (s since the run's epoch):
                            the sender writes t_tick_s (a zero-delay link), the netem overwrites it
                            with the channel's emulated delivery time
    32     8 k   float64 x k  the scheme's fields for this direction, in its order (pf: x_m, v_m
                            master -> slave; x_s, F_s slave -> master). FATE_NOTICE: 1 dropped / 0 held, 0
    32+8k  n     zero     state datagrams only: padding to payload_B (n = payload_B - 32 - 8 k)
    total payload_B bytes (a state), 48 bytes (a fate notice)

A FATE_NOTICE goes from the netem to a receiver, outside the emulated link, for a frame the
channel dropped or holds (delay): its seq and t_tick_s are the frame's, t_due_s the emulated
delivery (= t_tick_s when dropped). Only receivers take it; the netem refuses it as a ``type``.

A SILENT_TICK goes from a sender to the netem, outside the emulated link, for a tick whose state
the send policy kept home (``control.send: deadband``): its seq and t_tick_s are the tick's, both
fields 0. The netem offers nothing to the channel for it and tells the receiver, by a dropped fate
notice, that nothing of that tick is coming, so a receiver's conservative wait (docs/realtime.md)
has evidence of every tick. Only the netem takes it; a receiver refuses it as a ``type``.

Why version 4: the payload became the scheme's vector of k fields (version 3 carried two, always).
With ``pf`` the bytes are version 3's but for the version word; a peer written for version 3 is
refused once, at the external roles' HELLO (docs/wire.md), rather than misreading a scheme's fields.
Why version 3: the datagram's length became the run's ``payload_B`` (version 2 was always 48 bytes).

Why two intended times (since version 2): a process that runs late sends late, and a receiver that runs
late drains many packets at once, so arrival order in wall time is not the twin's information
flow. With ``t_tick_s`` the netem offers each frame to the channel model at the instant the twin
would (so its decisions and delivery times are the twin's), and with ``t_due_s`` a receiver applies
each packet at the first tick the twin would have applied it at, however late that tick runs
(docs/realtime.md, "Causal time"). Both are float64 seconds, exactly the numbers the cores compute
with, so no rounding separates wall from twin.

``struct`` rather than msgpack: a fixed layout is what a C peer can write from this comment alone,
and it costs ~0.2 us per message instead of ~1 us. A datagram that does not decode raises
``WireError`` (a RemoteProtocolError) with a ``kind`` the shells count; it never reaches a core.
Non-finite and absurd numbers (``LIMITS``) are refused here, so they never reach the plant or the
device; so are times that are not finite or a due time before the tick (``time``). A run's
processes check tighter limits, per field, derived from its plant, device and scheme
(``WireLimits``; the composition layer builds them: testbed/nodes.py), and sequence numbers against
a bounded forward window (``SeqWindow``): docs/realtime.md, "What a receiver accepts". How many
fields a type carries is the length of its entry in the limits table.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass

from common.errors import RemoteProtocolError
from common.messages import FateNotice, MasterState, SlaveState

MAGIC = b"TE"
WIRE_VERSION = 4
MSG_MASTER_STATE = 1
MSG_SLAVE_STATE = 2
MSG_FATE_NOTICE = 3
MSG_SILENT_TICK = 4

_HEADER = struct.Struct("<2sBBIqdd")  # through t_due_s: what the netem reads
HEAD_B = _HEADER.size  # 32: the payload fields start here
MAX_FIELDS = 4  # payload fields a state carries at most (common/schemes/context.py NPAY)
_STATE = struct.Struct("<2sBBIqdddd")  # a head and two fields: a fate notice, pf's states
_DUE = struct.Struct("<d")
DUE_OFFSET = 24
MESSAGE_B = _STATE.size  # 48: a fate notice, and pf's smallest state datagram (payload_B = 48, no padding)
MAX_DATAGRAM_B = 2048  # receive buffer per datagram: anything longer is oversized by definition
#: the largest UDP payload IPv4 carries (65535 - 8 UDP - 20 IP): the largest payload_B a run can send
MAX_UDP_PAYLOAD_B = 65507


def rx_buffer_B(size_B: int) -> int:
    """The receive buffer for a run whose state datagrams are ``size_B`` bytes: longer than any
    datagram it accepts, so a longer one arrives truncated to more than ``size_B`` and is refused as
    oversized, never cut down to the accepted length."""
    return max(MAX_DATAGRAM_B, size_B + 1)

def state_B(n_fields: int) -> int:
    """The smallest state datagram that carries ``n_fields`` payload fields."""
    return HEAD_B + 8 * n_fields


#: every reason a datagram is refused, for the statistics
ERROR_KINDS = ("short", "oversized", "magic", "version", "type", "time", "nonfinite", "range")
#: beyond these no real master or slave can be: a position past 100 m, a velocity past 1 km/s, a force
#: past 10 MN is corruption or an attack, and must not reach the plant or the device
#: (pf's fields; a table for another scheme says one limit per field: ``WireLimits.table``)
LIMITS: dict[int, tuple[float, ...]] = {MSG_MASTER_STATE: (100.0, 1e3), MSG_SLAVE_STATE: (100.0, 1e7),
                                        MSG_FATE_NOTICE: (1.0, 0.0)}
#: A run's limits are this many times what its plant and device can physically produce: a margin
#: for transients and model error, while a force of 1e6 N (~100x the plant's) is refused.
LIMIT_FACTOR = 3.0


#: The largest magnitude of a field of each kind (common/schemes/context.py KINDS), from a run's
#: maxima: a wave (sqrt(W)) is at most (b v + F) / sqrt(2 b); a cumulative energy at most F v times
#: the run's length.
Field = tuple[str, str]  # (name with unit, kind)


@dataclass(frozen=True)
class WireLimits:
    """The largest magnitudes a run's receivers (and its netem) accept: LIMIT_FACTOR times the
    physical maxima (``from_maxima``), per field of each direction (the scheme's fields, by kind).
    Positions are in the slave frame, so one limit covers x_m and x_s; the velocity limit is the
    larger of the master's and the slave's. ``report_m2s`` / ``report_s2m``: an outside sender's
    report fields after the scheme's (common/schemes/setup.py ``report``), which only the netem reads."""

    m2s: tuple[tuple[str, float], ...]
    s2m: tuple[tuple[str, float], ...]
    report_m2s: tuple[tuple[str, float], ...] = ()
    report_s2m: tuple[tuple[str, float], ...] = ()

    @classmethod
    def from_maxima(cls, stroke_m: float, speed_m_per_s: float, force_N: float,
                    m2s: tuple[Field, ...] = (("xm_m", "position"), ("vm_m_per_s", "velocity")),
                    s2m: tuple[Field, ...] = (("xs_m", "position"), ("fs_N", "force")),
                    wave_b_Ns_per_m: float = 1.0, duration_s: float = 0.0,
                    report_m2s: tuple[Field, ...] = (), report_s2m: tuple[Field, ...] = ()) -> WireLimits:
        k = LIMIT_FACTOR
        by_kind = {"position": stroke_m, "velocity": speed_m_per_s, "force": force_N,
                   "wave": (wave_b_Ns_per_m * speed_m_per_s + force_N) / math.sqrt(2.0 * wave_b_Ns_per_m),
                   "energy": force_N * speed_m_per_s * (duration_s + 1.0)}

        def lim(fields: tuple[Field, ...]) -> tuple[tuple[str, float], ...]:
            return tuple((n, k * by_kind[kind]) for n, kind in fields)

        return cls(lim(m2s), lim(s2m), lim(report_m2s), lim(report_s2m))

    def fields(self) -> dict[str, float]:
        """Per payload field, by its name (the scheme's: common/schemes/; pf's are the columns of
        netem_in_<dir>.csv), and per report field, the largest magnitude accepted: what an outside
        process is told in RUN (docs/wire.md). The one source of the limits: ``table`` is this, per
        message type."""
        return {**dict(self.m2s), **dict(self.s2m), **dict(self.report_m2s), **dict(self.report_s2m)}

    def table(self, report: bool = False) -> dict[int, tuple[float, ...]]:
        """In ``decode``'s form: per message type, the limit of each payload field, in order; with
        ``report``, the report fields' after them (the netem's reading of an outside sender)."""
        m2s, s2m = (self.m2s + self.report_m2s, self.s2m + self.report_s2m) if report else (self.m2s, self.s2m)
        return {MSG_MASTER_STATE: tuple(v for _n, v in m2s), MSG_SLAVE_STATE: tuple(v for _n, v in s2m),
                MSG_FATE_NOTICE: (1.0, 0.0)}


#: How far ahead of the newest sequence number a receiver accepts one: this many seconds of the
#: sender's ticks, plus the ticks the time since that newest packet allows (a sender cannot tick
#: faster than its period, so a long outage never locks a receiver out). A bogus seq beyond the
#: window is refused; one inside it can hold the real stream off for at most the window.
SEQ_WINDOW_S = 2.0
#: Re-synchronisation: this many consecutive refused packets, each at most a window after the one
#: before, are taken as the sender's new stream (a sender started long before its receiver); an
#: accepted packet in between starts the count again, so a stray packet never re-synchronises.
RESYNC_PACKETS = 4
SEQ_NEW, SEQ_STALE, SEQ_JUMP = 0, 1, 2


class SeqWindow:
    """One sender's sequence numbers as a receiver sees them: ``check`` says whether a packet is
    new (and takes it), stale (not newer than the newest: a duplicate or a replay) or a jump
    beyond the forward window (refused). Pure: the caller hands in its own time (seconds)."""

    __slots__ = ("period_s", "window", "newest", "t_newest", "resyncs", "new", "_cand", "_cand_n")

    def __init__(self, period_s: float, t0_s: float = 0.0) -> None:
        self.period_s = period_s
        self.window = max(1, math.ceil(SEQ_WINDOW_S / period_s))  # in ticks
        self.newest = -1  # senders count from 0
        self.t_newest = t0_s  # the start counts as the newest's arrival
        self.resyncs = 0
        self.new = 0  # packets taken since the receiver last reset it (common.peer.PeerState.at_tick)
        self._cand = -1
        self._cand_n = 0

    def allowance(self, now_s: float) -> int:
        """The largest forward step accepted at ``now_s``."""
        elapsed = now_s - self.t_newest
        return self.window + (int(elapsed / self.period_s) if elapsed > 0 else 0)

    def check(self, seq: int, now_s: float) -> int:
        d = seq - self.newest
        if d <= 0:
            return SEQ_STALE
        if d > self.window and d > self.allowance(now_s) and not self._resync(seq):
            return SEQ_JUMP
        self.newest = seq
        self.t_newest = now_s
        self._cand_n = 0
        self.new += 1
        return SEQ_NEW

    def _resync(self, seq: int) -> bool:
        c = self._cand
        self._cand_n = self._cand_n + 1 if self._cand_n and c < seq <= c + self.window else 1
        self._cand = seq
        if self._cand_n >= RESYNC_PACKETS:
            self.resyncs += 1
            return True
        return False


class WireError(RemoteProtocolError):
    def __init__(self, kind: str, detail: str) -> None:
        self.kind = kind
        super().__init__(f"bad datagram ({kind}): {detail}")


def _state(n_fields: int, size_B: int) -> struct.Struct:
    """The layout of a state datagram of ``n_fields`` fields and ``size_B`` bytes: the head, the
    fields, then pad bytes (``x``, packed as zeros and skipped on unpacking), so encoding stays one
    ``pack``."""
    if not state_B(n_fields) <= size_B <= MAX_UDP_PAYLOAD_B:  # a run refuses such sizes (testbed/nodes.py)
        raise ValueError(f"a state datagram of {n_fields} fields is {state_B(n_fields)} to {MAX_UDP_PAYLOAD_B} "
                         f"bytes, not {size_B}")
    st = _STATES[n_fields, size_B] = struct.Struct(f"{_HEADER.format}{n_fields}d{size_B - state_B(n_fields)}x")
    return st


_STATES: dict[tuple[int, int], struct.Struct] = {(2, MESSAGE_B): _STATE}


def _encode(mtype: int, msg: MasterState | SlaveState, t_send_ns: int, size_B: int) -> bytes:
    t, pay = msg.t_s, msg.pay
    st = _STATES.get((len(pay), size_B)) or _state(len(pay), size_B)
    return st.pack(MAGIC, WIRE_VERSION, mtype, msg.seq & 0xFFFFFFFF, t_send_ns, t, t, *pay)


def encode_master(msg: MasterState, t_send_ns: int, size_B: int = MESSAGE_B) -> bytes:
    """``msg.t_s`` is the master's intended tick instant; it goes out as both t_tick_s and t_due_s.
    ``size_B``: the run's ``traffic.payload_B``, the datagram's length (zero padding after the fields)."""
    return _encode(MSG_MASTER_STATE, msg, t_send_ns, size_B)


def encode_slave(msg: SlaveState, t_send_ns: int, size_B: int = MESSAGE_B) -> bytes:
    return _encode(MSG_SLAVE_STATE, msg, t_send_ns, size_B)


def encode_silent(seq: int, t_tick_s: float, t_send_ns: int) -> bytes:
    """48 bytes, as a notice: a silent tick is not on the emulated link."""
    return _STATE.pack(MAGIC, WIRE_VERSION, MSG_SILENT_TICK, seq & 0xFFFFFFFF, t_send_ns, t_tick_s, t_tick_s,
                       0.0, 0.0)


def encode_notice(seq: int, t_tick_s: float, t_due_s: float, dropped: bool, t_send_ns: int) -> bytes:
    """Always 48 bytes: a notice is not on the emulated link, whatever the run's payload_B."""
    return _STATE.pack(MAGIC, WIRE_VERSION, MSG_FATE_NOTICE, seq & 0xFFFFFFFF, t_send_ns, t_tick_s,
                       t_tick_s if dropped else t_due_s, 1.0 if dropped else 0.0, 0.0)


def with_due(data: bytes, t_due_s: float) -> bytes:
    """The datagram with its intended arrival replaced (the netem, at release); its padding, as
    every byte but those eight, goes out as it came."""
    return data[:DUE_OFFSET] + _DUE.pack(t_due_s) + data[DUE_OFFSET + 8:]


def _check_times(t_tick: float, t_due: float) -> None:
    if not (math.isfinite(t_tick) and math.isfinite(t_due)):
        raise WireError("time", f"times ({t_tick}, {t_due}) not finite")
    if t_due < t_tick:
        raise WireError("time", f"due {t_due:.9f} s before its tick {t_tick:.9f} s")


def peek_header(data: bytes, size_B: int = MESSAGE_B) -> tuple[int, int, int, float]:
    """(type, seq, t_send_ns, t_tick_s) after checking length, magic, version and times: what the
    netem needs (it relays the payload as bytes). ``size_B``: the run's state datagram length (a
    fate notice is 48 bytes whatever it is)."""
    n = len(data)
    # The length first, whatever the bytes hold (docs/wire.md section 8): a datagram that is neither
    # the run's state length nor a notice's 48 is short or oversized, never "magic" for being cut.
    if n != size_B and n != MESSAGE_B:
        raise WireError("short" if n < size_B else "oversized", f"{n} bytes, a state datagram of this run is {size_B}")
    magic, version, mtype, seq, t_ns, t_tick, t_due = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise WireError("magic", f"{magic!r} is not {MAGIC!r}")
    if version != WIRE_VERSION:
        raise WireError("version", f"version {version}, this build speaks {WIRE_VERSION}")
    if mtype not in LIMITS and mtype != MSG_SILENT_TICK:
        raise WireError("type", f"unknown message type {mtype}")
    # A notice longer than its 48 bytes passes here: the netem refuses any notice by its type, and
    # ``decode`` one of the state length (oversized) for the receivers. A silent tick is the
    # netem's to read (netem/node.py), 48 bytes as a notice.
    if mtype == MSG_SILENT_TICK and n != MESSAGE_B:
        raise WireError("oversized", f"{n} bytes, a silent tick is {MESSAGE_B}")
    if mtype not in (MSG_FATE_NOTICE, MSG_SILENT_TICK) and n != size_B:
        raise WireError("short" if n < size_B else "oversized", f"{n} bytes, a state datagram of this run is {size_B}")
    _check_times(t_tick, t_due)
    return mtype, seq, t_ns, t_tick


def decode(data: bytes, limits: Mapping[int, tuple[float, ...]] = LIMITS, size_B: int = MESSAGE_B,
           ) -> tuple[int, MasterState | SlaveState | FateNotice, int, float]:
    """(type, message, t_send_ns, t_due_s); the message's ``t_s`` is the sender's intended tick.
    ``limits``: per type, the largest magnitude of each payload field (``WireLimits.table``; its
    length is the number of fields). ``size_B``: the run's state datagram length
    (``traffic.payload_B``); the padding is not read."""
    peek_header(data, size_B)  # raises, unless the length, magic, version, type and times are right
    magic, version, mtype, seq, t_ns, t_tick, t_due = _HEADER.unpack_from(data)
    if mtype not in limits:  # a silent tick: the netem reads its head only (peek_header)
        raise WireError("type", f"message type {mtype} is the netem's alone")
    lims = limits[mtype]
    n = len(lims)
    if len(data) < HEAD_B + 8 * n:  # a run refuses a payload_B too small for its fields (testbed/nodes.py)
        raise WireError("short", f"{len(data)} bytes, {n} fields need {HEAD_B + 8 * n}")
    pay = struct.unpack_from(f"<{n}d", data, HEAD_B)
    if not all(math.isfinite(v) for v in pay):
        raise WireError("nonfinite", f"payload {pay}")
    if any(abs(v) > lim for v, lim in zip(pay, lims, strict=True)):
        raise WireError("range", f"payload {tuple(float(f'{v:g}') for v in pay)} beyond {lims}")
    msg: MasterState | SlaveState | FateNotice
    if mtype == MSG_MASTER_STATE:
        msg = MasterState(seq, t_tick, *pay)
    elif mtype == MSG_SLAVE_STATE:
        msg = SlaveState(seq, t_tick, *pay)
    else:
        if len(data) != MESSAGE_B:  # a notice of the run's state length (payload_B > 48)
            raise WireError("oversized", f"{len(data)} bytes, a fate notice is {MESSAGE_B}")
        if pay[0] not in (0.0, 1.0):
            raise WireError("range", f"fate notice outcome {pay[0]:g}, expected 0 or 1")
        msg = FateNotice(seq, t_tick, t_due, pay[0] == 1.0)
    return mtype, msg, t_ns, t_due
