"""Traces on disk, CSV with units in the column names (t_s, xm_m, fs_N, ...).

`BlockRecorder` is what the real-time processes write as the run goes: rows kept as float64 and
written in binary blocks at each flush (``<name>.csv.f8``), then turned into the CSV once, when the
process ends (`BlockRecorder.to_csv`). Formatting a row as text costs ~1 us; at 5 kHz that was
~1 ms of every 0.1 s flush of the netem (SCHED_FIFO, on the vCPU the master and the slave share)
and made the ticks after it late (docs/realtime.md, "Housekeeping"). A block costs ~0.02 us a
value. A process that dies leaves its blocks: whole rows up to its last flush. The orchestrator
turns them into CSV (`settle_blocks`) before the summary, and `read_columns_csv` does the same for
a trace that only has its blocks, so every reader still sees CSV with the same digits.

`CsvRecorder` writes CSV directly, for the traces with text columns (the bridge's) and the
offline tools; rows formatted ``BATCH`` (16) at a time, one format call per batch.
"""

from __future__ import annotations

import codecs
import csv
import itertools
import json
import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path, PurePath
from typing import IO

import numpy as np

from common.errors import InputFileError


class _Recorder:
    """What both recorders share: rows appended on the hot path, turned ``BATCH`` at a time into
    one piece each (``_piece``: text or bytes), the pieces written at each ``flush``; a killed run
    keeps every row up to its last flush."""

    BATCH = 16

    def __init__(self, fh: IO, header: str | bytes) -> None:
        self._rows: list[tuple] = []  # appended, not yet made into a piece
        self._pieces: list = []  # made, not yet written
        self._fh = fh
        self._fh.write(header)
        self._fh.flush()

    def _piece(self, rows: list[tuple] | np.ndarray) -> str | bytes:
        raise NotImplementedError

    def append(self, row: tuple) -> None:
        rows = self._rows
        rows.append(row)
        if len(rows) >= self.BATCH:
            self._batch()

    def append_rows(self, rows: np.ndarray) -> None:
        """Many numeric rows at once (one per line of ``rows``), made into one piece."""
        self._batch()
        if len(rows):
            self._pieces.append(self._piece(rows))

    def _batch(self) -> None:
        rows = self._rows
        if rows:
            self._pieces.append(self._piece(rows))
            rows.clear()

    def flush(self) -> None:
        self._batch()
        if self._pieces:
            self._fh.write(self._pieces[0][:0].join(self._pieces))
            self._pieces.clear()
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self.flush()
            self._fh.close()


class CsvRecorder(_Recorder):
    """A CSV trace written as the run goes, formatted a batch at a time (``BATCH`` rows, one format
    call: about half of what one row at a time costs right after a wake-up, docs/realtime.md); the
    file always parses."""

    def __init__(self, path: Path, columns: tuple[str, ...], fmt: str = "%.9g", row_fmt: str | None = None) -> None:
        """``fmt`` formats every column; ``row_fmt`` (a whole line, e.g. with a ``%s`` column) overrides it."""
        self.path = path
        self.columns = columns
        self._fmt = row_fmt if row_fmt is not None else ",".join([fmt] * len(columns)) + "\n"
        super().__init__(path.open("w", buffering=1 << 16), ",".join(columns) + "\n")

    def _piece(self, rows: list[tuple] | np.ndarray) -> str:
        values = rows.ravel().tolist() if isinstance(rows, np.ndarray) else itertools.chain.from_iterable(rows)
        return (self._fmt * len(rows)) % tuple(values)


BLOCK_SUFFIX = ".f8"  # master.csv is written as master.csv.f8 during the run
_CSV_CHUNK = 8192  # rows formatted per call when blocks become CSV


def block_path(csv_path: Path) -> Path:
    return csv_path.with_name(csv_path.name + BLOCK_SUFFIX)


class BlockRecorder(_Recorder):
    """A numeric trace written as the run goes, in binary (see the module docstring): rows packed
    ``BATCH`` at a time as float64, written at each ``flush``; ``to_csv`` at the end writes ``path``
    with ``fmt`` for every column (the digits `CsvRecorder` writes) and removes the blocks."""

    # Rows packed per call, and the ticks a master or a slave gathers its rows for
    # (common/rt/periodic.py): the fixed cost of a call is most of it (S3 at 5 kHz, thread CPU of
    # the master's row taking: ~60 us every 16 ticks, ~90 us every 64, ~120-150 us every 256).
    BATCH = 64

    def __init__(self, path: Path, columns: tuple[str, ...], fmt: str = "%.9g",
                 labels: dict[str, tuple[str, ...]] | None = None) -> None:
        """``labels``: a text column's words, the column holding each row's word's index."""
        self.path = path
        self.columns = columns
        self.blocks = block_path(path)
        # The header says what the blocks are: a reader of a dead process's file needs nothing else.
        head = {"columns": list(columns), "fmt": fmt, "labels": {k: list(v) for k, v in (labels or {}).items()}}
        super().__init__(self.blocks.open("wb"), json.dumps(head).encode() + b"\n")

    def _piece(self, rows: list[tuple] | np.ndarray) -> bytes:
        return np.asarray(rows, dtype=np.float64).tobytes()

    def to_csv(self) -> Path:
        """The trace as CSV (after the run: this formats every row), the blocks removed."""
        self.close()
        blocks_to_csv(self.blocks)
        return self.path


