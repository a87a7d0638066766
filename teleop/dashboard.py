"""The live terminal dashboard of ``teleop run`` (rich), fed by the processes' STAT lines."""

from __future__ import annotations

from typing import Any

from rich.console import Group
from rich.live import Live
from rich.table import Table


class Dashboard:
    def __init__(self) -> None:
        self.live = Live(Table(title="starting..."), refresh_per_second=4, transient=False)
        self._prev: dict[str, tuple[float, int]] = {}

    def start(self) -> None:
        self.live.start()

    def stop(self) -> None:
        self.live.stop()

    def update(self, stats: dict[str, dict[str, Any]]) -> None:
        if len(stats) < 3:
            return
        m, s, n = stats["master"], stats["slave"], stats["netem"]
        tab = Table(title=f"teleop run  t = {m.get('t_s', 0):.1f} s")
        for col in ("direction", "offered", "delivered", "lost", "loss %"):
            tab.add_column(col, justify="right")
        for d in ("m2s", "s2m"):
            x = n.get(d, {})
            off = x.get("offered", 0)
            tab.add_row(d, str(off), str(x.get("delivered", 0)), str(x.get("lost", 0)),
                        f"{100 * x.get('lost', 0) / off:.1f}" if off else "-")
        sig = Table(show_header=True)
        for col in ("x_m mm", "x_s mm", "F_m N", "F_s* N", "u V", "master tx", "slave tx"):
            sig.add_column(col, justify="right")
        sig.add_row(f"{m.get('x_m', 0) * 1e3:.2f}", f"{s.get('x_s', 0) * 1e3:.2f}", f"{m.get('f_m', 0):.3f}",
                    f"{m.get('fs_rx', 0):.1f}", f"{s.get('u', 0):.2f}", str(m.get("sent", 0)), str(s.get("sent", 0)))
        self.live.update(Group(tab, sig))
