"""The real-time shells' hot paths, compiled: the netem's relay of planned fates and the master's
and the slave's receive and send.

In Python the netem's work per datagram took ~65 us of CPU at 5 kHz and a master's tick ~120 us,
against a 200 us period that must hold both ticks and both relays in lock step (docs/realtime.md,
"Timing targets"). Here each is a numba function that makes the syscalls itself -- ``recvmsg`` with
the kernel's arrival stamp (SO_TIMESTAMPNS), ``sendto``, ``ppoll`` with a nanosecond timeout,
``clock_gettime`` -- through numba's ExternalFunction, bound by name, so the ahead-of-time build
(common/aot.py) holds no address of the process that built it.

* ``relay`` (the netem, netem/relay.py): waits on both sockets and the hot loop's stop socket,
  spins the last ``spin_s`` before a held frame's delivery, checks each datagram, looks its fate up
  in the fate table (netem/fate_table.py), releases, holds or drops it and sends the fate notice.
  It returns to Python when the hot loop has housekeeping due (``until_s``), on a stop, or when it
  needs Python: a sender past the planned rows (``R_PLAN``), a full ring of held frames (``R_ROOM``)
  or a full release record (``R_ROWS``); the datagram that caused it waits in its buffer
  (``G_PENDING``) and is finished by the next call, so nothing is counted twice or lost.
* ``tick_rx`` / ``tick_tx`` (a master or a slave, common/rt/tick.py): a tick's drain, checks,
  sequence window, causal queue and wait for fates, then the packets it is due as rx rows for the
  core; and the send of the core's state.
* ``tick_begin`` / ``tick_end`` / ``refuse``: what a role's compiled ticks (slave/serve.py,
  master/serve.py) do around its core's ``take`` and ``step``: the sleep to the deadline
  (``clock_nanosleep``, absolute), the receive, the refusal of a packet the core found stale, the
  send and the late-tick count.
* ``core_state`` / ``peer_take`` / ``peer_at_tick``: common.peer.PeerState compiled, the part of
  a core's state (``ci``, ``cf``) every compiled core shares: the peer's window and watchdog.

What they do to a datagram is the Python code's, step for step and in the same order, so every
refusal is counted under the same name (docs/realtime.md, "What a receiver accepts"):
``check_datagram`` is netem/node.py's reader (``peek_header``, the type, ``decode``'s payload
checks), ``check_received`` common/rt/periodic.py's (``decode``, then the type), ``seq_check``
``SeqWindow.check``. tests/test_rt_kernels.py holds them against common/wire.py's on fuzzed
datagrams and sequences.

State lives in flat arrays the Python side owns and reads between calls (Drake's context): ``st``
the integer state (counters, windows, ring indices), ``ft`` the float state, and the buffers. Slot
names below; a netem direction's slots start at ``d * DIR_SLOTS``, a master or a slave uses
direction 0's, the globals and its own.
"""

from __future__ import annotations

import errno
import math
import select
import socket
import time
from typing import Any

import numpy as np

from common.aot import Kernels
from common.rt.loop import SO_TIMESTAMPNS
from common.traffic import SIMULTANEOUS_S
from common.wire import (
    DUE_OFFSET,
    MAGIC,
    MAX_FIELDS,
    MESSAGE_B,
    MSG_FATE_NOTICE,
    MSG_SILENT_TICK,
    RESYNC_PACKETS,
    SEQ_JUMP,
    SEQ_NEW,
    SEQ_STALE,
    WIRE_VERSION,
    SeqWindow,
)

# --- st: per direction (d * DIR_SLOTS + slot) ---
# counters, in the order of ``COUNTER_NAMES`` (netem/relay.py names them ``<name>_<direction>``)
C_RECEIVED, C_FOREIGN, C_TYPE, C_FUTURE, C_SEQ, C_REPLAY, C_NOTICES, C_SCHEDULE, C_OFF, C_SEND_ERR = range(10)
C_SHORT, C_OVERSIZED, C_MAGIC, C_VERSION, C_TIME, C_NONFINITE, C_RANGE = range(10, 17)
COUNTER_NAMES = ("received", "foreign", "bad_type", "bad_future", "bad_seq", "bad_replay", "notices",
                 "bad_schedule", "off_schedule", "send_errors", "bad_short", "bad_oversized", "bad_magic",
                 "bad_version", "bad_time", "bad_nonfinite", "bad_range")
