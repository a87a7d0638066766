"""The netem relays only the sender's real stream (issue 13, item 8): payloads decoded and checked
as the receivers check them, each refusal counted, and the channel's draws untouched by the rest."""

from __future__ import annotations

import select
import socket
import struct

from conftest import free_udp_ports

from common.messages import MasterState
from common.wire import encode_master
from testbed.nodes import build_node
from testbed.scenario import load_scenario

B = 50  # S3's traffic.payload_B: the length of the run's state datagrams


def _netem(tmp_path, master_port: int, orchestrated: bool = False, duration_s: float = 20.0):
    ports = free_udp_ports(3)
    scn = load_scenario("S3", [f"realtime.master_port={master_port}", f"realtime.netem_master_port={ports[0]}",
                               f"realtime.netem_slave_port={ports[1]}", f"realtime.slave_port={ports[2]}",
                               "channel.model=bernoulli", "channel.loss=0.5", f"duration_s={duration_s}"], seed=5)
    node = build_node("netem", scn, tmp_path, orchestrated)
    node.loop.run_until_complete(node.setup())
    return node


def _feed(node, sender: socket.socket, datagrams: list[bytes]) -> None:
    if node.relay is not None:  # planned fates: the compiled relay, served until it has read each one
        wake, _other = socket.socketpair()
        inbox = node.out[1]  # the master-facing socket (out[S2M]: frames to the master leave by it)
        with wake, _other:
            for d in datagrams:
                sender.sendto(d, ("127.0.0.1", node.ports[0]))
                while select.select([inbox], [], [], 0)[0]:
                    node.relay.serve(node.clock.now_s() + 0.002, wake.fileno(), node.clock.t0_ns, 1e9)
        node.flush()
        return
    read = node.readers[0][1]  # the master-facing socket's callback
    for d in datagrams:
        sender.sendto(d, ("127.0.0.1", node.ports[0]))
        read()


def _close(node) -> None:
    for sock in node.out:
        sock.close()
    node.releases.close()
    node.loop.close()


def test_the_netem_refuses_what_receivers_refuse_and_its_draws_stay_the_twins(tmp_path):
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.bind(("127.0.0.1", 0))
    real = [encode_master(MasterState(k, k * 1e-3, 0.3, 0.0), 0, B) for k in range(40)]
    nan = bytearray(encode_master(MasterState(3, 0.003, 0.3, 0.0), 0, B))
    nan[32:40] = struct.pack("<d", float("nan"))
    junk = [bytes(nan),
            encode_master(MasterState(4, 0.004, 50.0, 0.0), 0, B),  # x_m 50 m: inside 100 m, not this plant's
            encode_master(MasterState(2**32 - 1, 0.004, 0.3, 0.0), 0, B)]  # the lock-out seq
    mixed = real[:5] + junk + [real[2]] + real[5:]  # real[2] again: a replay
    try:
        a, b = (tmp_path / "a"), (tmp_path / "b")
        a.mkdir()
        b.mkdir()
        clean = _netem(a, sender.getsockname()[1])
        _feed(clean, sender, real)
        attacked = _netem(b, sender.getsockname()[1])
        _feed(attacked, sender, mixed)
        c = attacked.counters
        assert (c["received_m2s"], c["bad_nonfinite_m2s"], c["bad_range_m2s"], c["bad_seq_m2s"],
                c["bad_replay_m2s"]) == (40, 1, 1, 1, 1)
        fa, fb = clean.model.fates, attacked.model.fates
        assert list(fb.seq) == list(range(40))  # only the real stream was offered...
        assert list(fb.outcome) == list(fa.outcome)  # ...so its draws are the clean run's
        assert 5 < sum(1 for o in fa.outcome if o != fa.outcome[0]) < 35  # and the draws do matter
        _close(clean)
        _close(attacked)
    finally:
        sender.close()


