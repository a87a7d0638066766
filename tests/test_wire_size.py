"""One packet size (issue 12): the real-time testbed's datagrams are traffic.payload_B bytes, the
size the channel model charges airtime for (common/wire.py: the 48-byte message, zero padding)."""

from __future__ import annotations

import json
import socket

import pytest
from conftest import free_udp_ports

from common.messages import MasterState
from common.wire import MSG_MASTER_STATE, MSG_SLAVE_STATE, decode, encode_master, encode_notice
from teleop.cli import main
from testbed.nodes import build_node
from testbed.nodes import main as node_main
from testbed.realtime import run_realtime
from testbed.scenario import load_scenario


def test_a_run_at_120_bytes_carries_120_byte_datagrams_end_to_end(tmp_path, port_overrides):
    s = run_realtime("S3", [*port_overrides, "traffic.payload_B=120"], seed=3, duration_s=1.0, out_dir=tmp_path)
    assert s["complete"] and not s["interrupted"]
    netem = json.loads((tmp_path / "netem.json").read_text())
    assert (netem["datagram_B"], netem["notice_B"]) == (120, 48)
    recs = {r: json.loads((tmp_path / f"{r}.json").read_text())["counters"] for r in ("master", "slave")}
    # Every datagram of the run was 120 bytes: the netem and both receivers refuse any other length
    # (bad_short / bad_oversized), and none refused anything while taking the whole stream.
    for counters in (netem["counters"], *recs.values()):
        assert not [k for k in counters if k.startswith("bad_")], counters
    assert netem["counters"]["received_m2s"] == recs["master"]["sent"] == 1000
    assert netem["counters"]["received_s2m"] == recs["slave"]["sent"] == 1000
    for d, receiver in (("m2s", "slave"), ("s2m", "master")):
        assert recs[receiver]["received"] == netem["directions"][d]["delivered"] > 800  # S3 loses ~16 %
    assert json.loads((tmp_path / "scenario.json").read_text())["channel"]["mac"]["packet_B"] == 148  # + UDP/IP


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(5.0)
    return s


def _scenario(master: int, netem_master: int, netem_slave: int, slave: int, size: int):
    return load_scenario("S3", [f"realtime.master_port={master}", f"realtime.netem_master_port={netem_master}",
                                f"realtime.netem_slave_port={netem_slave}", f"realtime.slave_port={slave}",
                                "channel.model=ideal", f"traffic.payload_B={size}"], seed=5)


def test_the_netem_offers_only_datagrams_of_the_runs_size_and_relays_them_padded(tmp_path):
    sender, receiver = _udp(), _udp()
    nm, ns = free_udp_ports(2)
    node = build_node("netem", _scenario(sender.getsockname()[1], nm, ns, receiver.getsockname()[1], 64), tmp_path)
    node.loop.run_until_complete(node.setup())
    try:
        read = node.readers[0][1]  # the master-facing socket's callback
        sent = [encode_master(MasterState(0, 0.0, 0.3, 0.0), 0),  # 48: a version-2-sized datagram
                encode_master(MasterState(1, 1e-3, 0.3, 0.0), 0, 63),
                encode_master(MasterState(2, 2e-3, 0.3, 0.0), 0, 65),
                encode_master(MasterState(3, 3e-3, 0.3, 0.0), 0, 3000),  # beyond the 2048 B buffer, whole
                encode_notice(4, 4e-3, 4e-3, True, 0),  # a notice is no sender's
                encode_master(MasterState(5, 5e-3, 0.3, 0.0), 0, 64)]
        for d in sent:
            sender.sendto(d, ("127.0.0.1", node.ports[0]))
            read()
        c = node.counters
        assert (c.get("bad_short_m2s"), c.get("bad_oversized_m2s"), c.get("bad_type_m2s"), c.get("received_m2s")) \
            == (2, 2, 1, 1)
        assert node.model.stats[0].offered == 1  # only seq 5 reached the channel
        out = receiver.recv(4096)  # the ideal channel released it at once, to the slave's address
        # seq 5's header and message as sent, its padding kept (the netem rewrote only t_due_s)
        assert len(out) == 64 and out[:24] == sent[-1][:24] and out[32:] == sent[-1][32:]
    finally:
        for sock in node.out:
            sock.close()
        node.releases.close()
        node.loop.close()
        sender.close()
        receiver.close()


@pytest.mark.parametrize("role", ["master", "slave"])
def test_the_master_and_the_slave_send_datagrams_of_the_runs_size(tmp_path, role):
    netem = _udp()
    port = netem.getsockname()[1]
    own = free_udp_ports(1)[0]
    ports = (own, port, 0, 0) if role == "master" else (0, 0, port, own)
    node = build_node(role, _scenario(*ports, size=200), tmp_path)
    node.loop.run_until_complete(node.setup())
    try:
        node.tick()  # one tick: one state datagram to the netem's address
        data, addr = netem.recvfrom(4096)
        assert addr[1] == own and len(data) == 200 and data[48:] == bytes(152)
        mtype, msg, _, _ = decode(data, size_B=200)
        assert mtype == (MSG_MASTER_STATE if role == "master" else MSG_SLAVE_STATE) and msg.seq == 0
    finally:
        node.finish()
        node.loop.close()
        netem.close()


def test_teleop_run_refuses_a_payload_under_the_48_byte_state_in_one_line(capsys):
    assert main(["run", "S3", "--duration", "1", "--set", "traffic.payload_B=40"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "traffic.payload_B = 40" in err and "48 B of state" in err


@pytest.mark.parametrize("role", ["master", "netem", "slave"])
def test_each_role_started_alone_refuses_it_too(role, capsys):
    assert node_main(role, ["S3", "--set", "traffic.payload_B=47"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "traffic.payload_B = 47" in err


def test_the_models_still_take_any_size(capsys):
    # Table IV's NS2 airtime needs an IP packet of 50 B (payload 22): the channel alone models it
    assert main(["channel", "S3", "--set", "channel.model=retry", "--set", "traffic.payload_B=22",
                 "--duration", "0.1", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["traffic"]["payload_B"] == 22 and s["traffic"]["mac_packet_B"] == 50