S_OFFERED, S_DELIVERED = 17, 18
S_LOST = 19  # + outcome index (netem.fates.OUTCOMES; 0 is delivered and stays 0): 19..23
W_NEWEST, W_CAND, W_CAND_N, W_RESYNCS, W_WINDOW = 24, 25, 26, 27, 28  # common.wire.SeqWindow
T_BASE, T_N, T_PLANNED, T_DONE, T_LAST = 29, 30, 31, 32, 33  # its planned rows; its newest offered seq
H_HEAD, H_COUNT = 34, 35  # its ring of held frames
FD_IN, FD_OUT, EXPECT = 36, 37, 38  # the socket its frames arrive on, the one they leave by; msg type
DIR_SLOTS = 40
# --- st: global ---
G_ROWS = 80  # release records written (rows[:G_ROWS])
G_PENDING = 81  # 1 + the direction of a datagram waiting in its buffer for a plan or for room; 0 none
G_P_SEQ = 82
G_NOTIFY, G_SIZE, G_T0_NS, G_OFFSET_NS, G_SPIN_NS, G_WAKE_FD, G_FAMILY = 83, 84, 85, 86, 87, 88, 89
# --- st: the master's and the slave's (one peer: direction 0's block, the globals, then these) ---
P_EVIDENCE, P_SUSPENDED, P_SUSPENDED_AT, P_CAUSAL, P_PEER_FIRST, P_BUDGET_NS = 96, 97, 98, 99, 100, 101
Q_HEAD, Q_COUNT, HQ_HEAD, HQ_COUNT = 102, 103, 104, 105  # packets drained, not applied; notified held
P_RX_ROWS, P_RX_FIRST, P_TM_ROWS, P_W_ROWS = 106, 107, 108, 109  # rows written; this tick's first rx row
P_HOST_LATE, P_BAD_SEQ_NOTICE, P_WAITS, P_OVERRUNS, P_SENT, P_MSG_TYPE = 110, 111, 112, 113, 114, 115
P_REFUSED, P_LATE_TICKS, P_SENDS = 116, 117, 118  # refused by the core as stale; ticks a period late; sends
P_SILENT = 119  # ticks the send policy kept home (a SILENT_TICK to the netem instead of the state)
ST_LEN = 128
# --- ft: per direction (d * F_DIR + slot), then global ---
F_T_NEWEST = 0
F_DIR = 4
F_END, F_END_CAP, F_P_TICK, F_P_ARRIVED, F_P_READ, F_PERIOD, F_DRAIN, F_FUTURE = 8, 9, 10, 11, 12, 13, 14, 15
PF_PREV_TICK, PF_PEER_T0, PF_WAIT_TOTAL = 16, 17, 18  # the last tick applied at; the peer's first tick
# Every message type's payload: how many fields it carries (PF_NF + type - 1) and the largest
# magnitude of each (PF_LIM + MAX_FIELDS * (type - 1) + i): a master's, a slave's and the netem's
# receive check the same table (common.wire.WireLimits.table).
PF_LIM = 19
PF_NF = PF_LIM + 3 * MAX_FIELDS
FT_LEN = PF_NF + 3 + 2
# --- a core's state (common.peer.PeerState compiled, then the role's own): ``ci`` ints, ``cf``
# floats; the peer's sequence window in direction 0's slots, where ``seq_check`` keeps it
# (W_*, F_T_NEWEST: the newest packet's arrival; F_PERIOD), the core's slots after that block ---
CORE_I, CORE_F = DIR_SLOTS, F_PERIOD + 3
KI_NEW, KI_STARVED, KI_TRIPS = CORE_I, CORE_I + 1, CORE_I + 2  # common.peer.PeerState's new, starved, trips
KF_WATCHDOG = CORE_F
PEER_I, PEER_F = CORE_I + 3, CORE_F + 1  # a role's core slots start here
# What a core's context holds in all: the peer's slots, the role's own (master/core.py, slave/core.py)
# and the control scheme's (common/schemes/context.py), each a declared layout checked against these.
CI_LEN, CF_LEN = PEER_I + 48, PEER_F + 128
# --- io: the syscalls' structures (int64 words) ---
IO_MSG, IO_IOV, IO_TS, IO_TO, IO_POLL = 0, 8, 10, 12, 14  # msghdr (7), iovec (2), now, timeout, 3 pollfd
IO_LEN = 17
# --- addr[d, part]: 64-byte byte buffers per direction ---
A_NAME, A_SRC, A_DEST, A_CTRL = 0, 1, 2, 3  # received sender, expected sender, destination, cmsg
A_PARTS, A_B = 4, 64
ROW_COLS = 7  # direction, seq, offered (t_tick), emulated (t_due), read, actual, kernel arrival
# a drained packet: due, seq, tick, kernel arrival, sent (run s), then its payload fields
Q_ARRIVED, Q_SENT, Q_P = 3, 4, 5
Q_COLS = Q_P + MAX_FIELDS
HQ_COLS = 3  # a notified held frame: seq, due, tick
# an applied packet: seq, tick, sent, due, received, applied, host_late, kept, then its payload fields
RX_LATE, RX_KEPT, RX_P = 6, 7, 8
RX_COLS = RX_P + MAX_FIELDS
TM_COLS, W_COLS = 3, 6  # a send: seq, intended, actual; a wait: tick, started, waited, overrun, needed, evidence
NOTICE_OK = -1  # check_received: a fate notice, taken
# return codes
R_UNTIL, R_STOP, R_PLAN, R_ROOM, R_ROWS = 0, 1, 2, 3, 4
R_TICK = 5  # tick_begin: the tick is due now and its packets are in the rx rows
# common.wire's layout, and libc's constants, as the plain ints numba freezes into the code
HEADER_B = DUE_OFFSET + 8  # the header, through t_due_s
MAGIC_0, MAGIC_1, MSG_NOTICE, MSG_SILENT = MAGIC[0], MAGIC[1], MSG_FATE_NOTICE, MSG_SILENT_TICK
SOL_SOCKET, SCM_TIMESTAMPNS, MSG_DONTWAIT = socket.SOL_SOCKET, SO_TIMESTAMPNS, socket.MSG_DONTWAIT
CLOCK_MONOTONIC, POLLIN, TIMER_ABSTIME, EAGAIN = time.CLOCK_MONOTONIC, select.POLLIN, 1, errno.EAGAIN

_SIG = ("i8(i8[::1], f8[::1], i8[::1], u1[:, ::1], i8[:, ::1], f8[:, ::1], u1[:, :, ::1], i8[:, ::1], "
        "f8[:, ::1], f8[:, ::1], f8[:, ::1], u1[:, ::1], u1[:, ::1], f8[:, :, ::1], i8[:, ::1], u1[:, :, ::1], "
        "f8[:, :, ::1], f8[:, ::1], f8)")
# The receive's and the send's arrays, as a role's compiled serve takes them first
# (common.rt.tick.TickKernel.serve_args; slave/serve.py, master/serve.py).
SERVE_IO_SIG = ("i8[::1], f8[::1], i8[::1], u1[:, ::1], i8[:, ::1], f8[:, ::1], u1[:, :, ::1], f8[:, ::1], "
                "f8[:, ::1], f8[:, ::1], f8[:, ::1], u1[:, ::1], i8[:, ::1], f8[:, ::1], f8[:, ::1]")
_DRAIN = "i8(i8[::1], f8[::1], i8[::1], u1[:, ::1], i8[:, ::1], f8[:, ::1], u1[:, :, ::1], f8[:, ::1], f8[:, ::1])"
_TICK_RX = ("i8(i8[::1], f8[::1], i8[::1], u1[:, ::1], i8[:, ::1], f8[:, ::1], u1[:, :, ::1], f8[:, ::1], "
            "f8[:, ::1], f8[:, ::1], f8[:, ::1], f8)")
