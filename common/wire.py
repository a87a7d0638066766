"""The one wire protocol between master, netem and slave: fixed little-endian binary layout.

    offset size  field
    0      2     magic   b"TE"
    2      1     version (WIRE_VERSION)
    3      1     type    (MSG_MASTER_STATE | MSG_SLAVE_STATE)
    4      4     seq     uint32, per sender, +1 per message
    8      8     t_send_ns  int64, sender's CLOCK_MONOTONIC at send (ns); one clock on one host
    16     8     float64  MASTER_STATE: x_m (m, slave frame)   SLAVE_STATE: x_s (m)
    24     8     float64  MASTER_STATE: v_m (m/s)              SLAVE_STATE: F_s (N)
    total 32 bytes

``struct`` rather than msgpack: a fixed layout is what a C peer can write from this comment alone,
and it costs ~0.2 us per message instead of ~1 us. A datagram that does not decode raises
``WireError`` (a RemoteProtocolError) with a ``kind`` the shells count; it never reaches a core.
Non-finite and absurd numbers (``LIMITS``) are refused here, so they never reach the plant or the device.
"""

from __future__ import annotations

import math
import struct

from common.errors import RemoteProtocolError
from common.messages import MasterState, SlaveState

MAGIC = b"TE"
WIRE_VERSION = 1
MSG_MASTER_STATE = 1
MSG_SLAVE_STATE = 2

_HEADER = struct.Struct("<2sBBIq")
_STATE = struct.Struct("<2sBBIqdd")
DATAGRAM_B = _STATE.size  # 32
MAX_DATAGRAM_B = 2048  # receive buffer per datagram: anything longer is oversized by definition

#: every reason a datagram is refused, for the statistics
ERROR_KINDS = ("short", "oversized", "magic", "version", "type", "nonfinite", "range")
#: beyond these no real master or slave can be: a position past 100 m, a velocity past 1 km/s, a force
#: past 10 MN is corruption or an attack, and must not reach the plant or the device
LIMITS = {MSG_MASTER_STATE: (100.0, 1e3), MSG_SLAVE_STATE: (100.0, 1e7)}


class WireError(RemoteProtocolError):
    def __init__(self, kind: str, detail: str) -> None:
        self.kind = kind
        super().__init__(f"bad datagram ({kind}): {detail}")


def encode_master(msg: MasterState, t_send_ns: int) -> bytes:
    return _STATE.pack(MAGIC, WIRE_VERSION, MSG_MASTER_STATE, msg.seq & 0xFFFFFFFF, t_send_ns, msg.x_m, msg.v_m)


def encode_slave(msg: SlaveState, t_send_ns: int) -> bytes:
    return _STATE.pack(MAGIC, WIRE_VERSION, MSG_SLAVE_STATE, msg.seq & 0xFFFFFFFF, t_send_ns, msg.x_s, msg.f_s)


def peek_header(data: bytes) -> tuple[int, int, int]:
    """(type, seq, t_send_ns) after checking length, magic and version: what the netem needs."""
    n = len(data)
    if n < _HEADER.size:
        raise WireError("short", f"{n} bytes, header needs {_HEADER.size}")
    if n > DATAGRAM_B:
        raise WireError("oversized", f"{n} bytes, a message is {DATAGRAM_B}")
    magic, version, mtype, seq, t_ns = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise WireError("magic", f"{magic!r} is not {MAGIC!r}")
    if version != WIRE_VERSION:
        raise WireError("version", f"version {version}, this build speaks {WIRE_VERSION}")
    if mtype not in (MSG_MASTER_STATE, MSG_SLAVE_STATE):
        raise WireError("type", f"unknown message type {mtype}")
    if n != DATAGRAM_B:
        raise WireError("short", f"{n} bytes, a message is {DATAGRAM_B}")
    return mtype, seq, t_ns


def decode(data: bytes, t_s_of_ns=None) -> tuple[int, MasterState | SlaveState, int]:
    """(type, message, t_send_ns); ``t_s_of_ns`` maps the send stamp to the receiver's run time."""
    if len(data) == DATAGRAM_B:  # one unpack for the usual case; a bad header is classified below
        magic, version, mtype, seq, t_ns, a, b = _STATE.unpack(data)
        if magic != MAGIC or version != WIRE_VERSION or mtype not in LIMITS:
            peek_header(data)
    else:
        peek_header(data)  # raises: only a 32-byte datagram can be a message
    if not (math.isfinite(a) and math.isfinite(b)):
        raise WireError("nonfinite", f"payload ({a}, {b})")
    lim_a, lim_b = LIMITS[mtype]
    if abs(a) > lim_a or abs(b) > lim_b:
        raise WireError("range", f"payload ({a:g}, {b:g}) beyond ({lim_a:g}, {lim_b:g})")
    t_s = t_s_of_ns(t_ns) if t_s_of_ns is not None else t_ns * 1e-9
    msg: MasterState | SlaveState
    msg = MasterState(seq, t_s, a, b) if mtype == MSG_MASTER_STATE else SlaveState(seq, t_s, a, b)
    return mtype, msg, t_ns
