"""The terminal dashboard of ``teleop run`` rendered from a made-up sequence of status batches."""

from __future__ import annotations

import io
import re

import pytest
from rich.console import Console

from teleop.dashboard import BARS, Dashboard, fmt, sparkline
from teleop.live import RunView
from testbed.indices import Thresholds

DURATION = 10.0
RATE = 1000.0


def fake_stats(t_end: float = DURATION + 0.3, step: float = 0.1):
    """Batches as the orchestrator hands them: one role's line is new in each call. The traffic
    stops at DURATION; the last lines come during the drain after it."""
    stats: dict[str, dict] = {}
    t = step
    k = 0
    while t <= t_end + 1e-9:
        off = round(RATE * min(t, DURATION))
        lost = int(0.15 * off)
        x = 0.3 + 0.1 * (k % 7) / 7
        stats["master"] = {"t_s": t, "xm_m": -1e-7 if k == 0 else x, "fm_N": -1e-5 if k == 0 else 0.0,
                           "xs_rx_m": -1e-7 if k == 0 else x - 0.001 * (k % 3),
                           "fs_rx_N": 2.0 * (k % 5), "running": {"ise_x": 70.0, "iae_x": 2.0, "mmo_x": 0.36,
                                                                 "ise_F": 3.0, "iae_F": 4.0, "mmo_F": 0.0},
                           "host": {"ticks": off, "late_ticks": 41, "received": off - lost, "host_late": 3,
                                    "waits": 7, "send_error_p99_us": 1114.0, "send_error_max_us": 4283.0}}
        yield stats
        stats["slave"] = {"t_s": t, "xs_m": x, "fs_N": 2.0 * (k % 5), "u_V": -0.0001, "xm_rx_m": x,
                          "host": {"ticks": off, "late_ticks": 52, "received": off - lost, "host_late": 2,
                                   "waits": 5, "send_error_p99_us": 1280.0, "send_error_max_us": 3952.0}}
        yield stats
        stats["netem"] = {"t_s": t, **{d: {"offered": off, "delivered": off - lost, "lost": lost, "in_flight": 0,
                                           "delay_p50_us": 12.0} for d in ("m2s", "s2m")},
                          "radio": {"d_m": 120.0, "mean_dBm": -66.09, "rx_dBm": -64.5},
                          "release_error_us": {"p99": 62.2, "max": 331.8}}
        yield stats
        # fresh dicts, as json.loads makes them for every line
        stats = {r: dict(v) for r, v in stats.items()}
        t += step
        k += 1


def render(width: int) -> tuple[Dashboard, str]:
    console = Console(record=True, width=width, color_system=None, file=io.StringIO())
    dash = Dashboard(DURATION, Thresholds(), H=1e-3, console=console)
    for batch in fake_stats():
        dash.view.update(batch)
    console.print(dash.render())
    return dash, console.export_text()


@pytest.mark.parametrize("width", [80, 160])
def test_dashboard_shows_traces_timing_mmo_and_how_to_stop(width):
    dash, text = render(width)
    lines = text.splitlines()
    assert "Ctrl-C to stop" in text
    assert max(len(ln) for ln in lines) <= width
    # MMO in the running indices, with its value
    assert "mmo_x" in text and "mmo_F" in text and "0.36" in text
    # ise_x 70 is between Table III's 60 and 80: marginal, and said so
    assert "region so far: marginal" in text
    # timing health before the end: late ticks, send error, host-late packets, the relay's lateness
    assert "late" in text and "41" in text and "52" in text
    assert "3 of 8500" in text and "2 of 8500" in text, text
    assert "release error p99 62 us" in text
    # the channel's state
    assert "d 120.0 m" in text and "-66.1 dBm" in text
    # no negative zero anywhere (x_m = -1e-7 m, F_m = -1e-5 N, u = -1e-4 V)
    assert re.search(r"-0(\.0+)?(?![.\d])", text) is None, text
    # sparklines of both errors and both losses
    spark_lines = [ln for ln in lines if any(b in ln for b in BARS)]
    for label in ("e_x", "e_F", "loss m2s", "loss s2m"):
        assert any(label in ln for ln in spark_lines), label


def test_dashboard_rate_and_delay_hold_at_the_end_of_the_run():
    """The last lines come after the traffic stopped: the rate over the last window is still the
    run's (not 1000 * 0.7 / 1.0 = 700 /s, the old "664"), and the delay p50 is still shown."""
    dash, text = render(160)
    assert all(abs(dash.view.dirs[d].rate_per_s - RATE) < 1e-6 for d in ("m2s", "s2m"))
    rows = [ln.split() for ln in text.splitlines() if re.match(r"\s*(m2s|s2m)\s+\d", ln)]
    assert len(rows) == 2, text
    for row in rows:  # dir, rate, offered, delivered, lost, loss %, in flight, delay p50
        assert row[1] == "1000" and row[2] == "10000" and row[5] == "15.0" and row[7] == "12", row