KERNELS = Kernels(__file__, "common.rt._kernels_aot", {
    "relay": _SIG,
    "check_datagram": "i8(u1[::1], i8, i8, i8, f8[::1])",
    "seq_check": "i8(i8[::1], f8[::1], i8, i8, f8)",
    "check_received": "i8(u1[::1], i8, i8, i8, f8[::1])",
    "on_datagram": "void(i8[::1], f8[::1], u1[:, ::1], i8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], i8, f8, f8, b1)",
    "needed_seq": "i8(i8[::1], f8[::1], f8)",
    "fates_known": "b1(i8[::1], f8[::1], f8[:, ::1], f8)",
    "apply_due": "i8(i8[::1], f8[::1], f8[:, ::1], f8[:, ::1], f8)",
    "tick_rx": _TICK_RX,
    "drain": _DRAIN,
    "tick_tx": ("f8(i8[::1], i8[::1], u1[:, ::1], i8[:, ::1], f8[:, ::1], u1[:, :, ::1], f8[:, ::1], i8, f8, "
                "f8[::1], b1)"),
    "refuse": "void(i8[::1], f8[::1])",
    "peer_take": "i8(i8[::1], f8[::1], i8, f8)",
    "peer_at_tick": "Tuple((b1, i8))(i8[::1], f8[::1], f8)",
})
njit = KERNELS.njit()

if KERNELS.module is None:  # the JIT runs, or the build: libc's calls, bound by name
    from numba import types

    _i32, _ip = types.int32, types.intp
    _recvmsg: Any = types.ExternalFunction("recvmsg", _ip(_i32, _ip, _i32))
    _sendto: Any = types.ExternalFunction("sendto", _ip(_i32, _ip, _ip, _i32, _ip, types.uint32))
    _clock_gettime: Any = types.ExternalFunction("clock_gettime", _i32(_i32, _ip))
    _ppoll: Any = types.ExternalFunction("ppoll", _i32(_ip, _ip, _ip, _ip))
    _clock_nanosleep: Any = types.ExternalFunction("clock_nanosleep", _i32(_i32, _i32, _ip, _ip))
    _errno_location: Any = types.ExternalFunction("__errno_location", types.CPointer(_i32)())


@njit(cache=True, inline="always")
def _now_ns(io):
    _clock_gettime(CLOCK_MONOTONIC, io.ctypes.data + IO_TS * 8)
    return io[IO_TS] * 1_000_000_000 + io[IO_TS + 1]


@njit(cache=True)
def sleep_until(st, io, target_ns):
    """Sleep until ``target_ns`` on CLOCK_MONOTONIC, absolute (no drift from a relative wait), the
    last ``st[G_SPIN_NS]`` spun. A master's or a slave's wait between ticks: it has no socket to
    wait on (the tick drains it), and clock_nanosleep is the cheapest wake-up (as time.sleep in
    common/rt/loop.py). A signal only cuts it short: it sleeps again."""
    wake = target_ns - st[G_SPIN_NS]
    io[IO_TO], io[IO_TO + 1] = wake // 1_000_000_000, wake % 1_000_000_000
    while _now_ns(io) < wake:
        _clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, io.ctypes.data + IO_TO * 8, 0)
    while _now_ns(io) < target_ns:
        pass


@njit(cache=True)
def wait_stop(st, io, until_s):
    """Wait on the hot loop's stop socket until run time ``until_s``: R_STOP if it was written."""
    p = IO_POLL
    while True:
        rem = st[G_T0_NS] + int(until_s * 1e9) - _now_ns(io)
        if rem <= 0:
            return R_UNTIL
        io[IO_TO], io[IO_TO + 1] = rem // 1_000_000_000, rem % 1_000_000_000
        io[p] = _pollfd(st[G_WAKE_FD])
        if _ppoll(io.ctypes.data + p * 8, 1, io.ctypes.data + IO_TO * 8, 0) > 0 and _revents(io[p]):
            return R_STOP


@njit(cache=True, inline="always")
def _run_s(st, t_ns):
    return (t_ns - st[G_T0_NS]) * 1e-9  # common.clock.RunClock, the same two operations


@njit(cache=True, inline="always")
def _header_kind(buf, n, size_B):
    """``common.wire.peek_header``: length, magic, version, type, a notice's length, a state's
    length, the two times; 0 if they pass, else the counter slot of the refusal."""
    if n != size_B and n != MESSAGE_B:  # the length first, whatever the bytes hold (peek_header)
        return C_SHORT if n < size_B else C_OVERSIZED
    if buf[0] != MAGIC_0 or buf[1] != MAGIC_1:
        return C_MAGIC
    if buf[2] != WIRE_VERSION:
        return C_VERSION
    mtype = buf[3]
    if mtype < 1 or mtype > 3:
        return C_TYPE
    if mtype != MSG_NOTICE and n != size_B:
        return C_SHORT if n < size_B else C_OVERSIZED
    w = buf[:HEADER_B].view(np.float64)
    t_tick, t_due = w[2], w[3]
    if not (math.isfinite(t_tick) and math.isfinite(t_due)) or t_due < t_tick:
        return C_TIME
    return 0


@njit(cache=True, inline="always")
def _payload_kind(buf, n, mtype, ft):
    """``common.wire.decode``'s payload checks on the type's fields (``ft``'s PF_NF, PF_LIM): room
    for them, every one finite, then every one within its limit; 0 if they pass."""
    nf = int(ft[PF_NF + mtype - 1])
    if n < HEADER_B + 8 * nf:
        return C_SHORT
    p = buf[HEADER_B:HEADER_B + 8 * nf].view(np.float64)
    for i in range(nf):
        if not math.isfinite(p[i]):
            return C_NONFINITE
    o = PF_LIM + MAX_FIELDS * (mtype - 1)
    for i in range(nf):
        if abs(p[i]) > ft[o + i]:
            return C_RANGE
    return 0


