"""One table for every benchmark: each measurement next to the baseline measured in the same run.

These machines are shared and noisy, so no benchmark asserts a time; each row says what was
measured, what it is compared with (a baseline measured moments earlier in the same run), the
ratio measured / baseline, and whether the measurement meets the project's target.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Row:
    name: str
    measured: float
    unit: str
    baseline_name: str
    baseline: float
    target: str = ""  # on the measured value, in its unit: ">= 100", "<= 50", "< 1"
    ratio: float | None = None  # measured / baseline unless given
    ok: bool | None = None

    def __post_init__(self) -> None:
        if self.ratio is None and self.baseline:
            self.ratio = self.measured / self.baseline
        if self.ok is None and self.target:
            op, _, num = self.target.partition(" ")
            x = float(num)
            self.ok = {">=": self.measured >= x, "<=": self.measured <= x, "<": self.measured < x}.get(op)


def print_table(rows: list[Row]) -> None:
    from rich.console import Console
    from rich.table import Table

    tab = Table(title="make bench: measured vs same-run baseline")
    for col in ("benchmark", "measured", "baseline", "ratio", "target", ""):
        tab.add_column(col, justify="left" if col in ("benchmark", "") else "right")
    for r in rows:
        tab.add_row(
            r.name, f"{r.measured:.4g} {r.unit}", f"{r.baseline:.4g} ({r.baseline_name})",
            "" if r.ratio is None else f"{r.ratio:.3g}", r.target,
            "" if r.ok is None else ("[green]met[/green]" if r.ok else "[red]missed[/red]"),
        )
    Console().print(tab)