def test_dashboard_uses_the_terminals_width():
    _, narrow = render(80)
    _, wide = render(160)

    def longest_spark(text: str) -> int:
        return max(sum(ch in BARS for ch in ln) for ln in text.splitlines())

    # the traces take the room they are given (beside the tables at 160 columns, full width at 80)
    assert longest_spark(narrow) >= 40
    assert max(len(ln.rstrip()) for ln in wide.splitlines()) > 140
    # side by side at 160: the trace lines share their row with the tables
    assert any("e_x = xm" in ln and ln.split("e_x = xm")[0].strip() for ln in wide.splitlines())
    assert not any("e_x = xm" in ln and ln.split("e_x = xm")[0].strip() for ln in narrow.splitlines())


def test_fmt_has_no_negative_zero_and_sparkline_scales():
    assert fmt(-0.0001) == "0.00" and fmt(-0.004, 2) == "0.00" and fmt(-0.006, 2) == "-0.01"
    assert fmt(None) == "-"
    assert sparkline([0, 50, 100], 3, 0, 100) == BARS[0] + BARS[4] + BARS[-1]
    assert sparkline(range(100), 10) == sparkline(range(90, 100), 10)  # the last width values
    assert sparkline([], 10) == ""


def test_run_view_loss_window_and_errors():
    v = RunView(DURATION, H=1e-3)
    v.update({"master": {"t_s": 0.25, "xm_m": 0.3, "fm_N": 0.002, "xs_rx_m": 0.299, "fs_rx_N": 1.5}})
    assert v.ex_mm[-1] == pytest.approx(1.0) and v.eF_N[-1] == pytest.approx(0.5)
    v.update({"netem": {"t_s": 0.25, "m2s": {"offered": 250, "lost": 25}, "s2m": {"offered": 250, "lost": 0}}})
    v.update({"netem": {"t_s": 0.5, "m2s": {"offered": 500, "lost": 125}, "s2m": {"offered": 500, "lost": 50}}})
    assert v.dirs["m2s"].loss_window == pytest.approx(0.4) and v.dirs["s2m"].loss_window == pytest.approx(0.2)
    assert v.dirs["m2s"].rate_per_s == pytest.approx(1000.0)


def test_running_indices_are_the_indices_of_the_masters_view_read_as_the_trace_is_written(tmp_path):
    """testbed/running.py: the dashboard's running indices are testbed/indices.py's definition on
    the master's view (x_m against the x_s* it holds, F_m/H against F_s*), read from the trace's
    blocks a flush at a time -- whatever the cut, and a row half written is left for the next read."""
    import numpy as np

    from common.records import BlockRecorder, block_path
    from master.core import MASTER_TRACE_COLUMNS
    from testbed.indices import IndexParams, compute_indices
    from testbed.running import RunningIndices

    rng = np.random.default_rng(3)
    t = np.arange(3000) * 1e-3
    xm = 0.3 + 0.05 * np.sin(2 * np.pi * 0.7 * t)
    xm[800:900] = xm[800]  # a hold: the direction is kept through the deadband
    xs = xm - 0.002 * np.sin(2 * np.pi * 3.1 * t) + 1e-4 * rng.standard_normal(t.size)
    fs = 800.0 + 400.0 * np.sin(2 * np.pi * 0.5 * t)
    fm = 1e-3 * fs + 1.5 * (xm - xs)
    xs[:40] = np.nan  # nothing received yet: not part of the view
    rows = np.zeros((t.size, len(MASTER_TRACE_COLUMNS)))
    for name, v in (("t_s", t), ("xm_m", xm), ("fm_N", fm), ("xs_rx_m", xs), ("fs_rx_N", fs)):
        rows[:, MASTER_TRACE_COLUMNS.index(name)] = v
    params = IndexParams()
    view = RunningIndices(tmp_path / "master.csv", 1e-3, params)
    assert view.update() is None  # nothing written yet
    rec = BlockRecorder(tmp_path / "master.csv", MASTER_TRACE_COLUMNS)
    for lo, hi in ((0, 1), (1, 64), (64, 850), (850, 3000)):
        rec.append_rows(rows[lo:hi])
        rec.flush()
        if hi == 850:
            with block_path(tmp_path / "master.csv").open("ab") as fh:
                fh.write(rows[850, :3].tobytes())  # a row the next flush completes
            got = view.update()
            with block_path(tmp_path / "master.csv").open("r+b") as fh:
                fh.truncate(fh.seek(0, 2) - 24)
        else:
            got = view.update()
    rec.close()
    ok = ~np.isnan(xs)
    want = compute_indices(t[ok], xm[ok], xs[ok], fm[ok], fs[ok], 1e-3, params).as_dict()
    assert got is not None and got.keys() == want.keys()
    for name, v in want.items():
        assert got[name] == pytest.approx(v, rel=1e-9, abs=1e-12), name
    assert want["mmo_x"] > 1.0  # mm: the overshoot is in it


