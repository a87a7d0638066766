"""`teleop export --mcap`: the run's wall-clock epoch, integer columns kept, scenario/seed/version
metadata for run and sim directories, and the shipped Foxglove layout naming only what is exported."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

from teleop.cli import main, package_version
from teleop.cmd_export import run_epoch_ns

LAYOUT = Path(__file__).resolve().parents[1] / "tools" / "foxglove-layout.json"


def read_mcap(path: Path):
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        r = make_reader(fh)
        summary = r.get_summary()
        meta = {m.name: dict(m.metadata) for m in r.iter_metadata()}
        msgs: dict[str, list] = {}
        for schema, channel, message in r.iter_messages():
            msgs.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data), schema))
    return summary, meta, msgs


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    before = time.time_ns()
    assert main(["sim", "walk-away", "--duration", "1", "--seed", "4", "--out", str(d), "--json"]) == 0
    return d, before


def test_sim_export_is_on_the_wall_clock_with_metadata_and_integers(sim_dir, tmp_path, capsys):
    pytest.importorskip("mcap")
    d, before = sim_dir
    capsys.readouterr()
    out = tmp_path / "s.mcap"
    assert main(["export", str(d), "--mcap", str(out), "--json"]) == 0
    capsys.readouterr()
    summary, meta, msgs = read_mcap(out)
    epoch = json.loads((d / "summary.json").read_text())["epoch_unix_ns"]
    assert before - 5e9 < epoch <= time.time_ns()
    t0 = msgs["/trace"][0][0]
    assert t0 == epoch  # t_s = 0 at the run's epoch, not at 1970
    assert msgs["/trace"][-1][0] == epoch + 999_000_000
    m = meta["teleop"]
    assert m["scenario"] == "walk-away" and m["seed"] == "4" and m["channel"] == "phy"
    assert m["version"] == package_version() and m["epoch_unix_ns"] == str(epoch)
    assert m["epoch_source"] == "summary.json epoch_unix_ns" and m["kind"] == "teleop sim --out"
    assert m["verdict"] == f"region {m['region']}"  # a sim's region is the model's own
    trace_schema = json.loads(msgs["/trace"][0][2].data)
    assert trace_schema["properties"]["s2m_rx"] == {"type": "integer"}  # m2s_rx is interpolated: 0.5s
    assert trace_schema["properties"]["xm_m"] == {"type": ["number", "null"]}
    row = msgs["/trace"][5][1]
    assert isinstance(row["s2m_rx"], int) and isinstance(row["xm_m"], float)
    loss = msgs["/loss"]
    assert len(loss) == 10 and all(0.0 <= x[1]["m2s"] <= 1.0 for x in loss)


def test_run_epoch_from_the_process_records(tmp_path):
    (tmp_path / "summary.json").write_text(json.dumps({"scenario": "S3", "duration_s": 2.0}))
    rec = tmp_path / "master.json"
    rec.write_text(json.dumps({"role": "master", "ran_s": 2.5}))
    t_written = 1_700_000_000_000_000_000
    os.utime(rec, ns=(t_written, t_written))
    ns, how = run_epoch_ns(tmp_path)
    assert ns == t_written - 2_500_000_000 and how.startswith("process records")


def test_run_export_keeps_seq_and_watchdog_integers(tmp_path, capsys):
    pytest.importorskip("mcap")
    from conftest import free_udp_ports

    from testbed.realtime import run_realtime

    names = ("master_port", "netem_master_port", "netem_slave_port", "slave_port")
    ports = [f"realtime.{k}={p}" for k, p in zip(names, free_udp_ports(4), strict=True)]
    d = tmp_path / "run"
    run_realtime("S3", ports, seed=5, duration_s=1.0, out_dir=d)
    out = tmp_path / "r.mcap"
    assert main(["export", str(d), "--mcap", str(out)]) == 0
    capsys.readouterr()
    _, meta, msgs = read_mcap(out)
    assert meta["teleop"]["scenario"] == "S3" and meta["teleop"]["seed"] == "5"
    assert meta["teleop"]["kind"] == "teleop run"
    assert abs(int(meta["teleop"]["epoch_unix_ns"]) - time.time_ns()) < 120e9
    for topic, col in (("/master", "watchdog"), ("/slave", "watchdog"), ("/master_rx", "seq"),
                       ("/netem_releases", "seq"), ("/netem_releases", "direction")):
        sch = json.loads(msgs[topic][0][2].data)
        assert sch["properties"][col] == {"type": "integer"}, (topic, col)
        assert all(isinstance(x[1][col], int) for x in msgs[topic][:50])
    assert {"/fates", "/loss"} <= set(msgs)
    assert any(x[1]["rx_dBm"] is not None for x in msgs["/fates"][:20])
    # layout: every plotted path names an exported topic and a field of its schema
    layout = json.loads(LAYOUT.read_text())
    fields = {t: set(json.loads(v[0][2].data)["properties"]) for t, v in msgs.items()}
    fields["/trace"] = {"t_s", "xm_m", "xs_m", "fm_N", "fs_N", "u_V", "m2s_rx", "s2m_rx"}  # sim directories
    plotted = set()
    for panel, cfg in layout["configById"].items():
        for p in cfg.get("paths", []):
            topic, field = p["value"].split(".", 1)
            assert field in fields[topic], (panel, p["value"])
            plotted.add(p["value"])
    assert {"/master.xm_m", "/slave.xs_m", "/master.fm_N", "/slave.fs_N", "/loss.m2s", "/loss.s2m"} <= plotted