def read_blocks(blocks: Path) -> tuple[list[str], str, np.ndarray]:
    """A block file's columns, format and rows (a partial last row, from a process killed while
    writing, left out)."""
    tail = BlockTail(blocks)
    rows = tail.read_new()
    assert rows is not None and tail.head is not None, blocks
    return tail.head["columns"], tail.head["fmt"], rows


class BlockTail:
    """A block file read as it grows: ``read_new()`` gives the whole rows written since the last
    call (None while the file or its header is not there yet); ``head`` its header once read."""

    def __init__(self, blocks: Path) -> None:
        self.blocks = blocks
        self.head: dict | None = None
        self._at = 0  # where the next row starts

    def read_new(self) -> np.ndarray | None:
        try:
            with self.blocks.open("rb") as fh:
                if self.head is None:
                    line = fh.readline()
                    if not line.endswith(b"\n"):
                        return None
                    self.head = json.loads(line)
                    self._at = len(line)
                fh.seek(self._at)
                data = fh.read()
        except OSError:
            return None  # not written yet, or gone (its process wrote the CSV)
        width = len(self.head["columns"])
        n = len(data) // (8 * width)  # whole rows only: the rest is still being written
        self._at += n * 8 * width
        return np.frombuffer(data[:n * 8 * width], np.float64).reshape(n, width)


def blocks_to_csv(blocks: Path, keep: bool = False) -> Path:
    """Write the CSV a block file stands for (beside it, ``.f8`` dropped); remove the blocks
    unless ``keep`` (a reader's, while the writer may still run)."""
    tail = BlockTail(blocks)
    rows = tail.read_new()
    assert rows is not None and tail.head is not None, blocks
    columns, fmt, labels = tail.head["columns"], tail.head["fmt"], tail.head.get("labels", {})
    out = blocks.with_name(blocks.name[:-len(BLOCK_SUFFIX)])
    tmp = out.with_name(out.name + ".tmp")
    words = {columns.index(c): w for c, w in labels.items()}
    row_fmt = ",".join("%s" if i in words else fmt for i in range(len(columns))) + "\n"
    csv_out = CsvRecorder(tmp, tuple(columns), row_fmt=row_fmt)  # the digits a CSV recorder writes, by its own code
    for i in range(0, len(rows), _CSV_CHUNK):
        chunk = rows[i:i + _CSV_CHUNK]
        if words:  # a text column: each row's word
            listed = chunk.tolist()
            for r in listed:
                for j, w in words.items():
                    r[j] = w[int(r[j])]
            csv_out.append_rows(listed)
        else:
            csv_out.append_rows(chunk)
        csv_out.flush()
    csv_out.close()
    os.replace(tmp, out)
    if not keep:
        blocks.unlink()
    return out


def settle_blocks(run_dir: Path) -> list[Path]:
    """Every trace a process left as blocks (it died before writing its CSV), as CSV."""
    return [blocks_to_csv(b) for b in sorted(run_dir.glob(f"*.csv{BLOCK_SUFFIX}"))]


def write_columns_csv(path: Path, cols: dict[str, np.ndarray], fmt: str = "%.9g") -> None:
    """A whole trace at once (the twin's): one column per key."""
    names = list(cols)
    arr = np.column_stack([np.asarray(cols[n], dtype=float) for n in names]) if names else np.zeros((0, 0))
    with path.open("w", newline="") as fh:
        fh.write(",".join(names) + "\n")
        np.savetxt(fh, arr, fmt=fmt, delimiter=",")


def read_columns_csv(path: Path) -> dict[str, np.ndarray]:
    blocks = block_path(path)
    if blocks.exists() and (not path.exists() or path.stat().st_mtime_ns < blocks.stat().st_mtime_ns):
        blocks_to_csv(blocks, keep=True)  # a trace still (or only) in blocks: the CSV it stands for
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
    # the error of a streamed read knows its offset in a chunk only: the line comes from the file
    return not_utf8(path, path.read_bytes()) or InputFileError(f"{path}: not UTF-8 text; expected a CSV file")


def read_user_text(path: Path) -> str:
    """The text of a file the user handed us (a scenario, measurements, a JSON result), UTF-8 with
    or without a byte-order mark; a file that cannot be read, or is not UTF-8, is one
    InputFileError naming the file (and the line of the first byte that is not text)."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputFileError(f"{path}: cannot read ({e.strerror})") from None
    err = not_utf8(path, data)
    if err is not None:
        raise err
    return data.decode("utf-8-sig")


def not_utf8(path: Path, data: bytes) -> InputFileError | None:
    """None for UTF-8 ``data``, else the one-line error: line, column and byte where it stops being
    text (a Latin-1 'é' in one row of an export is the usual case: the line is what to fix)."""
    body = data[len(codecs.BOM_UTF8):] if data.startswith(codecs.BOM_UTF8) else data
    try:
        body.decode("utf-8")
    except UnicodeDecodeError as e:
        line = body.count(b"\n", 0, e.start) + 1
        col = e.start - (body.rfind(b"\n", 0, e.start) + 1) + 1
        return InputFileError(f"{path}: line {line}: not UTF-8 text (byte 0x{body[e.start]:02x} at column {col}); "
                              "save the file as UTF-8")
    return None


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
        data = json.loads(read_user_text(path))
    except ValueError as e:
        raise InputFileError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise InputFileError(f"{path}: expected {what}")
    return data
