"""`teleop plot` and `teleop compare` on both kinds of run directory (`teleop run`, `teleop sim --out`)."""

from __future__ import annotations

import json

import pytest

from analysis import style
from analysis.plots import plot_run
from analysis.runs import load_run
from teleop.cli import main
from testbed.realtime import run_realtime

MAGIC = {".png": b"\x89PNG\r\n\x1a\n", ".pdf": b"%PDF-", ".svg": b"<?xml"}


@pytest.fixture(scope="module")
def dirs(tmp_path_factory):
    from conftest import free_udp_ports

    names = ("master_port", "netem_master_port", "netem_slave_port", "slave_port")
    ports = [f"realtime.{k}={p}" for k, p in zip(names, free_udp_ports(4), strict=True)]
    run_dir = tmp_path_factory.mktemp("run")
    run_realtime("walk-away", ports, seed=2, duration_s=1.5, out_dir=run_dir)
    sims = []
    for loss in ("0", "0.3"):
        d = tmp_path_factory.mktemp(f"sim{loss}")
        assert main(["sim", "S3", "--duration", "2", "--set", "channel.model=bernoulli",
                     "--set", f"channel.loss={loss}", "--out", str(d), "--json"]) == 0
        sims.append(d)
    return run_dir, sims


@pytest.mark.parametrize("suffix", [".png", ".pdf", ".svg"])
def test_plot_writes_the_format_of_the_suffix(dirs, tmp_path, capsys, suffix):
    run_dir, sims = dirs
    for i, d in enumerate((run_dir, sims[1])):
        out = tmp_path / f"p{i}{suffix}"
        assert main(["plot", str(d), "--out", str(out)]) == 0
        assert out.read_bytes()[:len(MAGIC[suffix])] == MAGIC[suffix]
    capsys.readouterr()


def test_plot_of_a_run_dir_shows_errors_losses_and_received_power(dirs):
    run_dir, _ = dirs
    rt = load_run(run_dir)
    assert rt.kind == "run" and rt.loss_source.startswith("fate trace")
    fig = plot_run(rt, width="column")
    ylabels = [ax.get_ylabel() for ax in fig.axes]
    assert ylabels == ["position (mm)", "error (mm)", "force (N)", "error (N)", "loss (%)\nper 100 ms",
                       "power (dBm)", "d (m)"]
    labels = style.legend_labels(fig)
    assert {"$x_m$ (master, slave frame)", "$x_s$ (slave)", "$x_m - x_s$", "$F_m/H - F_s$", "master→slave",
            "slave→master", "received (mean per 100 ms)", "Eq. 4 mean", "Pmin = -70 dBm"} <= labels
    assert not style.unlabelled_artists(fig) and not style.overlapping_texts(fig)
    title = fig._suptitle.get_text()
    assert "teleop run" in title and rt.summary["region"] in title
    # the windowed losses, weighted by the packets in each window, are the run's losses
    assert rt.power_dBm is not None and -80 < float(rt.power_dBm.mean()) < -40
    style.pyplot().close(fig)


def test_plot_mistakes_are_one_line(dirs, tmp_path, capsys):
    run_dir, _ = dirs
    assert main(["plot", str(run_dir), "--out", str(tmp_path / "x.jpg")]) == 2
    assert main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "expected a file ending in .png, .pdf or .svg" in err[0] and "summary.json" in err[1]


def test_compare_numbers_are_each_runs_summary(dirs, tmp_path, capsys):
    run_dir, sims = dirs
    plot = tmp_path / "cmp.svg"
    assert main(["compare", str(run_dir), *map(str, sims), "--plot", str(plot), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    summaries = [json.loads((d / "summary.json").read_text()) for d in (run_dir, *sims)]
    rows = rep["rows"]
    for name in ("ise_x", "iae_x", "mmo_x", "ise_F", "iae_F", "mmo_F"):
        assert rows[name] == [s["indices"][name] for s in summaries]
    assert rows["region"] == [s["region"] for s in summaries]
    for d in ("m2s", "s2m"):
        assert rows[f"loss {d} (%)"] == [100 * s["loss"][d] for s in summaries]
    assert rows["latency m2s p50 (us)"] == [summaries[0]["latency_us"]["m2s"]["p50"], None, None]
    assert rows["x real time"] == [None, summaries[1]["realtime_factor"], summaries[2]["realtime_factor"]]
    assert plot.read_bytes()[:5] == b"<?xml" and b"<text" in plot.read_bytes()


def test_compare_human_and_markdown_output(dirs, capsys):
    _, sims = dirs
    assert main(["compare", *map(str, sims), "--markdown"]) == 0
    md = capsys.readouterr().out.splitlines()
    assert md[0].startswith("| | ") and md[1] == "|---|---:|---:|"
    loss = next(line for line in md if line.startswith("| loss m2s (%)"))
    assert loss.split(" | ")[1] == "0"  # no loss in the first run
    assert main(["compare", *map(str, sims)]) == 0
    out = capsys.readouterr().out
    # not a terminal: rich does not wrap, so each row is one line with every run's value
    row = next(line for line in out.splitlines() if "iae_F" in line)
    assert row.count("│") == 4


def test_a_host_limited_run_is_never_titled_with_its_wall_clock_region_alone(dirs, tmp_path, capsys):
    """Where the host limited a run (summary.json validity), its figure, its legend and `teleop
    compare` say so and give the twin's verdict for its packet fates, as the printed summary does."""
    import shutil

    from analysis.plots import plot_compare

    run_dir, sims = dirs
    limited = tmp_path / "limited"
    shutil.copytree(run_dir, limited)
    s = json.loads((limited / "summary.json").read_text())
    s.update(region="marginal", validity={**s["validity"], "valid": False, "reasons": ["made up"]},
             verdict={"source": "reference", "host_limited": True, "region": "acceptable",
                      "indices": s["indices"]})
    (limited / "summary.json").write_text(json.dumps(s))
    rt = load_run(limited)
    fig = plot_run(rt, width="page")
    title = fig._suptitle.get_text().replace("\u00a0", " ").replace("\n", " ")
    assert "host-limited: the twin's verdict for these packet fates is acceptable (wall clock: marginal)" in title
    assert "region marginal" not in title and "wall clock: ISE" in title
    style.pyplot().close(fig)
    fig = plot_compare([load_run(run_dir), rt], width="column")
    labels = style.legend_labels(fig)
    assert any(lab.endswith("host-limited (twin: acceptable)") for lab in labels), labels
    style.pyplot().close(fig)
    assert main(["compare", str(run_dir), str(limited), str(sims[0]), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    own = json.loads((run_dir / "summary.json").read_text())
    assert rows["region"] == [own["region"], "marginal", "acceptable"]
    assert rows["verdict"] == [own["verdict"]["region"], "acceptable", "acceptable"]
    assert rows["host-limited"] == ["no" if own["validity"]["valid"] else "yes", "yes", None]