@njit(cache=True)
def check_datagram(buf, n, size_B, expect, ft):
    """0 for a datagram the netem relays, else the counter slot of its refusal, in common/wire.py's
    order: ``peek_header``, the type the netem expects, then ``decode``'s payload checks."""
    kind = _header_kind(buf, n, size_B)
    if kind:
        return kind
    if buf[3] != expect:
        return C_TYPE
    return _payload_kind(buf, n, expect, ft)


@njit(cache=True, inline="always")
def _allowance(st, ft, d, now_s):
    """common.wire.SeqWindow.allowance: the largest forward step direction ``d`` takes at ``now_s``."""
    elapsed = now_s - ft[d * F_DIR + F_T_NEWEST]
    return st[d * DIR_SLOTS + W_WINDOW] + (int(elapsed / ft[F_PERIOD]) if elapsed > 0 else 0)


@njit(cache=True)
def seq_check(st, ft, d, seq, now_s):
    """common.wire.SeqWindow.check for direction ``d``'s window, held in ``st``/``ft``."""
    o = d * DIR_SLOTS
    window = st[o + W_WINDOW]
    dd = seq - st[o + W_NEWEST]
    if dd <= 0:
        return SEQ_STALE
    if dd > window and dd > _allowance(st, ft, d, now_s):  # the allowance only past the window, as SeqWindow
        c, cn = st[o + W_CAND], st[o + W_CAND_N]
        cn = cn + 1 if cn and c < seq <= c + window else 1
        st[o + W_CAND], st[o + W_CAND_N] = seq, cn
        if cn < RESYNC_PACKETS:
            return SEQ_JUMP
        st[o + W_RESYNCS] += 1
    st[o + W_NEWEST] = seq
    ft[d * F_DIR + F_T_NEWEST] = now_s
    st[o + W_CAND_N] = 0
    return SEQ_NEW


def core_state(period_s: float, t0_s: float, watchdog_s: float) -> tuple[np.ndarray, np.ndarray]:
    """A core's ``ci``, ``cf`` with its peer set up: nothing received, the start counting as the
    newest arrival (common.peer.PeerState)."""
    ci, cf = np.zeros(CI_LEN, np.int64), np.zeros(CF_LEN)
    ci[W_NEWEST], ci[W_CAND], ci[W_WINDOW] = -1, -1, SeqWindow(period_s).window
    cf[F_T_NEWEST], cf[F_PERIOD], cf[KF_WATCHDOG] = t0_s, period_s, watchdog_s
    return ci, cf


@njit(cache=True, inline="always")
def peer_take(ci, cf, seq, now_s):
    """common.peer.PeerState's ``check``: the packet's verdict (SEQ_NEW: taken, counted as new)."""
    v = seq_check(ci, cf, 0, seq, now_s)
    if v == SEQ_NEW:
        ci[KI_NEW] += 1
    return v


@njit(cache=True, inline="always")
def peer_at_tick(ci, cf, now_s):
    """common.peer.PeerState.at_tick: whether the peer has been silent past the watchdog
    (counting the trips), and the packets taken since the last tick."""
    starved = now_s - cf[F_T_NEWEST] > cf[KF_WATCHDOG]
    if starved and not ci[KI_STARVED]:
        ci[KI_TRIPS] += 1
    ci[KI_STARVED] = 1 if starved else 0
    n = ci[KI_NEW]
    ci[KI_NEW] = 0
    return starved, n


@njit(cache=True, inline="always")
def _send(st, fd, ptr, n, addr, d):
    """``n`` bytes at ``ptr`` to direction ``d``'s destination; sendto's result."""
    return _sendto(fd, ptr, n, 0, addr[d, A_DEST].ctypes.data, 28 if st[G_FAMILY] == 6 else 16)


@njit(cache=True, inline="always")
def _head_word(mtype, seq):
    """A message's first 8 bytes as one little-endian word: magic, version, type, seq."""
    return MAGIC_0 | (MAGIC_1 << 8) | (WIRE_VERSION << 16) | (mtype << 24) | ((seq & 0xFFFFFFFF) << 32)


@njit(cache=True, inline="always")
def _pollfd(fd):
    """A ``struct pollfd`` asking for input on ``fd``, as one word (fd, events; revents 0)."""
    return fd | (POLLIN << 32)


@njit(cache=True, inline="always")
def _revents(word):
    return (word >> 48) & 0xFFFF


@njit(cache=True)
def _release(st, io, addr, rows, d, seq, t_tick, t_due, buf, words, arrived, read):
    """Send one delivered frame stamped with its emulated delivery, and record the release."""
    o = d * DIR_SLOTS
    words[3] = t_due  # t_due_s, bytes 24-31 (common.wire.with_due)
    if _send(st, st[o + FD_OUT], buf.ctypes.data, st[G_SIZE], addr, d) < 0:
        st[o + C_SEND_ERR] += 1  # the far side not up (ICMP) or a full buffer: the run goes on
    actual = _run_s(st, _now_ns(io))
    k = st[G_ROWS]
    r = rows[k]
    r[0], r[1], r[2], r[3], r[4], r[5], r[6] = d, seq, t_tick, t_due, read, actual, arrived
    st[G_ROWS] = k + 1
    st[o + S_DELIVERED] += 1


@njit(cache=True)
def _notice(st, io, addr, ni, nf, d, seq, t_tick, t_del, dropped):
    """A fate notice to direction ``d``'s receiver (common.wire.encode_notice): 48 bytes."""
    o = d * DIR_SLOTS
    w, x = ni[d], nf[d]
    w[0] = _head_word(MSG_NOTICE, seq)
    w[1] = _now_ns(io)
    x[2] = t_tick
    x[3] = t_tick if dropped else t_del
    x[4] = 1.0 if dropped else 0.0
    x[5] = 0.0
    if _send(st, st[o + FD_OUT], w.ctypes.data, MESSAGE_B, addr, d) < 0:
        st[o + C_SEND_ERR] += 1
    st[o + C_NOTICES] += 1


