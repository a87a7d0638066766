"""Traces written as the run goes: rows buffered in memory and flushed to CSV every few hundred ms.

A run that is killed loses at most one flush interval, and every flushed file is valid CSV (rows
are written whole, then flushed), so a SIGTERM'd run's traces stay parseable.
"""

from __future__ import annotations

from pathlib import Path


class CsvRecorder:
    def __init__(self, path: Path, columns: tuple[str, ...], fmt: str = "%.9g", row_fmt: str | None = None) -> None:
        """``fmt`` formats every column; ``row_fmt`` (a whole line, e.g. with a ``%s`` column) overrides it."""
        self.path = path
        self.columns = columns
        self._fmt = row_fmt if row_fmt is not None else ",".join([fmt] * len(columns)) + "\n"
        self._rows: list[tuple] = []
        self._fh = path.open("w", buffering=1 << 16)
        self._fh.write(",".join(columns) + "\n")
        self._fh.flush()
        self.rows_written = 0

    def append(self, row: tuple) -> None:
        self._rows.append(row)

    def extend(self, rows: list[tuple]) -> None:
        self._rows.extend(rows)

    def flush(self) -> None:
        if self._rows:
            fmt = self._fmt
            self._fh.write("".join(fmt % r for r in self._rows))
            self.rows_written += len(self._rows)
            self._rows.clear()
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self.flush()
            self._fh.close()
