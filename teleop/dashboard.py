"""The live terminal dashboard of ``teleop run`` (rich), fed by the processes' STAT lines.

What it shows comes from teleop/live.py `RunView` (shared with the Foxglove view): the channel per
direction, the signals, sparklines of the errors and of the loss per direction over the run, the
running indices (MMO included) and the host's timing health. It fills the terminal's width: at 120
columns and more the tables and the traces sit side by side.

The running region is the master's view. Once more of a side's packets than
``testbed.summary.HOST_LATE_MAX_SHARE`` have missed the tick that should have used them (the host
ran a process late), it says "host-limited" instead: the run's verdict will then be the twin's for
these packet fates, computed when the run ends (testbed/summary.py).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from rich import box
from rich.console import Console, ConsoleOptions, Group, RenderableType, RenderResult
from rich.live import Live
from rich.table import Table
from rich.text import Text

from teleop.live import DIRECTIONS, RunView
from testbed.indices import INDEX_NAMES, Thresholds

_BOX = box.SIMPLE_HEAD  # a header rule only: the whole view fits a 24-line terminal at 80 columns
WIDE = 120  # columns from which the traces go beside the tables
BARS = "▁▂▃▄▅▆▇█"
_UNITS = {"ise_x": "mm²s", "iae_x": "mm·s", "mmo_x": "mm", "ise_F": "N²s", "iae_F": "N·s", "mmo_F": "N"}


def fmt(v: float | None, digits: int = 2, missing: str = "-") -> str:
    """Fixed-point without a sign on zero: a value that rounds to 0 is "0.00", never "-0.00"."""
    if v is None:
        return missing
    s = f"{v:.{digits}f}"
    return s.lstrip("-") if float(s) == 0 else s


def fmt_g(v: float | None, missing: str = "-") -> str:
    if v is None:
        return missing
    s = f"{v:.3g}"
    return s.lstrip("-") if float(s) == 0 else s


def sparkline(values: Iterable[float], width: int, lo: float | None = None, hi: float | None = None) -> str:
    """The last ``width`` values as block characters, scaled to [lo, hi] (default: their range)."""
    vals = list(values)[-width:] if width > 0 else []
    if not vals:
        return ""
    lo = min(vals) if lo is None else lo
    hi = max(vals) if hi is None else hi
    span = hi - lo
    if span <= 0:
        return BARS[0] * len(vals)
    top = len(BARS) - 1
    return "".join(BARS[min(top, max(0, round((v - lo) / span * top)))] for v in vals)


class Spark:
    """A labelled sparkline that takes the width it is given (the terminal's, or its column's)."""

    def __init__(self, label: str, values: Iterable[float], unit: str, lo: float | None = None,
                 hi: float | None = None, style: str = "cyan") -> None:
        self.label, self.values, self.unit = label, list(values), unit
        self.lo, self.hi, self.style = lo, hi, style

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        vals = self.values
        last = fmt_g(vals[-1]) if vals else "-"
        rng = (f"[{fmt_g(min(vals))} .. {fmt_g(max(vals))}]" if vals else "")
        head = f"{self.label:<14}"
        tail = f" {last:>7} {self.unit}  {rng}"
        width = max(0, options.max_width - len(head) - len(tail))
        line = Text(head, style="bold")
        line.append(sparkline(vals, width, self.lo, self.hi).ljust(width), style=self.style)
        line.append(tail)
        yield line


class Dashboard:
    def __init__(self, duration_s: float = 0.0, thresholds: Thresholds | None = None, H: float = 1.0,
                 console: Console | None = None) -> None:
        self.duration_s = duration_s
        self.th = thresholds or Thresholds()
        self.view = RunView(duration_s, H, self.th)
        self.live = Live(Text("starting... (Ctrl-C to stop)"), refresh_per_second=4, transient=False,
                         console=console)

    def start(self) -> None:
        self.live.start()

    def stop(self) -> None:
        self.live.stop()

    def update(self, stats: dict[str, dict[str, Any]]) -> None:
        self.view.update(stats)
        if len(self.view.stats) >= 3:
            self.live.update(self.render())

    def render(self) -> RenderableType:
        v = self.view
        m, s, n = (v.stats.get(r, {}) for r in ("master", "slave", "netem"))
        t = v.t_s
        head = Text(f"teleop run   elapsed {t:5.1f} s   remaining {max(0.0, self.duration_s - t):5.1f} s   ",
                    style="bold")
        head.append("Ctrl-C to stop", style="dim")

        net = Table(title="channel", expand=True, box=_BOX, show_edge=False)
        for col in ("dir", "rate /s", "offered", "delivered", "lost", "loss %", "in flight", "delay us"):
            net.add_column(col, justify="right")
        for d in DIRECTIONS:
            x = n.get(d, {})
            off, lost = x.get("offered", 0), x.get("lost", 0)
            net.add_row(d, fmt(v.dirs[d].rate_per_s, 0), str(off), str(x.get("delivered", 0)), str(lost),
                        fmt(100 * lost / off, 1) if off else "-", str(x.get("in_flight", "-")),
                        fmt(x.get("delay_p50_us"), 0))
        radio = n.get("radio", {})
        chan = Text("radio: ")
        chan.append(f"d {fmt(radio.get('d_m'), 1)} m   mean Pr {fmt(radio.get('mean_dBm'), 1)} dBm   "
                    f"last drawn Pr {fmt(radio.get('rx_dBm'), 1)} dBm" if radio else "none in this model")

        sig = Table(title="signals", expand=True, box=_BOX, show_edge=False)
        for col in ("x_m mm", "x_s mm", "F_m N", "F_s N", "F_s N at m", "u V"):
            sig.add_column(col, justify="right")
        ext = v.external()
        if ext is None:
            sig.add_row(fmt(m.get("xm_m", 0.0) * 1e3), fmt(s.get("xs_m", 0.0) * 1e3), fmt(m.get("fm_N"), 3),
                        fmt(s.get("fs_N"), 1), fmt(m.get("fs_rx_N"), 1), fmt(s.get("u_V"), 2))
        elif ext["role"] == "slave":  # its values as the master received them; what it keeps to itself, said so
            xs = ext["rx"]["xs_m"]
            sig.add_row(fmt(m.get("xm_m", 0.0) * 1e3), f"{fmt(None if xs is None else xs * 1e3)} rx",
                        fmt(m.get("fm_N"), 3), f"{fmt(ext['rx']['fs_N'], 1)} rx", fmt(m.get("fs_rx_N"), 1), "external")
        else:  # an external master: its force is rendered from the records after the run
            xm = ext["rx"]["xm_m"]
            sig.add_row(f"{fmt(None if xm is None else xm * 1e3)} rx", fmt(s.get("xs_m", 0.0) * 1e3), "external",
                        fmt(s.get("fs_N"), 1), "external", fmt(s.get("u_V"), 2))

        running = v.running()
        idx = Table(title="running indices (master's view; integrals per 10 s)", expand=True, box=_BOX, show_edge=False)
        for name in INDEX_NAMES:
            idx.add_column(f"{name} {_UNITS[name]}", justify="right")
        cells = []
        for name in INDEX_NAMES:
            val = running.get(name)
            lo, hi = self.th.for_index(name)
            style = "" if val is None or val <= lo else ("yellow" if val <= hi else "red")
            cells.append(Text(fmt_g(val), style=style))
        idx.add_row(*cells)
        region, why = v.verdict()
        style = {"acceptable": "green", "marginal": "yellow", "unacceptable": "red"}.get(region, "bold yellow")
        verdict = Text("region so far: ")
        verdict.append(region, style=style)
        verdict.append(f"  ({why})", style="dim")

        traces = Group(
            Text("traces over the run", style="bold"),
            Spark("e_x = xm-xs", v.ex_mm, "mm"),
            Spark("e_F = Fm/H-Fs", v.eF_N, "N"),
            Spark("loss m2s", [100 * x for x in v.dirs["m2s"].history], "%", 0.0, 100.0, "magenta"),
            Spark("loss s2m", [100 * x for x in v.dirs["s2m"].history], "%", 0.0, 100.0, "magenta"),
        )
        health = self._health(v, n)
        left = Group(net, chan, sig, idx)
        width = self.live.console.width
        if width >= WIDE:
            grid = Table.grid(expand=True, padding=(0, 2))
            grid.add_column(ratio=3)
            grid.add_column(ratio=2)
            grid.add_row(left, Group(traces, Text(""), health))
            return Group(head, grid, verdict)
        return Group(head, left, traces, health, verdict)

    def _health(self, v: RunView, n: dict[str, Any]) -> RenderableType:
        tbl = Table(title="timing health", expand=True, box=_BOX, show_edge=False)
        # late: ticks a period late; send p99: how late the sends were; host-late: packets that missed
        # their tick; waits: ticks that waited for a packet's fate (conservative sync)
        for col in ("process", "ticks", "late", "send p99 us", "host-late", "waits"):
            tbl.add_column(col, justify="right")
        for role, h in v.hosts().items():
            tbl.add_row(role, str(h.get("ticks", 0)), str(h.get("late_ticks", 0)), fmt(h.get("send_error_p99_us"), 0),
                        f"{h.get('host_late', 0)} of {h.get('received', 0)}", str(h.get("waits", 0)))
        rel = n.get("release_error_us", {})
        release = f"netem release error p99 {fmt(rel.get('p99'), 0)} us, max {fmt(rel.get('max'), 0)} us"
        lines: list[Any] = [tbl, Text(release, style="dim")]
        ext = v.external()
        if ext is not None:  # no status line of its own: what the netem saw of it ("rx": as the peer received it)
            lines.append(Text(f"{ext['role']}: external -- the netem took {ext['sent'] or 0} datagrams from it and "
                              f"released {ext['received'] or 0} to it; its values marked rx are as the "
                              f"{'master' if ext['role'] == 'slave' else 'slave'} received them; its own timing is "
                              "not visible", style="dim"))
        return Group(*lines)
