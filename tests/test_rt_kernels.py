"""The netem's compiled relay (common/rt/kernels.py) against what it replaces.

Its checks are common/wire.py's, taken one datagram and one sequence number at a time on fuzzed
input; end to end on loopback it releases each frame at its planned delivery (the fate table's,
the twin's) with the right stamp, tells the receiver the fate of the others, and survives every
reason it has to hand back to Python (a plan to extend, a ring of held frames or a record full).
"""

from __future__ import annotations

import math
import random
import socket
import struct
import time
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import free_udp_ports

from common.messages import MasterState, SlaveState
from common.records import read_blocks
from common.rt import kernels as rk
from common.rt.loop import open_udp
from common.rt.tick import payload_table, words8
from common.wire import (
    LIMITS,
    MSG_FATE_NOTICE,
    MSG_MASTER_STATE,
    MSG_SLAVE_STATE,
    SeqWindow,
    WireError,
    decode,
    encode_master,
    encode_notice,
    encode_slave,
    peek_header,
    rx_buffer_B,
)
from netem import fate_table, relay
from testbed.nodes import build_node
from testbed.scenario import load_scenario


def _wire_kind(data: bytes, size_B: int, expect: int, limits) -> str | None:
    """What the Python reader (netem/node.py) counts for a datagram; None: taken."""
    try:
        if peek_header(data, size_B)[0] != expect:
            return "bad_type"
        decode(data, limits, size_B)
    except WireError as e:
        return f"bad_{e.kind}"
    return None


def _fuzzed(rng: random.Random, size_B: int) -> bytes:
    t = rng.choice([0.0, 1e-3 * rng.randrange(10**6)])
    x = rng.choice([0.3, -1.5, 99.0, 101.0, 1e300])
    seq = rng.randrange(2**32)
    good = rng.choice([encode_master(MasterState(seq, t, x, rng.choice([0.0, 999.0, 1e4])), 7, size_B),
                       encode_slave(SlaveState(seq, t, x, rng.choice([0.0, 9e6, 2e7])), 7, size_B),
                       encode_notice(seq, t, t + rng.choice([0.0, 0.002, -1.0]), rng.random() < 0.5, 7)])
    b = bytearray(good)
    for _ in range(rng.choice([0, 0, 1, 2, 4])):
        kind = rng.randrange(5)
        if kind == 0 and len(b):
            b[rng.randrange(min(len(b), 48))] = rng.randrange(256)
        elif kind == 1:
            off = rng.choice([16, 24, 32, 40])
            if len(b) >= off + 8:
                b[off:off + 8] = struct.pack("<d", rng.choice([math.nan, math.inf, -math.inf, -5.0, 1e-9]))
        elif kind == 2:
            del b[rng.randrange(len(b) + 1):]
        elif kind == 3:
            b += bytes(rng.randrange(1, 80))
        else:
            b[2:4] = bytes([rng.choice([3, 2, 4]), rng.choice([0, 1, 2, 3, 9])])
    return bytes(b)


@pytest.mark.parametrize("size_B", [48, 50, 200])
def test_the_kernels_datagram_checks_are_the_wires(size_B):
    rng = random.Random(size_B)
    limits = {MSG_MASTER_STATE: (1.83, 30.0), MSG_SLAVE_STATE: (1.83, 3.5e4), MSG_FATE_NOTICE: (1.0, 0.0)}
    buf = np.zeros(words8(rx_buffer_B(size_B)), np.uint8)
    seen: set = set()
    tables = []
    for lim in (limits, LIMITS):
        ft = np.zeros(rk.FT_LEN)
        payload_table(ft, lim)
        tables.append(ft)
    for _ in range(6000):
        data = _fuzzed(rng, size_B)[:len(buf)]  # the socket's buffer truncates, as for the reader
        for expect, lim, ft in ((MSG_MASTER_STATE, limits, tables[0]), (MSG_SLAVE_STATE, LIMITS, tables[1])):
            buf[:len(data)] = np.frombuffer(data, np.uint8)
            k = rk.check_datagram(buf, len(data), size_B, expect, ft)
            got = rk.COUNTER_NAMES[k] if k else None
            assert got == _wire_kind(data, size_B, expect, lim), data
            seen.add(got)
    assert seen >= {None, "bad_short", "bad_oversized", "bad_magic", "bad_version", "bad_type", "bad_time",
                    "bad_nonfinite", "bad_range"}


