"""``teleop run --foxglove``: a WebSocket client subscribes during a short run and decodes what the
server sends with the schemas it advertised; the values are the run's (summary.json)."""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common.errors import ConfigError
from teleop.cli import main
from teleop.live import DEFAULT_HOST, DEFAULT_PORT, SCHEMAS, is_loopback, parse_endpoint

STROKE_M = 0.609  # slave/params.py PlantParams.stroke_m
# foxglove-sdk 0.30 speaks "foxglove.sdk.v1"; older servers and the protocol's spec "foxglove.websocket.v1"
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def listen(port: int, proc: subprocess.Popen) -> tuple[dict[int, dict], list[tuple[int, int, bytes]]]:
    """Connect (retrying while the run starts), subscribe to every advertised channel, and collect
    (subscription id, timestamp, payload) until the server goes away."""
    import websockets

    ws = None
    while ws is None:
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, open_timeout=2)
        except (TimeoutError, OSError, websockets.InvalidHandshake):
            if proc.poll() is not None:
                raise AssertionError("teleop run ended before its server accepted a client") from None
            await asyncio.sleep(0.05)
    subs: dict[int, dict] = {}
    frames: list[tuple[int, int, bytes]] = []
    async with ws:
        try:
            while True:
                m = await asyncio.wait_for(ws.recv(), timeout=60)
                if isinstance(m, str):
                    j = json.loads(m)
                    if j["op"] == "advertise":
                        new = [{"id": len(subs) + i + 1, "channelId": c["id"]} for i, c in enumerate(j["channels"])]
                        subs.update({s["id"]: c for s, c in zip(new, j["channels"], strict=True)})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                else:
                    assert m[0] == 1, f"opcode {m[0]}"  # message data
                    sid, ts = struct.unpack_from("<IQ", m, 1)
                    frames.append((sid, ts, m[13:]))
        except websockets.ConnectionClosed:
            pass
    return subs, frames