@njit(cache=True)
def _pump(st, io, addr, rows, hf, hs, hd, hdf, now):
    """Release every held frame due by ``now``, in delivery order (master->slave first at ties, as
    the models' queues hand them out). R_ROWS when the release record is full."""
    cap = hs.shape[1]
    while True:
        ta = hf[0, st[H_HEAD], 0] if st[H_COUNT] else np.inf
        tb = hf[1, st[DIR_SLOTS + H_HEAD], 0] if st[DIR_SLOTS + H_COUNT] else np.inf
        if ta <= tb and ta <= now:
            d = 0
        elif tb <= now:
            d = 1
        else:
            return R_UNTIL
        if st[G_ROWS] >= rows.shape[0]:
            return R_ROWS
        o = d * DIR_SLOTS
        h = st[o + H_HEAD]
        st[o + H_HEAD] = (h + 1) % cap
        st[o + H_COUNT] -= 1
        f = hf[d, h]
        _release(st, io, addr, rows, d, hs[d, h], f[1], f[0], hd[d, h], hdf[d, h], f[2], f[3])


@njit(cache=True)
def _place(st, ft, io, rx, rxf, addr, ni, nf, to, td, oc, of, hf, hs, hd, hdf, rows, d, seq):
    """A checked datagram of direction ``d`` in its buffer: its planned fate, then release, hold
    or drop (netem/node.py's reader, the table's branch). R_PLAN / R_ROOM leave it pending."""
    o, g = d * DIR_SLOTS, G_PENDING
    i = seq - st[o + T_BASE]  # >= 0: everything below base is older than the window's newest
    if i >= st[o + T_N]:
        if not st[o + T_DONE]:
            st[g], st[G_P_SEQ] = d + 1, seq  # ahead of the plan (a burst after a stall): plan it now
            return R_PLAN
        st[o + C_SCHEDULE] += 1  # past the run's last tick
        return R_UNTIL
    t_tick, arrived, read = ft[F_P_TICK], ft[F_P_ARRIVED], ft[F_P_READ]
    outcome = oc[d, i]
    cap = hs.shape[1]
    if outcome == 0 and st[o + H_COUNT] >= cap:
        st[g], st[G_P_SEQ] = d + 1, seq
        return R_ROOM
    if st[G_ROWS] >= rows.shape[0]:
        st[g], st[G_P_SEQ] = d + 1, seq
        return R_ROWS
    st[o + C_RECEIVED] += 1
    if ft[F_END] - read < ft[F_DRAIN]:  # senders behind the clock: keep relaying
        ft[F_END] = min(read + ft[F_DRAIN], ft[F_END_CAP])
    of[d, i] = 1
    st[o + S_OFFERED] += 1
    st[o + T_LAST] = seq
    arrives = outcome == 0
    if not arrives:
        st[o + S_LOST + outcome] += 1
    t_del, t_plan = td[d, i], to[d, i]
    if t_tick != t_plan:  # not its seq's tick (no sender of ours): the seq's fate, from its own instant
        st[o + C_OFF] += 1
        t_del = t_tick + (t_del - t_plan)  # its planned delay; exactly t_tick for none
    t_pump = _run_s(st, _now_ns(io))
    r = R_UNTIL
    if arrives:
        if st[o + H_COUNT] == 0 and t_del <= t_pump:
            _release(st, io, addr, rows, d, seq, t_tick, t_del, rx[d], rxf[d], arrived, read)
        else:
            h = (st[o + H_HEAD] + st[o + H_COUNT]) % cap
            st[o + H_COUNT] += 1
            f = hf[d, h]
            f[0], f[1], f[2], f[3] = t_del, t_tick, arrived, read
            hs[d, h] = seq
            hd[d, h, :st[G_SIZE]] = rx[d, :st[G_SIZE]]
            r = _pump(st, io, addr, rows, hf, hs, hd, hdf, t_pump)
    if st[G_NOTIFY] and (not arrives or t_del > t_pump):
        _notice(st, io, addr, ni, nf, d, seq, t_tick, t_del, not arrives)
    return r


@njit(cache=True)
def _from_sender(st, addr, d):
    """The received sender's address is the one direction ``d`` takes frames from."""
    a, b = addr[d, A_NAME], addr[d, A_SRC]
    for j in range(4):  # family and port
        if a[j] != b[j]:
            return False
    lo, hi = (8, 24) if st[G_FAMILY] == 6 else (4, 8)
    for j in range(lo, hi):  # noqa: SIM110 -- numba compiles no generator inside all()
        if a[j] != b[j]:
            return False
    return True


@njit(cache=True)
def _receive(st, io, rx, addr, d):
    """One datagram from direction ``d``'s socket: (length, kernel arrival ns), length -1 if none.
    One retry: an ICMP error queued on the socket fails one call (the Python reader skips it too);
    an empty socket (EAGAIN) is not retried: each call is ~2 us of a tick's CPU on these VMs."""
    o = d * DIR_SLOTS
    m = IO_MSG
    for _ in range(2):
        io[m] = addr[d, A_NAME].ctypes.data
        io[m + 1] = A_B  # msg_namelen (the word's upper half is padding)
        io[m + 2] = io.ctypes.data + IO_IOV * 8
        io[m + 3] = 1
        io[m + 4] = addr[d, A_CTRL].ctypes.data
        io[m + 5] = A_B
        io[m + 6] = 0
        io[IO_IOV] = rx[d].ctypes.data
        io[IO_IOV + 1] = rx.shape[1]
        n = _recvmsg(st[o + FD_IN], io.ctypes.data + m * 8, MSG_DONTWAIT)
        if n >= 0:
            c = addr[d, A_CTRL].view(np.int64)  # cmsghdr: len, level | type << 32, then a timespec
            if io[m + 5] >= 32 and c[0] >= 32 and c[1] == SOL_SOCKET | (SCM_TIMESTAMPNS << 32):
                return n, c[2] * 1_000_000_000 + c[3] - st[G_OFFSET_NS]
            return n, _now_ns(io)
        if _errno_location()[0] == EAGAIN:
            break
    return -1, 0


