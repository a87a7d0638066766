"""The wire protocol: layout, round trip, and every way a datagram is refused."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.messages import MasterState, SlaveState
from common.wire import (
    ERROR_KINDS,
    MESSAGE_B,
    MSG_MASTER_STATE,
    MSG_SLAVE_STATE,
    WireError,
    decode,
    encode_master,
    encode_slave,
    peek_header,
    with_due,
)


def test_layout_is_the_documented_48_bytes():
    data = encode_master(MasterState(7, 1.25, 0.3125, -0.5), 123456789)
    assert MESSAGE_B == 48 and len(data) == 48
    assert data[:4] == b"TE\x04\x01"
    # the intended tick goes out twice: as t_tick_s, and as t_due_s for a zero-delay link
    assert struct.unpack("<Iqdddd", data[4:]) == (7, 123456789, 1.25, 1.25, 0.3125, -0.5)


def test_round_trip_both_types_keeps_the_intended_times_exactly():
    t = 12.5285 + 1e-13  # no rounding may separate the wall-clock run from the twin
    mtype, msg, t_ns, due = decode(encode_slave(SlaveState(2**32 - 1, t, 0.41, 2100.0), 5))
    assert (mtype, msg.seq, msg.xs_m, msg.fs_N, t_ns) == (MSG_SLAVE_STATE, 2**32 - 1, 0.41, 2100.0, 5)
    assert msg.t_s == t and due == t
    mtype, msg, _, _ = decode(encode_master(MasterState(3, 0.0, 0.3, 0.1), 0))
    assert mtype == MSG_MASTER_STATE and (msg.xm_m, msg.vm_m_per_s) == (0.3, 0.1)


def test_the_netem_rewrites_only_the_due_time():
    data = encode_master(MasterState(9, 2.0, 0.3, 0.1), 77)
    out = with_due(data, 2.0051)
    assert len(out) == MESSAGE_B and out[:24] == data[:24] and out[32:] == data[32:]
    _, msg, t_ns, due = decode(out)
    assert (msg.seq, msg.t_s, t_ns, due, msg.xm_m) == (9, 2.0, 77, 2.0051, 0.3)
    assert peek_header(out) == (MSG_MASTER_STATE, 9, 77, 2.0)


def _good() -> bytearray:
    return bytearray(encode_master(MasterState(1, 0.5, 0.3, 0.0), 1))


@pytest.mark.parametrize(
    ("mutate", "kind"),
    [
        (lambda b: b[:10], "short"),
        (lambda b: b[:31], "short"),
        (lambda b: b[:47], "short"),
        (lambda b: b + b"x", "oversized"),
        (lambda b: b"XX" + b[2:], "magic"),
        (lambda b: b[:2] + b"\x01" + b[3:], "version"),  # the 32-byte version 1 is refused, not misread
        (lambda b: b[:3] + b"\x09" + b[4:], "type"),
        (lambda b: b[:16] + struct.pack("<d", math.nan) + b[24:], "time"),
        (lambda b: b[:24] + struct.pack("<d", math.inf) + b[32:], "time"),
        (lambda b: b[:24] + struct.pack("<d", 0.4) + b[32:], "time"),  # due before its tick
        (lambda b: b[:32] + struct.pack("<d", math.nan) + b[40:], "nonfinite"),
        (lambda b: b[:40] + struct.pack("<d", math.inf) + b[48:], "nonfinite"),
        (lambda b: b[:32] + struct.pack("<d", 1e9) + b[40:], "range"),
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
        _, msg, _, _ = decode(data)
    except WireError as e:
        assert e.kind in ERROR_KINDS
    else:
        values = (msg.xm_m, msg.vm_m_per_s) if isinstance(msg, MasterState) else (msg.xs_m, msg.fs_N)
        assert all(math.isfinite(v) for v in values)


def test_a_fate_notice_round_trips_and_the_netem_refuses_one():
    from common.messages import FateNotice
    from common.wire import MSG_FATE_NOTICE, encode_notice

    _, n, _, due = decode(encode_notice(41, 3.5, 3.505, False, 9))
    assert isinstance(n, FateNotice) and (n.seq, n.t_s, n.t_due_s, n.dropped, due) == (41, 3.5, 3.505, False, 3.505)
    mtype, n, _, due = decode(encode_notice(42, 3.5, float("nan"), True, 9))
    assert mtype == MSG_FATE_NOTICE and n.dropped and due == 3.5  # a drop has no delivery: due = tick
    bad = bytearray(encode_notice(1, 0.0, 0.0, True, 0))
    bad[32:40] = struct.pack("<d", 0.5)
    with pytest.raises(WireError) as ei:
        decode(bytes(bad))
    assert ei.value.kind == "range"
    # only receivers take notices: peek_header passes the header, the netem refuses it by type
    assert peek_header(encode_notice(1, 0.0, 0.0, True, 0))[0] == MSG_FATE_NOTICE


# --- the datagram is the run's packet size (traffic.payload_B): the message, then zero padding ----

def test_a_state_datagram_is_payload_B_bytes_of_message_and_zeros():
    plain = encode_master(MasterState(7, 1.25, 0.3125, -0.5), 123456789)
    for size in (48, 49, 50, 120, 1500):
        m = encode_master(MasterState(7, 1.25, 0.3125, -0.5), 123456789, size)
        s = encode_slave(SlaveState(7, 1.25, 0.4, 2100.0), 5, size)
        assert len(m) == len(s) == size
        assert m[:48] == plain and m[48:] == bytes(size - 48)  # the 48 bytes unchanged, then zeros
        _, msg, t_ns, due = decode(m, size_B=size)
        assert (msg.seq, msg.t_s, msg.xm_m, msg.vm_m_per_s, t_ns, due) == (7, 1.25, 0.3125, -0.5, 123456789, 1.25)
        _, msg, _, _ = decode(s, size_B=size)
        assert (msg.xs_m, msg.fs_N) == (0.4, 2100.0)
    with pytest.raises(ValueError):
        encode_master(MasterState(0, 0.0, 0.0, 0.0), 0, 40)  # the state does not fit


@pytest.mark.parametrize(("length", "kind"), [(48, "short"), (119, "short"), (121, "oversized"), (2047, "oversized"),
                                              (50, "short"), (20, "short")])
def test_a_state_datagram_of_another_length_than_the_runs_is_refused(length, kind):
    good = encode_master(MasterState(1, 0.5, 0.3, 0.0), 1, 120)
    data = (good + bytes(length))[:length]  # a valid header and message, only the length is wrong
    for check in (lambda d: decode(d, size_B=120), lambda d: peek_header(d, 120)):
        with pytest.raises(WireError) as ei:
            check(data)
        assert ei.value.kind == kind
    assert decode(good, size_B=120)[1].seq == 1


def test_the_padding_is_not_read_and_the_netem_keeps_it():
    data = bytearray(encode_slave(SlaveState(9, 2.0, 0.3, 10.0), 77, 64))
    data[48:] = b"\xff" * 16  # not zero: still taken (receivers do not read the padding)
    _, msg, _, _ = decode(bytes(data), size_B=64)
    assert (msg.seq, msg.xs_m, msg.fs_N) == (9, 0.3, 10.0)
    out = with_due(bytes(data), 2.0051)
    assert len(out) == 64 and out[48:] == data[48:] and out[:24] == data[:24]
    assert decode(out, size_B=64)[3] == 2.0051


def test_fate_notices_stay_48_bytes_whatever_the_runs_size():
    from common.wire import MSG_FATE_NOTICE, encode_notice

    n = encode_notice(41, 3.5, 3.505, False, 9)
    assert len(n) == 48
    mtype, got, _, due = decode(n, size_B=120)  # a receiver of a 120-byte run takes the 48-byte notice
    assert mtype == MSG_FATE_NOTICE and (got.seq, due) == (41, 3.505)
    assert peek_header(n, 120)[0] == MSG_FATE_NOTICE  # the netem then refuses it by type
    # a notice of the state length, one between the two, one cut short: refused by length (one of a
    # length the run does not use at all, 49 bytes here, on its length alone: shorter than a state)
    for data, size, kind in ((n + bytes(72), 120, "oversized"), (n + bytes(1), 120, "short"),
                             (n[:47], 120, "short"), (n + bytes(2), 50, "oversized")):
        with pytest.raises(WireError) as ei:
            decode(data, size_B=size)
        assert ei.value.kind == kind
    assert peek_header(n + bytes(72), 120)[0] == MSG_FATE_NOTICE  # the netem: refused by type, as any notice


@pytest.mark.parametrize("size_B", [48, 50, 120])
def test_the_length_is_checked_before_the_magic_both_ways(size_B):
    """A datagram of a length the run does not use (neither payload_B nor a notice's 48) is refused
    on its length whatever its bytes: a too-short one with a wrong magic was ``magic`` and a
    too-long one ``oversized`` (issue 27). The compiled checks agree (tests/test_rt_kernels.py)."""
    good = encode_master(MasterState(1, 0.5, 0.3, 0.0), 1, size_B)
    for length, kind in ((40, "short"), (47, "short"), (size_B + 1, "oversized"), (size_B + 40, "oversized")):
        data = b"XX" + (good + bytes(length))[2:length]
        for check in (lambda d: decode(d, size_B=size_B), lambda d: peek_header(d, size_B)):
            with pytest.raises(WireError) as ei:
                check(data)
            assert ei.value.kind == kind, (length, kind)
    # the right length with a wrong magic is refused for its magic
    with pytest.raises(WireError) as ei:
        peek_header(b"XX" + good[2:], size_B)
    assert ei.value.kind == "magic"


def test_a_silent_tick_is_48_bytes_for_the_netem_alone():
    """A tick the deadband kept home (SILENT_TICK): its seq and tick in a 48-byte head, fields 0,
    whatever the run's size; the netem reads its head (peek_header), no receiver takes it, by
    decode as by the receivers' compiled check."""
    import numpy as np

    from common.rt import kernels as rk
    from common.rt.tick import payload_table, words8
    from common.wire import LIMITS, MSG_SILENT_TICK, encode_silent

    data = encode_silent(77, 1.25, 9)
    assert len(data) == MESSAGE_B and data[32:] == bytes(16)
    assert peek_header(data, 200) == (MSG_SILENT_TICK, 77, 9, 1.25)
    with pytest.raises(WireError) as ei:
        decode(data, size_B=200)
    assert ei.value.kind == "type"
    with pytest.raises(WireError) as ei:
        peek_header(data + bytes(8), 50)  # a silent tick of another length than 48
    assert ei.value.kind == "oversized"
    ft = np.zeros(rk.FT_LEN)
    payload_table(ft, LIMITS)
    buf = np.zeros(words8(2048), np.uint8)
    buf[:len(data)] = np.frombuffer(data, np.uint8)
    assert rk.COUNTER_NAMES[rk.check_received(buf, len(data), 200, MSG_SLAVE_STATE, ft)] == "bad_type"