@pytest.mark.parametrize("size_B", [48, 50, 200])
def test_the_length_is_checked_before_the_magic_compiled_as_in_python(size_B):
    """The order the fuzz rarely hits: a wrong magic on a datagram of a length the run does not use
    is refused for its length, by the netem's and the receivers' compiled checks as by peek_header."""
    limits = {MSG_MASTER_STATE: (1.83, 30.0), MSG_SLAVE_STATE: (1.83, 3.5e4), MSG_FATE_NOTICE: (1.0, 0.0)}
    ft = np.zeros(rk.FT_LEN)
    payload_table(ft, limits)
    buf = np.zeros(words8(rx_buffer_B(size_B)), np.uint8)
    good = encode_master(MasterState(1, 0.5, 0.3, 0.0), 1, size_B)
    for length, kind in ((40, "bad_short"), (47, "bad_short"), (size_B, "bad_magic"), (size_B + 1, "bad_oversized")):
        data = b"XX" + (good + bytes(length))[2:length]
        buf[:] = 0
        buf[:len(data)] = np.frombuffer(data, np.uint8)
        assert _wire_kind(data, size_B, MSG_MASTER_STATE, limits) == kind
        assert rk.COUNTER_NAMES[rk.check_datagram(buf, len(data), size_B, MSG_MASTER_STATE, ft)] == kind
        assert rk.COUNTER_NAMES[rk.check_received(buf, len(data), size_B, MSG_MASTER_STATE, ft)] == kind


def test_the_kernels_sequence_window_is_the_wires():
    rng = random.Random(1)
    period = 1e-3
    for trial in range(40):
        w = SeqWindow(period)
        st, ft = np.zeros(rk.ST_LEN, np.int64), np.zeros(rk.FT_LEN)
        d = trial % 2
        o = d * rk.DIR_SLOTS
        st[o + rk.W_NEWEST], st[o + rk.W_CAND], st[o + rk.W_WINDOW] = -1, -1, w.window
        ft[rk.F_PERIOD] = period
        seq, now = 0, 0.0
        for _ in range(400):
            now += rng.choice([0.0, period, 0.5, 3.0]) * rng.random()
            step = rng.choice([1, 1, 1, 0, -3, 2500, 10**6, 2**32 - 1 - seq, 1500])
            seq = max(0, seq + step) if rng.random() < 0.9 else rng.randrange(2**32)
            assert rk.seq_check(st, ft, d, seq, now) == w.check(seq, now)
            assert (st[o + rk.W_NEWEST], ft[d * rk.F_DIR + rk.F_T_NEWEST], st[o + rk.W_RESYNCS]) == (
                w.newest, w.t_newest, w.resyncs)


def _planned_netem(tmp_path, over: list[str], duration_s: float):
    ports = free_udp_ports(4)
    scn = load_scenario("S3", [f"realtime.master_port={ports[0]}", f"realtime.netem_master_port={ports[1]}",
                               f"realtime.netem_slave_port={ports[2]}", f"realtime.slave_port={ports[3]}",
                               f"duration_s={duration_s}", *over], seed=4)
    node = build_node("netem", scn, tmp_path, True)
    node.loop.run_until_complete(node.setup())
    assert node.relay is not None and not node.readers
    master = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    master.bind(("127.0.0.1", ports[0]))
    slave = open_udp("127.0.0.1", ports[3], 4 << 20)  # a frame and a notice for each of hundreds at once
    return scn, node, master, slave


def _serve_until(node, wake: socket.socket, done, limit_s: float = 20.0) -> None:
    """Serve the netem's relay a few ms at a time until ``done()`` (or ``limit_s`` of wall time): a
    loaded host may take its time, the test does not depend on how long."""
    end = time.monotonic() + limit_s
    while not done() and time.monotonic() < end:
        node.relay.serve(node.clock.now_s() + 0.005, wake.fileno(), node.clock.t0_ns, 1e9)