@njit(cache=True)
def _read(st, ft, io, rx, rxi, rxf, addr, ni, nf, to, td, oc, of, hf, hs, hd, hdf, rows, d):
    """Read, check and place one datagram of direction ``d`` (one per readiness)."""
    o = d * DIR_SLOTS
    n, t_ns = _receive(st, io, rx, addr, d)
    if n < 0:
        return R_UNTIL
    now = _run_s(st, _now_ns(io))  # model time must not run backwards across the two sockets
    if not _from_sender(st, addr, d):
        st[o + C_FOREIGN] += 1
        return R_UNTIL
    kind = check_datagram(rx[d], n, st[G_SIZE], st[o + EXPECT], ft)
    if kind:
        st[o + kind] += 1
        return R_UNTIL
    seq = (rxi[d, 0] >> 32) & 0xFFFFFFFF
    t_tick = rxf[d, 2]
    if t_tick > now + ft[F_FUTURE]:  # would hold the direction's FIFO back for ever
        st[o + C_FUTURE] += 1
        return R_UNTIL
    v = seq_check(st, ft, d, seq, now)
    if v == SEQ_JUMP:
        st[o + C_SEQ] += 1
        return R_UNTIL
    if v == SEQ_STALE:  # a sender never repeats a seq: a replay or a duplicate
        st[o + C_REPLAY] += 1
        return R_UNTIL
    if not st[o + T_PLANNED]:  # a direction this run's traffic does not send in
        st[o + C_SCHEDULE] += 1
        return R_UNTIL
    ft[F_P_TICK], ft[F_P_ARRIVED], ft[F_P_READ] = t_tick, _run_s(st, t_ns), now
    return _place(st, ft, io, rx, rxf, addr, ni, nf, to, td, oc, of, hf, hs, hd, hdf, rows, d, seq)


@njit(cache=True)
def relay(st, ft, io, rx, rxi, rxf, addr, ni, nf, to, td, oc, of, hf, hs, hd, hdf, rows, until_s):
    """Serve both sockets and release held frames until run time ``until_s``; a return code."""
    if st[G_PENDING]:
        d = st[G_PENDING] - 1
        st[G_PENDING] = 0
        r = _place(st, ft, io, rx, rxf, addr, ni, nf, to, td, oc, of, hf, hs, hd, hdf, rows, d, st[G_P_SEQ])
        if r != R_UNTIL:
            return r
    p = IO_POLL
    spin = st[G_SPIN_NS] * 1e-9
    while True:
        now = _run_s(st, _now_ns(io))
        r = _pump(st, io, addr, rows, hf, hs, hd, hdf, now)
        if r != R_UNTIL:
            return r
        if now >= until_s:
            return R_UNTIL
        if st[G_ROWS] >= rows.shape[0]:
            return R_ROWS
        t_held = np.inf
        if st[H_COUNT]:
            t_held = hf[0, st[H_HEAD], 0]
        if st[DIR_SLOTS + H_COUNT]:
            t_held = min(t_held, hf[1, st[DIR_SLOTS + H_HEAD], 0])
        if t_held - spin <= now:  # the last stretch before a release is spun, sockets unread
            target = st[G_T0_NS] + int(t_held * 1e9)
            while _now_ns(io) < target:
                pass
            continue
        wait_ns = int((min(until_s, t_held - spin) - now) * 1e9)
        io[IO_TO], io[IO_TO + 1] = wait_ns // 1_000_000_000, wait_ns % 1_000_000_000
        io[p], io[p + 1], io[p + 2] = _pollfd(st[FD_IN]), _pollfd(st[DIR_SLOTS + FD_IN]), _pollfd(st[G_WAKE_FD])
        if _ppoll(io.ctypes.data + p * 8, 3, io.ctypes.data + IO_TO * 8, 0) <= 0:
            continue  # the timeout, or a signal
        if _revents(io[p + 2]):
            return R_STOP
        for d in range(2):
            if _revents(io[p + d]):
                r = _read(st, ft, io, rx, rxi, rxf, addr, ni, nf, to, td, oc, of, hf, hs, hd, hdf, rows, d)
                if r != R_UNTIL:
                    return r


# --- the master's and the slave's tick (common/rt/periodic.py): one peer, direction 0's slots ---


@njit(cache=True)
def check_received(buf, n, size_B, expect, ft):
    """What a master or a slave makes of a datagram (common.wire.decode, then the node's type
    check): 0 a state of the type it expects, NOTICE_OK a fate notice, else the counter slot of
    the refusal. ``ft``'s PF_NF, PF_LIM: each type's fields and their limits."""
    kind = _header_kind(buf, n, size_B)
    if kind:
        return kind
    mtype = buf[3]
    kind = _payload_kind(buf, n, mtype, ft)
    if kind:
        return kind
    if mtype == MSG_NOTICE:
        if n != MESSAGE_B:
            return C_OVERSIZED
        a = buf[:MESSAGE_B].view(np.float64)[4]
        if a != 0.0 and a != 1.0:
            return C_RANGE
        return NOTICE_OK
    return 0 if mtype == expect else C_TYPE


@njit(cache=True, inline="always")
def _new_evidence(st, seq):
    st[P_EVIDENCE] = seq
    if st[P_SUSPENDED] and seq > st[P_SUSPENDED_AT]:
        st[P_SUSPENDED] = 0  # the peer and the netem are back: wait again when needed


@njit(cache=True)
def _on_notice(st, ft, hq, seq, t_tick, t_due, dropped, now):
    newest = st[W_NEWEST]
    if seq - newest > _allowance(st, ft, 0, now):  # as far ahead as no packet may be: not the netem's
        st[P_BAD_SEQ_NOTICE] += 1
        return
    st[C_NOTICES] += 1
    if not dropped and seq > newest:
        cap = hq.shape[0]
        h = (st[HQ_HEAD] + st[HQ_COUNT]) % cap
        hq[h, 0], hq[h, 1], hq[h, 2] = seq, t_due, t_tick
        st[HQ_COUNT] += 1
    if seq > st[P_EVIDENCE]:
        _new_evidence(st, seq)


