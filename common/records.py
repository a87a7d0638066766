"""Traces on disk, CSV with units in the column names (t_s, xm_m, fs_N, ...).

`CsvRecorder` writes them as the run goes: rows formatted a few at a time and flushed to CSV every
few hundred ms.

A run that is killed loses at most one flush interval, and every flushed file is valid CSV (rows
are written whole, then flushed), so a SIGTERM'd run's traces stay parseable.

Rows are formatted ``CsvRecorder.BATCH`` (16) at a time, one format call for the batch, rather
than one by one as they come (~1-3 us each, ~3x that right after a wake-up) or all of a flush at
once: a real-time process then never stops for the milliseconds a flush's worth of 5 kHz rows
takes to format (a dozen ticks a period late each time, measured), and pays about half per row.
(Handing the batches to another thread instead was measured and is worse: that thread holds the
GIL while it formats, and on one vCPU under SCHED_FIFO the hot thread then waits behind it --
one-way latency p90 went from 50 us to ~1 ms.)
"""

from __future__ import annotations

import csv
import itertools
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path, PurePath

import numpy as np

from common.errors import InputFileError


class CsvRecorder:
    """A CSV trace written as the run goes: rows appended on the hot path, formatted a batch at a
    time (``BATCH`` rows, one format call: about half of what one row at a time costs right after
    a wake-up, docs/realtime.md), written at each ``flush``; so a killed run keeps every row up to
    its last flush, and the file always parses."""

    BATCH = 16

    def __init__(self, path: Path, columns: tuple[str, ...], fmt: str = "%.9g", row_fmt: str | None = None) -> None:
        """``fmt`` formats every column; ``row_fmt`` (a whole line, e.g. with a ``%s`` column) overrides it."""
        self.path = path
        self.columns = columns
        self._fmt = row_fmt if row_fmt is not None else ",".join([fmt] * len(columns)) + "\n"
        self._rows: list[tuple] = []  # appended, not yet formatted
        self._lines: list[str] = []  # formatted, not yet written
        self._fh = path.open("w", buffering=1 << 16)
        self._fh.write(",".join(columns) + "\n")
        self._fh.flush()

    def append(self, row: tuple) -> None:
        rows = self._rows
        rows.append(row)
        if len(rows) >= self.BATCH:
            self._format()

    def append_rows(self, rows: np.ndarray) -> None:
        """Many numeric rows at once (one per line of ``rows``), formatted at once."""
        self._format()
        if len(rows):
            self._lines.append((self._fmt * len(rows)) % tuple(rows.ravel().tolist()))

    def _format(self) -> None:
        rows = self._rows
        if rows:
            self._lines.append((self._fmt * len(rows)) % tuple(itertools.chain.from_iterable(rows)))
            rows.clear()

    def flush(self) -> None:
        self._format()
        if self._lines:
            self._fh.write("".join(self._lines))
            self._lines.clear()
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self.flush()
            self._fh.close()


def write_columns_csv(path: Path, cols: dict[str, np.ndarray], fmt: str = "%.9g") -> None:
    """A whole trace at once (the twin's): one column per key."""
    names = list(cols)
    arr = np.column_stack([np.asarray(cols[n], dtype=float) for n in names]) if names else np.zeros((0, 0))
    with path.open("w", newline="") as fh:
        fh.write(",".join(names) + "\n")
        np.savetxt(fh, arr, fmt=fmt, delimiter=",")


def read_columns_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="") as fh:
        header = next(csv.reader(fh))
    with warnings.catch_warnings():  # a header alone is a recording of nothing (a silent direction)
        warnings.filterwarnings("ignore", "loadtxt: input contained no data", UserWarning)
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if not data.size:
        return {n: np.zeros(0) for n in header}
    return {n: data[:, i] for i, n in enumerate(header)}


@contextmanager
def csv_rows(path: Path) -> Iterator[tuple[list[str], Iterator[tuple[int, list[str]]]]]:
    """A CSV the user handed us: ``(header, rows)`` with each row's line number, every problem one
    InputFileError naming the file. Spreadsheets write a byte-order mark (``utf-8-sig`` drops it)
    and, in many locales, semicolons (said so, rather than "no column t_s")."""
    try:
        fh = path.open(newline="", encoding="utf-8-sig")
    except OSError as e:
        raise InputFileError(f"{path}: cannot read ({e.strerror})") from None
    with fh:
        reader = csv.reader(fh)
        try:
            header = [c.strip() for c in next(reader, [])]
            if len(header) == 1 and ";" in header[0]:
                raise InputFileError(f"{path}: the header {header[0]!r} looks semicolon-separated; "
                                     "save it as comma-separated CSV")

            def rows() -> Iterator[tuple[int, list[str]]]:
                try:
                    for row in reader:
                        yield reader.line_num, row
                except UnicodeDecodeError as e:
                    raise _not_text(path, e) from None

            yield header, rows()
        except UnicodeDecodeError as e:
            raise _not_text(path, e) from None


def _not_text(path: Path, e: UnicodeDecodeError) -> InputFileError:
    return InputFileError(f"{path}: not UTF-8 text (byte 0x{e.object[e.start]:02x}); expected a CSV file")


def json_default(o: object) -> object:
    """``json.dump(..., default=json_default)`` for everything the project writes as JSON: numpy
    arrays and scalars as lists and numbers, configuration objects (schedules) as their YAML form,
    paths as strings. Anything else is a bug, and says so."""
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "to_config"):
        return o.to_config()
    if isinstance(o, PurePath):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_json_object(path: Path, what: str = "a JSON object") -> dict:
    """A JSON file the user (or a run) handed us, as a dict; every problem one InputFileError."""
    import json

    try:
        data = json.loads(path.read_text())
    except OSError as e:
        raise InputFileError(f"{path}: cannot read ({e.strerror})") from None
    except ValueError as e:
        raise InputFileError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise InputFileError(f"{path}: expected {what}")
    return data