def _received(sock: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(sock.recv(4096))
        except BlockingIOError:
            return out


@pytest.mark.parametrize("small", [False, True], ids=["as-built", "tiny-buffers"])
def test_the_compiled_relay_releases_the_planned_fates_on_time(tmp_path, monkeypatch, small):
    """A lossy channel with a delay and jitter, 1 kHz for 0.3 s, every datagram sent at once: each
    delivered frame leaves at its planned delivery stamped with it, in order, and every other frame's
    fate reaches the receiver as a notice. With a held ring of 1 and a record of 4 rows the relay
    hands back to Python hundreds of times and nothing changes."""
    if small:
        monkeypatch.setattr(relay, "HELD", 1)
        monkeypatch.setattr(relay, "ROWS", 4)
    scn, node, master, slave = _planned_netem(
        tmp_path, ["channel.model=bernoulli", "channel.loss=0.3", "channel.delay_s=0.004", "channel.jitter_s=0.002",
                   "realtime.wait_budget_ms=5"], 0.3)
    wake, other = socket.socketpair()
    try:
        node.clock.set_epoch(time.monotonic_ns())
        n = 300
        for k in range(n):
            master.sendto(encode_master(MasterState(k, k * 1e-3, 0.3, 0.0), 0, scn.traffic.payload_B),
                          ("127.0.0.1", scn.realtime.netem_master_port))
        r = node.relay
        _serve_until(node, wake, lambda: r.counters().get("received_m2s", 0) == n and node.clock.now_s() > 0.33
                     and not r.st[rk.H_COUNT])  # every frame read, and every held one released
        node.flush()
        got = _received(slave)
        rows = read_blocks(node.releases.blocks)[2]  # the release records as written (CSV once a run ends)
    finally:
        for s in (wake, other, master, slave):
            s.close()
        _close(node)
    states = [decode(g, LIMITS, scn.traffic.payload_B) for g in got]
    released = [(m.seq, due) for t, m, _, due in states if t == MSG_MASTER_STATE]
    notices = [m for t, m, _, _ in states if t == MSG_FATE_NOTICE]
    cols = node.table.take_all()
    fates = dict(zip(cols["seq"].tolist(), cols["t_deliver_s"].tolist(), strict=True))
    assert sorted(fates) == list(range(n))
    delivered = [k for k in range(n) if not math.isnan(fates[k])]
    assert 0.55 * n < len(delivered) < 0.85 * n
    assert [s for s, _ in released] == sorted(delivered, key=lambda k: (fates[k], k))  # in delivery order
    assert all(due == fates[s] for s, due in released)  # stamped with the planned delivery, bit for bit
    assert {m.seq for m in notices if m.dropped} == set(range(n)) - set(delivered)
    assert {m.seq for m in notices if not m.dropped} <= set(delivered)
    c, st = node.counters, node.stats[0]
    assert (c["received_m2s"], st.offered, st.delivered, st.lost_total) == (n, n, len(delivered), n - len(delivered))
    assert c["notices_m2s"] == len(notices)
    assert len(rows) == len(delivered) and (rows[:, 5] >= rows[:, 3] - 1e-6).all()  # never before its time
    assert np.median(rows[:, 5] - rows[:, 3]) < 1e-3  # and close to it (a loaded host may stall one)


def test_a_sender_past_the_plan_is_planned_on_the_spot(tmp_path, monkeypatch):
    """A sender far ahead of the plan (a netem restarted late in a run too long to plan at set-up)
    makes the relay hand back for a plan; one past the run's last tick is refused."""
    monkeypatch.setattr(fate_table, "PLAN_SETUP_FRAMES", 0)  # planned a chunk at a time, as a long run
    scn, node, master, slave = _planned_netem(tmp_path, ["channel.model=ideal"], 20.0)
    wake, other = socket.socketpair()
    try:
        node.clock.set_epoch(time.monotonic_ns() - 19_500_000_000)  # 19.5 s into the run
        p = node.table.dirs[0]
        far = 19_400  # far beyond what was planned ahead
        assert p.end < far
        master.sendto(encode_master(MasterState(far, far * 1e-3, 0.3, 0.0), 0, scn.traffic.payload_B),
                      ("127.0.0.1", scn.realtime.netem_master_port))
        master.sendto(encode_master(MasterState(20_000, 20.0, 0.3, 0.0), 0, scn.traffic.payload_B),
                      ("127.0.0.1", scn.realtime.netem_master_port))  # past the run's last tick
        _serve_until(node, wake, lambda: "bad_schedule_m2s" in node.relay.counters())
        node.flush()
        got = _received(slave)
    finally:
        for s in (wake, other, master, slave):
            s.close()
    assert p.done and p.end == 20_000 > far
    assert [decode(g, LIMITS, scn.traffic.payload_B)[1].seq for g in got] == [far]
    assert (node.counters["received_m2s"], node.counters["bad_schedule_m2s"]) == (1, 1)
    _close(node)


def _close(node) -> None:
    for sock in node.out:
        sock.close()
    node.releases.close()
    node.loop.close()


def _receiver_kind(data: bytes, size_B: int, expect: int, limits) -> str | None:
    """What common/rt/periodic.py's receive made of a datagram in Python (decode, then the type)."""
    try:
        mtype, _msg, _, _ = decode(data, limits, size_B)
    except WireError as e:
        return f"bad_{e.kind}"
    if mtype == MSG_FATE_NOTICE:
        return "notice"
    return None if mtype == expect else "bad_type"


@pytest.mark.parametrize("size_B", [48, 50, 200])
def test_the_receivers_compiled_checks_are_the_wires(size_B):
    rng = random.Random(size_B + 1)
    limits = {MSG_MASTER_STATE: (1.83, 30.0), MSG_SLAVE_STATE: (1.83, 3.5e4), MSG_FATE_NOTICE: (1.0, 0.0)}
    ft = np.zeros(rk.FT_LEN)
    payload_table(ft, limits)
    buf = np.zeros(words8(rx_buffer_B(size_B)), np.uint8)
    seen: set = set()
    for _ in range(6000):
        data = _fuzzed(rng, size_B)[:len(buf)]
        for expect in (MSG_MASTER_STATE, MSG_SLAVE_STATE):
            buf[:len(data)] = np.frombuffer(data, np.uint8)
            k = rk.check_received(buf, len(data), size_B, expect, ft)
            got = {0: None, rk.NOTICE_OK: "notice"}.get(k) if k <= 0 else rk.COUNTER_NAMES[k]
            assert got == _receiver_kind(data, size_B, expect, limits), data
            seen.add(got)
    assert seen >= {None, "notice", "bad_short", "bad_oversized", "bad_magic", "bad_version", "bad_type", "bad_time",
                    "bad_nonfinite", "bad_range"}


def test_a_wait_for_fates_that_runs_out_is_recorded_and_suspends_the_next_until_evidence_comes():
    """The master's tick at 3 ms needs the slave's packet of 2.5 ms: nothing comes, so it waits its
    budget (2 ms), records an overrun, and the next tick does not wait again until new evidence
    (a packet) arrives; then a tick that lacks its packet waits again."""
    from common.rt.tick import TickKernel

    rx_sock = open_udp("127.0.0.1", 0, 1 << 20)
    netem = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    netem.bind(("127.0.0.1", 0))
    wake, other = socket.socketpair()
    try:
        k = TickKernel(rx_sock, netem.getsockname(), size_B=50, rx_B=rx_buffer_B(50), expect=MSG_SLAVE_STATE,
                       sends=MSG_MASTER_STATE, limits=LIMITS, period_s=1e-3, peer_t0_s=0.5e-3, peer_first=False,
                       causal=True, budget_s=0.002, offset_ns=time.time_ns() - time.monotonic_ns())
        k.start(time.monotonic_ns(), wake.fileno())
        t0 = time.monotonic()
        assert k.receive(3e-3) == (0, 0)
        assert time.monotonic() - t0 >= 0.002
        assert k.receive(4e-3) == (0, 0)  # suspended: no second budget
        _, _, waits = k.take_rows()
        assert waits[:, [0, 3, 4, 5]].tolist() == [[3e-3, 1.0, 2.0, -1.0]]
        for seq in range(4):  # the slave's ticks 0.5 .. 3.5 ms, all at once
            netem.sendto(encode_slave(SlaveState(seq, 0.5e-3 + seq * 1e-3, 0.3, 1.0), 0, 50), rx_sock.getsockname())
        lo, hi = k.receive(4e-3)
        assert k.rrx[lo:hi, 0].tolist() == [0.0, 1.0, 2.0, 3.0]  # all due by 4 ms, in order
        assert k.counters() == {"received": 4, "waits": 1, "wait_overruns": 1}
        k.receive(6e-3)  # needs seq 5: evidence grew since the overrun, so it waits again
        assert k.counters()["waits"] == 2
        assert k.send(7, 6e-3, np.array([0.25, 0.0])) > 0
        got = netem.recv(100)
        assert decode(got, LIMITS, 50)[1].seq == 7 and len(got) == 50
    finally:
        for s in (rx_sock, netem, wake, other):
            s.close()


def test_a_strangers_datagram_is_counted_foreign_and_goes_no_further(tmp_path):
    """The compiled relay and the compiled receive take datagrams only from their configured peer's
    address (the kernel compares the sender's sockaddr); anything else is counted, not relayed."""
    from common.rt.tick import TickKernel

    scn, node, master, slave = _planned_netem(tmp_path, ["channel.model=ideal"], 1.0)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    wake, other = socket.socketpair()
    try:
        node.clock.set_epoch(time.monotonic_ns())
        good = encode_master(MasterState(0, 0.0, 0.3, 0.0), 0, scn.traffic.payload_B)
        stranger.sendto(good, ("127.0.0.1", scn.realtime.netem_master_port))
        master.sendto(good, ("127.0.0.1", scn.realtime.netem_master_port))
        _serve_until(node, wake, lambda: {"foreign_m2s", "received_m2s"} <= set(node.relay.counters()))
        node.flush()
        assert (node.counters["foreign_m2s"], node.counters["received_m2s"]) == (1, 1)
        assert len(_received(slave)) == 1  # the real one, relayed once
        k = TickKernel(slave, ("127.0.0.1", scn.realtime.netem_slave_port), size_B=scn.traffic.payload_B,
                       rx_B=rx_buffer_B(scn.traffic.payload_B), expect=MSG_MASTER_STATE, sends=MSG_SLAVE_STATE,
                       limits=LIMITS, period_s=1e-3, peer_t0_s=0.0, peer_first=True, causal=True, budget_s=0.0,
                       offset_ns=time.time_ns() - time.monotonic_ns())
        k.start(node.clock.t0_ns, wake.fileno())
        stranger.sendto(good, slave.getsockname())
        k.drain()
        assert k.counters() == {"foreign": 1}
    finally:
        for s in (wake, other, master, slave, stranger):
            s.close()
    _close(node)


def test_a_run_too_long_to_plan_at_set_up_is_planned_in_the_run_a_direction_at_a_time(tmp_path, monkeypatch):
    """A run planned whole at set-up schedules no planning; a longer one plans 0.1 s of one direction
    per call, the two in turn, for a sender near the end of what is planned."""
    for sub in ("whole", "long"):
        (tmp_path / sub).mkdir()
    _, whole, *socks = _planned_netem(tmp_path / "whole", ["channel.model=ideal"], 2.0)
    monkeypatch.setattr(fate_table, "PLAN_SETUP_FRAMES", 0)
    _, node, *more = _planned_netem(tmp_path / "long", ["channel.model=ideal"], 20.0)
    try:
        for n, want in ((whole, []), (node, [fate_table.PLAN_CHUNK_S / 2])):
            calls: list = []
            n.hot_made(SimpleNamespace(every=lambda period_s, fn, calls=calls: calls.append((period_s, fn))))
            assert [c[0] for c in calls] == want
        plan = calls[0][1]
        dirs = node.table.dirs
        ends = {d: p.end for d, p in dirs.items()}
        for d, end in ends.items():  # each sender 10 frames short of the plan's end
            node.relay.st[int(d) * rk.DIR_SLOTS + rk.W_NEWEST] = end - 10
        chunk = round(fate_table.PLAN_CHUNK_S / node.traffic.period_s)
        plan()
        assert sorted(p.end - ends[d] for d, p in dirs.items()) == [0, chunk]  # one direction a call
        plan()
        assert [p.end - ends[d] for d, p in dirs.items()] == [chunk, chunk]  # then the other
    finally:
        for s in (*socks, *more):
            s.close()
        _close(whole)
        _close(node)