@njit(cache=True)
def on_datagram(st, ft, rx, rxi, rxf, q, hq, n, now, t_send_run_s, from_peer):
    """One datagram in ``rx[0]`` (``n`` bytes, arrived at run time ``now``), from the peer's
    address or not: common/rt/periodic.py's receive, counted under the node's names."""
    if not from_peer:
        st[C_FOREIGN] += 1
        return
    kind = check_received(rx[0], n, st[G_SIZE], st[EXPECT], ft)
    if kind > 0:
        st[kind] += 1
        return
    seq = (rxi[0, 0] >> 32) & 0xFFFFFFFF
    w = rxf[0]
    if kind == NOTICE_OK:
        _on_notice(st, ft, hq, seq, w[2], w[3], w[4] == 1.0, now)
        return
    # Before anything is taken from it: a bogus seq would otherwise lock out the real stream, or
    # pose as evidence of fates not yet known (docs/realtime.md, "What a receiver accepts").
    v = seq_check(st, ft, 0, seq, now)
    if v == SEQ_JUMP:
        st[C_SEQ] += 1
        return
    if v == SEQ_STALE:  # the channel never reorders nor duplicates: a replay
        st[C_REPLAY] += 1
        return
    st[C_RECEIVED] += 1
    cap = q.shape[0]
    r = q[(st[Q_HEAD] + st[Q_COUNT]) % cap]
    r[0], r[1], r[2], r[Q_ARRIVED], r[Q_SENT] = w[3], seq, w[2], now, t_send_run_s
    for i in range(int(ft[PF_NF + st[EXPECT] - 1])):
        r[Q_P + i] = w[4 + i]
    st[Q_COUNT] += 1
    hcap = hq.shape[0]
    while st[HQ_COUNT] and hq[st[HQ_HEAD], 0] <= seq:  # FIFO: the held ones before it have arrived too
        st[HQ_HEAD] = (st[HQ_HEAD] + 1) % hcap
        st[HQ_COUNT] -= 1
    if seq > st[P_EVIDENCE]:
        _new_evidence(st, seq)


@njit(cache=True, inline="always")
def _room(st, q, hq):
    return st[Q_COUNT] < q.shape[0] and st[HQ_COUNT] < hq.shape[0]


@njit(cache=True)
def drain(st, ft, io, rx, rxi, rxf, addr, q, hq):
    """Every datagram waiting in the socket, queued with its kernel arrival time; R_ROOM first
    when a ring could not take one more."""
    while True:
        if not _room(st, q, hq):
            return R_ROOM
        n, t_ns = _receive(st, io, rx, addr, 0)
        if n < 0:
            return R_UNTIL
        on_datagram(st, ft, rx, rxi, rxf, q, hq, n, _run_s(st, t_ns), _run_s(st, rxi[0, 1]),
                    _from_sender(st, addr, 0))


@njit(cache=True)
def needed_seq(st, ft, t):
    """The peer's newest tick whose packet the twin's tick at ``t`` could have (-1: none)."""
    eps, P, t0 = SIMULTANEOUS_S, ft[F_PERIOD], ft[PF_PEER_T0]
    k = int(math.floor((t - t0) / P + 1e-6))
    tk = t0 + k * P
    if tk > t + eps or (not st[P_PEER_FIRST] and tk >= t - eps):
        k -= 1
    return k


@njit(cache=True)
def fates_known(st, ft, hq, t):
    """Whether every packet the twin's tick at ``t`` would have applied is here or known lost."""
    if st[P_EVIDENCE] < needed_seq(st, ft, t):
        return False
    if st[HQ_COUNT]:
        h = hq[st[HQ_HEAD]]
        eps = SIMULTANEOUS_S
        if h[1] <= t + eps and (st[P_PEER_FIRST] or h[2] < t - eps):
            return False  # held by the channel, due by now: the netem is releasing it
    return True


@njit(cache=True)
def _wait_for_fates(st, ft, io, rx, rxi, rxf, addr, q, hq, rw, t):
    """Conservative sync: wait (at most the budget) until the tick at ``t`` knows its packets, on
    the socket and on the hot loop's stop socket (a stop ends the wait, not the tick)."""
    if st[P_BUDGET_NS] <= 0 or st[P_SUSPENDED] or fates_known(st, ft, hq, t):
        return R_UNTIL
    if st[P_W_ROWS] >= rw.shape[0]:
        return R_ROWS
    p = IO_POLL
    t0 = _now_ns(io)
    deadline = t0 + st[P_BUDGET_NS]
    overrun = True
    while True:
        rem = deadline - _now_ns(io)
        if rem <= 0:
            break
        io[IO_TO], io[IO_TO + 1] = rem // 1_000_000_000, rem % 1_000_000_000
        io[p], io[p + 1] = _pollfd(st[FD_IN]), _pollfd(st[G_WAKE_FD])
        _ppoll(io.ctypes.data + p * 8, 2, io.ctypes.data + IO_TO * 8, 0)
        stopping = _revents(io[p + 1]) != 0
        r = drain(st, ft, io, rx, rxi, rxf, addr, q, hq)
        if r != R_UNTIL:
            return r
        if fates_known(st, ft, hq, t):
            overrun = False
            break
        if stopping:
            break
    t1 = _now_ns(io)
    waited = (t1 - t0) * 1e-9
    ft[PF_WAIT_TOTAL] += waited
    st[P_WAITS] += 1
    if overrun:  # suspended until new evidence: a peer or a netem that stopped costs one budget
        st[P_OVERRUNS] += 1
        st[P_SUSPENDED], st[P_SUSPENDED_AT] = 1, st[P_EVIDENCE]
    w = rw[st[P_W_ROWS]]
    w[0], w[1], w[2], w[3], w[4], w[5] = (t, _run_s(st, t0), waited, 1.0 if overrun else 0.0,
                                          needed_seq(st, ft, t), st[P_EVIDENCE])
    st[P_W_ROWS] += 1
    return R_UNTIL


