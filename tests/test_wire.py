"""The wire protocol: layout, round trip, and every way a datagram is refused."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.messages import MasterState, SlaveState
from common.wire import (
    DATAGRAM_B,
    ERROR_KINDS,
    MSG_MASTER_STATE,
    MSG_SLAVE_STATE,
    WireError,
    decode,
    encode_master,
    encode_slave,
)


def test_layout_is_the_documented_32_bytes():
    data = encode_master(MasterState(7, 0.0, 0.3125, -0.5), 123456789)
    assert DATAGRAM_B == 32 and len(data) == 32
    assert data[:4] == b"TE\x01\x01"
    assert struct.unpack("<Iqdd", data[4:]) == (7, 123456789, 0.3125, -0.5)


def test_round_trip_both_types():
    mtype, msg, t_ns = decode(encode_slave(SlaveState(2**32 - 1, 0.0, 0.41, 2100.0), 5))
    assert (mtype, msg.seq, msg.x_s, msg.f_s, t_ns) == (MSG_SLAVE_STATE, 2**32 - 1, 0.41, 2100.0, 5)
    mtype, msg, _ = decode(encode_master(MasterState(3, 0.0, 0.3, 0.1), 0))
    assert mtype == MSG_MASTER_STATE and (msg.x_m, msg.v_m) == (0.3, 0.1)


def _good() -> bytearray:
    return bytearray(encode_master(MasterState(1, 0.0, 0.3, 0.0), 1))


@pytest.mark.parametrize(
    ("mutate", "kind"),
    [
        (lambda b: b[:10], "short"),
        (lambda b: b[:31], "short"),
        (lambda b: b + b"x", "oversized"),
        (lambda b: b"XX" + b[2:], "magic"),
        (lambda b: b[:2] + b"\x02" + b[3:], "version"),
        (lambda b: b[:3] + b"\x09" + b[4:], "type"),
        (lambda b: b[:16] + struct.pack("<d", math.nan) + b[24:], "nonfinite"),
        (lambda b: b[:24] + struct.pack("<d", math.inf) + b[32:], "nonfinite"),
        (lambda b: b[:16] + struct.pack("<d", 1e9) + b[24:], "range"),
    ],
)
def test_each_refusal_has_its_kind(mutate, kind):
    with pytest.raises(WireError) as ei:
        decode(bytes(mutate(_good())))
    assert ei.value.kind == kind
    assert kind in ERROR_KINDS


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=64))
def test_random_bytes_decode_or_raise_wire_error_only(data):
    try:
        _, msg, _ = decode(data)
    except WireError as e:
        assert e.kind in ERROR_KINDS
    else:
        values = (msg.x_m, msg.v_m) if isinstance(msg, MasterState) else (msg.x_s, msg.f_s)
        assert all(math.isfinite(v) for v in values)