def test_foxglove_client_decodes_the_runs_values_with_the_advertised_schemas(tmp_path, port_overrides):
    pytest.importorskip("foxglove")
    pytest.importorskip("websockets")
    from jsonschema import validate

    port = free_tcp_port()
    out = tmp_path / "run"
    sets = [a for kv in port_overrides for a in ("--set", kv)]
    before = time.time_ns()
    proc = subprocess.Popen([sys.executable, "-m", "teleop", "run", "S3", "--duration", "2", "--out", str(out),
                             "--json", "--foxglove", f"127.0.0.1:{port}", *sets],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        subs, frames = asyncio.run(asyncio.wait_for(listen(port, proc), timeout=120))
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    after = time.time_ns()
    assert proc.returncode == 0, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert json.loads(stdout)["verdict"] == summary["verdict"]

    # every topic advertised, JSON with a JSON Schema; every message valid against its schema
    by_topic = {c["topic"]: c for c in subs.values()}
    assert set(SCHEMAS) <= set(by_topic)
    msgs: dict[str, list[tuple[int, dict]]] = {}
    for sid, ts, payload in frames:
        c = subs[sid]
        assert c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
        m = json.loads(payload)
        validate(m, json.loads(c["schema"]))
        msgs.setdefault(c["topic"], []).append((ts, m))
    for topic in SCHEMAS:
        assert msgs.get(topic), f"nothing on {topic}"
    # one time axis: the run's wall-clock epoch plus each line's run time, during the run
    epochs = [ts - m["t_s"] * 1e9 for v in msgs.values() for ts, m in v]
    assert max(epochs) - min(epochs) < 1e3  # ns
    assert all(before <= ts <= after for v in msgs.values() for ts, _ in v)

    # positions inside the stroke, the slave following the master (S3 is acceptable)
    master = [m for _, m in msgs["/master"]]
    slave = [m for _, m in msgs["/slave"]]
    # ~4 lines a second for 2 s and the drain on a quiet host; the hot loop serves its deadlines
    # before its housekeeping (up to a period overdue), so a loaded host sends fewer: at least
    # two, whatever the host.
    assert len(master) >= 2 and len(slave) >= 2
    assert all(0.0 <= m["xm_m"] <= STROKE_M for m in master)
    assert all(0.0 <= m["xs_m"] <= STROKE_M for m in slave)
    # it moves: S3's operator rests at 0.300 m for 0.75 s, then strokes (0.309 m at 1 s, 0.338 at 2 s)
    later = [m["xm_m"] for m in master if m["t_s"] > 1.0]
    assert later and min(later) > 0.301
    assert all(abs(m["ex_m"]) < 0.01 for m in master if m["ex_m"] is not None)

    # the channel's counts: what the netem had counted by its last line, against the run's totals
    last = msgs["/channel"][-1][1]
    for d in ("m2s", "s2m"):
        p = summary["packets"][d]
        c = last[d]
        missing = p["sent"] - c["offered"]  # offered after the netem's last line, if any
        assert 0 <= missing <= 0.1 * p["sent"], (d, c, p)
        assert p["lost_in_channel"] - missing <= c["lost"] <= p["lost_in_channel"], (d, c, p)
        assert p["received"] - missing <= c["delivered"] <= p["received"], (d, c, p)
        # the wall-clock rate over the last window: the traffic's rate on a quiet host, less while a
        # loaded host makes the run fall behind, more while it catches up -- a timing figure, shown
        assert c["rate_per_s"] is not None and c["rate_per_s"] > 0
        windows = [m[d] for _, m in msgs["/loss"] if m[d] is not None]
        assert windows and all(0.0 <= w <= 1.0 for w in windows)
    assert last["d_m"] == pytest.approx(120.0)  # S3
    assert -90.0 < last["mean_dBm"] < -40.0

    # running indices, all six, then the run's verdict, equal to summary.json's
    ind = msgs["/indices"][-1][1]
    assert all(ind[n] is not None and ind[n] >= 0 for n in ("ise_x", "iae_x", "mmo_x", "ise_F", "iae_F", "mmo_F"))
    verdicts = [m for _, m in msgs["/verdict"]]
    assert not any(v["final"] for v in verdicts[:-1])
    final = verdicts[-1]
    assert final["final"] and final["region"] == summary["verdict"]["region"]
    assert final["indices"] == pytest.approx(summary["verdict"]["indices"])
    assert msgs["/verdict"][-1][0] == max(ts for v in msgs.values() for ts, _ in v)  # the latest message


def test_endpoint_parsing_and_loopback():
    assert parse_endpoint("") == (DEFAULT_HOST, DEFAULT_PORT)
    assert parse_endpoint("9000") == (DEFAULT_HOST, 9000)
    assert parse_endpoint(":9001") == (DEFAULT_HOST, 9001)
    assert parse_endpoint("localhost:9002") == ("localhost", 9002)
    assert parse_endpoint("[::1]:9003") == ("::1", 9003)
    assert parse_endpoint("0.0.0.0") == ("0.0.0.0", DEFAULT_PORT)
    for bad in ("host:port", "1.2.3.4:70000"):
        with pytest.raises(ConfigError):
            parse_endpoint(bad)
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.2") and not is_loopback("example.org")
    from teleop.cmd_run import FOXGLOVE_DEFAULT

    assert f"{DEFAULT_HOST}:{DEFAULT_PORT}" == FOXGLOVE_DEFAULT


def test_foxglove_refuses_a_non_loopback_host_in_one_line(capsys, tmp_path):
    code = main(["run", "S3", "--duration", "1", "--out", str(tmp_path / "r"), "--foxglove", "0.0.0.0:8765"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--foxglove-remote" in err[0]
    assert not (tmp_path / "r" / "scenario.json").exists()  # refused before anything started


def test_foxglove_without_the_package_is_one_line(capsys, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "foxglove", None)  # as if the optional package were missing
    code = main(["run", "S3", "--duration", "1", "--out", str(tmp_path / "r"), "--foxglove"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "teleop-emulator[live]" in err[0]


def test_live_layout_plots_only_fields_the_live_topics_have():
    layout = json.loads((Path(__file__).resolve().parents[1] / "tools" / "foxglove-live-layout.json").read_text())
    fields = {t: set(s["properties"]) for t, s in SCHEMAS.items()}
    plotted = set()
    for panel, cfg in layout["configById"].items():
        paths = [p["value"] for p in cfg.get("paths", [])] + ([cfg["topicPath"]] if "topicPath" in cfg else [])
        for value in paths:
            topic, _, path = value.partition(".")
            assert topic in fields, (panel, value)
            if path:
                assert path.split(".")[0] in fields[topic], (panel, value)
            plotted.add(value)
        for p in cfg.get("paths", []):
            assert p.get("label"), (panel, p["value"])  # every line named in the legend
    assert {"/master.xm_m", "/slave.xs_m", "/master.fm_N", "/slave.fs_N", "/loss.m2s", "/loss.s2m",
            "/channel.d_m", "/channel.mean_dBm", "/indices.mmo_x"} <= plotted
    # every panel placed in the layout tree
    placed = set()

    def walk(node):
        if isinstance(node, str):
            placed.add(node)
        else:
            walk(node["first"])
            walk(node["second"])

    walk(layout["layout"])
    assert placed == set(layout["configById"])