@njit(cache=True)
def apply_due(st, ft, q, rrx, t):
    """Move every queued packet the twin's tick at ``t`` would have had to the rx rows, in order,
    from ``st[P_RX_FIRST]`` on (the node hands them to its core); R_ROWS (nothing moved) when the
    rows could not take the whole queue. A direction is never reordered (the channel's FIFO), so
    due times and tick times grow along the queue and the first packet not yet due ends the scan."""
    if rrx.shape[0] - st[P_RX_ROWS] < st[Q_COUNT]:
        return R_ROWS
    eps = SIMULTANEOUS_S
    causal = st[P_CAUSAL] != 0
    lim = t + eps if causal else np.inf
    first = st[P_PEER_FIRST] != 0 or not causal
    prev = ft[PF_PREV_TICK]
    cap = q.shape[0]
    st[P_RX_FIRST] = st[P_RX_ROWS]
    while st[Q_COUNT]:
        e = q[st[Q_HEAD]]
        t_due, tick = e[0], e[2]
        if t_due > lim or (not first and tick >= t - eps):
            break
        st[Q_HEAD] = (st[Q_HEAD] + 1) % cap
        st[Q_COUNT] -= 1
        # Due by the previous tick already: it was not in the socket when that tick drained it.
        late = causal and t_due <= prev + eps and (first or tick < prev - eps)
        r = rrx[st[P_RX_ROWS]]
        r[0], r[1], r[2], r[3], r[4], r[5] = e[1], tick, e[Q_SENT], t_due, e[Q_ARRIVED], t
        r[RX_LATE], r[RX_KEPT] = 1.0 if late else 0.0, 1.0
        for i in range(MAX_FIELDS):
            r[RX_P + i] = e[Q_P + i]
        st[P_RX_ROWS] += 1
        if late:
            st[P_HOST_LATE] += 1
    ft[PF_PREV_TICK] = t
    return R_UNTIL


@njit(cache=True)
def tick_rx(st, ft, io, rx, rxi, rxf, addr, q, hq, rrx, rw, t):
    """A tick's receive at intended instant ``t``: drain, wait for the fates it needs, and move
    what is due to the rx rows; R_ROOM / R_ROWS when Python must make room (then call again)."""
    r = drain(st, ft, io, rx, rxi, rxf, addr, q, hq)
    if r != R_UNTIL:
        return r
    r = _wait_for_fates(st, ft, io, rx, rxi, rxf, addr, q, hq, rw, t)
    if r != R_UNTIL:
        return r
    return apply_due(st, ft, q, rrx, t)


@njit(cache=True)
def tick_tx(st, io, tx, txi, txf, addr, rtm, seq, t, pay, silent):
    """Send the tick's state (common.wire.encode_master / encode_slave: ``st[P_MSG_TYPE]``; its
    payload fields ``pay``), or with ``silent`` the tick's SILENT_TICK (common.wire.encode_silent:
    the send policy kept the state home), and record it; the send's run time (its t_send_ns), NaN
    (nothing sent) when the record is full."""
    k = st[P_TM_ROWS]
    if k >= rtm.shape[0]:
        return np.nan
    t_ns = _now_ns(io)
    w, x = txi[0], txf[0]
    w[0] = _head_word(MSG_SILENT if silent else st[P_MSG_TYPE], seq)
    w[1] = t_ns
    x[2], x[3] = t, t
    for i in range(pay.shape[0]):
        x[4 + i] = 0.0 if silent else pay[i]
    if _send(st, st[FD_OUT], tx.ctypes.data, MESSAGE_B if silent else st[G_SIZE], addr, 0) < 0:
        st[C_SEND_ERR] += 1  # the peer's port unreachable (ICMP) or a full buffer: counted, not fatal
    actual = _run_s(st, t_ns)
    if silent:
        st[P_SILENT] += 1
    else:
        st[P_SENT] += 1
    r = rtm[k]
    r[0], r[1], r[2] = seq, t, actual
    st[P_TM_ROWS] = k + 1
    return actual


# --- a role's compiled ticks (slave/serve.py, master/serve.py): what comes before and after its core ---


@njit(cache=True)
def tick_begin(st, ft, io, rx, rxi, rxf, addr, q, hq, rrx, rw, rtm, t, last_s, until_s, full):
    """Before the core's tick at intended instant ``t``: R_TICK once the tick is due and its
    packets are in the rx rows (``tick_rx``: drained, checked, waited for); else what the serve
    returns: R_UNTIL at run time ``until_s`` (housekeeping, which comes before a later tick), R_STOP
    (every tick before ``last_s`` ran and the stop socket was written), R_ROWS when a record is
    ``full`` or the send record is, R_ROOM from the receive."""
    if t >= last_s:  # every tick ran: only a stop is waited for
        return wait_stop(st, io, until_s)
    now_ns = _now_ns(io)
    if _run_s(st, now_ns) >= until_s:
        return R_UNTIL
    if full or st[P_TM_ROWS] >= rtm.shape[0]:
        return R_ROWS
    if t > until_s:
        sleep_until(st, io, st[G_T0_NS] + int(until_s * 1e9))
        return R_UNTIL
    target = st[G_T0_NS] + int(t * 1e9)  # common/rt/loop.py's deadline, the same operations
    if target > now_ns:
        sleep_until(st, io, target)
    r = tick_rx(st, ft, io, rx, rxi, rxf, addr, q, hq, rrx, rw, t)
    return R_TICK if r == R_UNTIL else r


@njit(cache=True)
def refuse(st, row):
    """The core refused this rx row as stale (replayed, duplicated or overtaken): counted, and not
    applied after all, nor host-late."""
    row[RX_KEPT] = 0.0
    st[P_REFUSED] += 1
    if row[RX_LATE] != 0.0:
        st[P_HOST_LATE] -= 1


@njit(cache=True)
def tick_end(st, io, tx, txi, txf, addr, rtm, seq, t, pay, next_s, silent):
    """After the core's tick at ``t``: its state (seq, payload fields ``pay``) sent, or its silent
    tick, and the tick counted late when the clock already passed the next one's instant ``next_s``
    (which then runs at once)."""
    if st[P_SENDS]:
        tick_tx(st, io, tx, txi, txf, addr, rtm, seq, t, pay, silent)
    if _run_s(st, _now_ns(io)) >= next_s:
        st[P_LATE_TICKS] += 1


KERNELS.rebind(globals())  # the exported kernels are the built ones, when there is a current build