def test_a_planned_netem_gives_each_frame_the_twins_fate_whatever_reached_it(tmp_path):
    """Orchestrated (a common epoch), the netem relays bernoulli by its fate table: three datagrams
    lost before it (a socket overflow) change no other frame's fate, where a netem offering frame
    by frame shifts every later draw by three; a datagram off the run's schedule is refused."""
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.bind(("127.0.0.1", 0))
    real = [encode_master(MasterState(k, k * 1e-3, 0.3, 0.0), 0, B) for k in range(60)]
    gapped = real[:10] + real[13:59]
    off_schedule = encode_master(MasterState(59, 0.0595, 0.3, 0.0), 0, B)  # seq 59's tick is 0.059
    past_end = encode_master(MasterState(60, 0.060, 0.3, 0.0), 0, B)  # a 0.06 s run has ticks 0-59
    outcomes = {}
    try:
        runs = (("planned", True, real), ("planned_gap", True, [*gapped, off_schedule, past_end]),
                ("offered", False, real), ("offered_gap", False, gapped))
        for name, orchestrated, stream in runs:
            (tmp_path / name).mkdir()
            node = _netem(tmp_path / name, sender.getsockname()[1], orchestrated, duration_s=0.06)
            assert (node.table is not None) == orchestrated
            _feed(node, sender, stream)
            if orchestrated:
                cols = node.table.take_all()
                outcomes[name] = dict(zip(cols["seq"].tolist(), cols["outcome"].tolist(), strict=True))
            else:
                outcomes[name] = dict(zip(node.model.fates.seq, node.model.fates.outcome, strict=True))
            if name == "planned_gap":
                # off its seq's tick: relayed with that seq's fate (a sender of ours never does it);
                # past the run's last tick: refused
                c = node.counters
                assert (c["off_schedule_m2s"], c["bad_schedule_m2s"], c["received_m2s"]) == (1, 1, 57)
                assert node.stats[0].offered == 57
            _close(node)
    finally:
        sender.close()
    later = range(13, 59)
    assert [outcomes["planned_gap"][k] for k in later] == [outcomes["planned"][k] for k in later]
    assert outcomes["planned_gap"][59] == outcomes["planned"][59]  # off its tick: its seq's fate
    assert outcomes["planned"] == outcomes["offered"]  # the same draws, planned or offered
    assert [outcomes["offered_gap"][k] for k in later] != [outcomes["offered"][k] for k in later]


def test_loss_outside_the_channel_is_never_negative_and_refusals_reach_the_summary(tmp_path):
    import json

    from testbed.summary import summarise_run

    scn = load_scenario("S3", duration_s=0.1)
    recs = {"master": {"counters": {"sent": 100, "received": 90}},
            "slave": {"counters": {"sent": 100, "received": 104, "bad_range": 2, "stale": 1}},
            "netem": {"counters": {"received_m2s": 100, "received_s2m": 100, "bad_replay_m2s": 7},
                      "directions": {"m2s": {"offered": 100, "delivered": 100, "lost": {}},
                                     "s2m": {"offered": 100, "delivered": 90, "lost": {"phy": 10}}}}}
    for role, r in recs.items():
        (tmp_path / f"{role}.json").write_text(json.dumps(r))
    p = summarise_run(tmp_path, scn)["packets"]  # no traces at all: still a summary
    # 104 received of 100 delivered: 4 injected from a trusted address, not a negative loss
    assert p["m2s"]["lost_outside_channel"] == 0 and p["m2s"]["arrived_beyond_sent"] == 4
    assert p["m2s"]["refused_at_netem"] == {"bad_replay_m2s": 7}
    assert p["m2s"]["refused_at_receiver"] == {"bad_range": 2, "stale": 1}
    assert p["s2m"]["lost_outside_channel"] == 0 and p["s2m"]["arrived_beyond_sent"] == 0


def test_a_loss_with_no_packet_lost_outside_the_channel_prints_as_the_channels(tmp_path):
    import json

    from testbed.summary import summarise_run

    scn = load_scenario("S3", duration_s=0.1)
    recs = {"master": {"counters": {"sent": 20000, "received": 20000}},
            "slave": {"counters": {"sent": 20000, "received": 16709}},
            "netem": {"counters": {"received_m2s": 20000, "received_s2m": 20000},
                      "directions": {"m2s": {"offered": 20000, "delivered": 16709, "lost": {"phy": 3291},
                                             "loss": 3291 / 20000},
                                     "s2m": {"offered": 20000, "delivered": 20000, "lost": {}, "loss": 0.0}}}}
    for role, r in recs.items():
        (tmp_path / f"{role}.json").write_text(json.dumps(r))
    p = summarise_run(tmp_path, scn)["packets"]["m2s"]
    assert p["measured"] == p["modelled"]  # 16.455 %: both print 16.46, not 16.45 beside 16.46


def test_the_netem_counts_what_its_senders_left_unread_in_its_sockets_at_its_stop():
    """A sender behind the clock sends after the netem's last read: those datagrams are counted per
    direction (testbed/summary.py then explains them), a stranger's are not."""
    import socket

    from netem.link import Direction
    from netem.node import NetemNode

    def udp() -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        return s

    rx_m, rx_s, master, slave, stranger = (udp() for _ in range(5))
    try:
        node = object.__new__(NetemNode)  # only what _count_unread reads
        node.out = [rx_s, rx_m]  # out[d] is the socket frames of d leave by: the other side's
        node.addr = {Direction.M2S: master.getsockname(), Direction.S2M: slave.getsockname()}
        node.counters = {}
        for _ in range(3):
            master.sendto(b"\0" * 50, rx_m.getsockname())
        stranger.sendto(b"\0" * 50, rx_m.getsockname())
        slave.sendto(b"\0" * 50, rx_s.getsockname())
        node._count_unread()
        assert node.counters == {"unread_at_stop_m2s": 3, "unread_at_stop_s2m": 1}
    finally:
        for s in (rx_m, rx_s, master, slave, stranger):
            s.close()