@pytest.mark.parametrize("width", [80, 160])
def test_a_schedule_behind_the_clock_is_said_live(width):
    """A host that cannot carry the rate: the slave's schedule is 3.2 s behind. The dashboard and
    the plain status line say so while the run goes on, not only the summary at its end."""
    from testbed.realtime import _plain_status

    console = Console(record=True, width=width, color_system=None, file=io.StringIO())
    dash = Dashboard(DURATION, Thresholds(), H=1e-3, console=console)
    batch: dict = {}
    for batch in fake_stats(t_end=5.0):
        if "slave" in batch:
            batch["slave"]["host"]["behind_s"] = 3.2
        dash.view.update(batch)
    console.print(dash.render())
    text = " ".join(console.export_text().split())
    assert "3.2 s behind the clock: this host cannot carry the rate in real time" in text
    assert "3.2 s behind the clock" in _plain_status(batch, DURATION)
    batch["master"]["fm_N"] = -1e-5
    assert "F_m  0.00 N" in _plain_status(batch, DURATION)  # no negative zero
    batch["slave"]["host"]["behind_s"] = 0.02  # a stall's worth: not said
    dash.view.update({r: dict(v) for r, v in batch.items()})
    assert "behind" not in dash.view.verdict()[1] and "behind" not in _plain_status(batch, DURATION)


@pytest.mark.parametrize("role", ["slave", "master"])
def test_an_external_role_shows_what_is_known_of_it_not_placeholders(role):
    """An external role sends no status line: its stand-in (testbed/external_session.py) made the
    dashboard show "nan" signals and a timing row of zeros, and with an external master an elapsed
    time stuck at 0 (issue 27). Now its values as the peer received them, its datagrams both ways
    as the netem saw them, and "external" where nothing is known."""
    from testbed.external_session import _external_stats
    from testbed.scenario import load_scenario

    stand_in = _external_stats(load_scenario("S3", [f"realtime.external={role}"]))[role]
    console = Console(record=True, width=120, color_system=None, file=io.StringIO())
    dash = Dashboard(DURATION, Thresholds(), H=1e-3, console=console)
    for batch in fake_stats(t_end=4.0):
        dash.view.update({**batch, role: stand_in})
    console.print(dash.render())
    text = console.export_text()
    assert "nan" not in text.lower(), text
    flat = " ".join(text.split())  # the note wraps in its column
    assert f"{role}: external -- the netem took 4000 datagrams from it and released 3400 to it" in flat, text
    assert "elapsed   4.0 s" in text  # the clock of the testbed's own role
    assert not [ln for ln in text.splitlines() if ln.strip().startswith(f"{role} ") and " 0 of 0" in ln]
    rx = "x_s" if role == "slave" else "x_m"
    assert " rx" in text, (rx, text)


def test_the_foxglove_final_verdict_of_a_run_whose_external_peer_went_silent_is_none():
    """Not the wall-clock region over the part both sides ran, as if it were the run's verdict."""
    from teleop.live import FoxglovePublisher

    logged: list[dict] = []
    pub = FoxglovePublisher.__new__(FoxglovePublisher)  # no server: the messages are caught below
    pub.view = RunView(DURATION, 1e-3)
    pub._epoch_ns = 0
    pub.channels = {"/verdict": type("Ch", (), {"log": lambda self, msg, log_time: logged.append(msg)})()}
    silent = {"role": "slave", "external": True, "from_s": 2.5, "last_seq": 2499}
    pub.final({"region": "acceptable", "indices": {}, "ran_s": 2.5, "peer_silent": silent,
               "verdict": {"source": "none", "host_limited": False, "peer_silent": silent, "region": None,
                           "indices": None}})
    assert logged[-1]["region"] == "none" and "external slave went silent at 2.50 s" in logged[-1]["why"]
