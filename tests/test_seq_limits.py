"""What a receiver accepts (issue 13, item 1): a bounded forward window on sequence numbers, and
payload limits derived from the run's plant and device."""

from __future__ import annotations

import pytest

from common.messages import MasterState, SlaveState
from common.wire import (
    RESYNC_PACKETS,
    SEQ_JUMP,
    SEQ_NEW,
    SEQ_STALE,
    SEQ_WINDOW_S,
    SeqWindow,
    WireError,
    decode,
    encode_master,
    encode_slave,
)
from testbed.nodes import build_node, wire_limits
from testbed.scenario import load_scenario

P = 1e-3
BOGUS = 2**32 - 1
B = 50  # S3's traffic.payload_B: the length of the run's state datagrams


def test_one_bogus_seq_does_not_lock_the_real_stream_out():
    w = SeqWindow(P)
    assert w.check(0, 0.0) == SEQ_NEW
    assert w.check(BOGUS, 0.0005) == SEQ_JUMP
    # the real stream goes on as if nothing had come
    assert [w.check(k, k * P) for k in range(1, 50)] == [SEQ_NEW] * 49
    assert w.newest == 49 and w.check(49, 0.05) == SEQ_STALE and w.check(10, 0.05) == SEQ_STALE


def test_the_window_is_a_few_seconds_of_ticks_plus_the_time_since_the_newest():
    w = SeqWindow(P)
    assert w.window == round(SEQ_WINDOW_S / P)
    w.check(100, 0.1)
    assert w.check(100 + w.window + 10, 0.1) == SEQ_JUMP  # more ticks than the clock allows
    # after a 30 s outage the sender is 30 000 ticks further on: accepted, nothing locks out
    assert w.check(100 + 30_000, 30.1) == SEQ_NEW


def test_resynchronisation_takes_a_run_of_consecutive_packets_never_a_stray_one():
    w = SeqWindow(P)
    w.check(0, 0.0)
    far = 10_000_000  # a sender started long before its receiver
    got = [w.check(far + k, 0.001 * (k + 1)) for k in range(RESYNC_PACKETS)]
    assert got == [SEQ_JUMP] * (RESYNC_PACKETS - 1) + [SEQ_NEW] and w.resyncs == 1
    # strays between real packets never add up to a re-synchronisation
    w2 = SeqWindow(P)
    for k in range(3 * RESYNC_PACKETS):
        assert w2.check(k, k * P) == SEQ_NEW
        assert w2.check(BOGUS - 10 + k, k * P) == SEQ_JUMP
    assert w2.resyncs == 0


def test_the_cores_refuse_a_jump_and_keep_taking_the_real_stream():
    from common.control import ControlParams
    from master.core import MasterCore
    from slave.core import SlaveCore
    from slave.params import PlantParams
    from slave.plant import Plant

    s = SlaveCore(ControlParams(), Plant(PlantParams()), P)
    assert s.on_master_state(MasterState(0, 0.0, 0.31, 0.0), 0.0)
    assert not s.on_master_state(MasterState(BOGUS, 0.001, 0.9, 0.0), 0.001)
    assert s.on_master_state(MasterState(1, 0.001, 0.32, 0.0), 0.002) and s.xm_rx_m == 0.32

    class Still:
        def intention(self, t_s):
            return 0.3, 0.0

    scn = load_scenario("S3")
    m = MasterCore(scn.control, scn.master, Still(), P)
    assert not m.on_slave_state(SlaveState(BOGUS, 0.0, 0.3, 5.0), 0.0005)
    assert m.on_slave_state(SlaveState(0, 0.0, 0.3, 7.0), 0.001) and m.fs_rx_N == 7.0


def test_limits_follow_the_plant_and_refuse_a_force_far_beyond_it():
    scn = load_scenario("S3")
    lim = wire_limits(scn)
    plant_max_N = scn.plant.ps_Pa * scn.plant.area_m2  # ~10.9 kN
    assert 2 * plant_max_N < dict(lim.s2m)["fs_N"] < 5 * plant_max_N
    assert dict(lim.m2s)["xm_m"] == dict(lim.s2m)["xs_m"] == pytest.approx(3 * scn.plant.stroke_m)
    t = lim.table()
    decode(encode_slave(SlaveState(1, 0.0, 0.4, plant_max_N), 0), t)  # the plant's maximum passes
    with pytest.raises(WireError) as e:
        decode(encode_slave(SlaveState(1, 0.0, 0.4, 1e6), 0), t)  # inside the generic 1e7 N, not the plant's
    assert e.value.kind == "range"
    with pytest.raises(WireError):
        decode(encode_master(MasterState(1, 0.0, 5.0, 0.0), 0), t)  # 5 m: beyond any stroke here
    # a stiffer plant moves its limit: derived, not a constant
    stiff = load_scenario("S3", ["plant.ps_Pa=1.72e8"])
    assert dict(wire_limits(stiff).s2m)["fs_N"] == pytest.approx(3 * 1.72e8 * scn.plant.area_m2)


def test_the_master_node_counts_refusals_and_takes_the_real_stream(tmp_path):
    zero = [f"realtime.{k}=0" for k in ("master_port", "netem_master_port", "netem_slave_port", "slave_port")]
    node = build_node("master", load_scenario("S3", zero), tmp_path)
    node.loop.run_until_complete(node.setup())
    try:
        src = node.peer_addr
        node.on_datagram(encode_slave(SlaveState(BOGUS, 0.0, 0.3, 0.0), 0, B), src, 0.0001)
        node.on_datagram(encode_slave(SlaveState(0, 0.0, 0.3, 1e6), 0, B), src, 0.0002)  # the 1e6 N
        for k in range(5):
            node.on_datagram(encode_slave(SlaveState(k, k * P, 0.3, 2.0), 0, B), src, k * P + 0.0001)
        node.on_datagram(encode_slave(SlaveState(3, 3 * P, 0.3, 2.0), 0, B), src, 0.006)  # a replay
        node.flush()  # the compiled receive's counts, under the node's names
        c = node.counters
        assert (c.get("bad_seq"), c.get("bad_range"), c.get("received"), c.get("stale")) == (1, 1, 5, 1)
        node.apply_due(0.010)
        node.flush()
        assert node.core.fs_rx_N == 2.0 and node.core.newest_seq == 4
        assert node.counters.get("stale") == 1  # the core refused none of what the node let through
    finally:
        node.finish()  # closes the recorders and the socket
        node.loop.close()
