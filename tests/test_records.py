"""Traces on disk (common/records.py): binary blocks during a run, the same CSV at its end."""

from __future__ import annotations

import math

import numpy as np

from common.records import BlockRecorder, CsvRecorder, block_path, read_blocks, settle_blocks

COLUMNS = ("t_s", "x_m", "driver")
WORDS = ("script", "device", "hold")


def _rows() -> np.ndarray:
    rng = np.random.default_rng(4)
    rows = np.column_stack((np.arange(300) * 1e-3, rng.standard_normal(300), rng.integers(0, 3, 300)))
    rows[7, 1] = math.nan  # nothing received yet
    return rows


def test_blocks_become_the_csv_a_csv_recorder_writes(tmp_path):
    rows = _rows()[:, :2]
    b = BlockRecorder(tmp_path / "a.csv", COLUMNS[:2])
    for i in range(0, len(rows), 64):  # as a node takes them, a batch at a time, flushed between
        b.append_rows(rows[i:i + 64])
        b.flush()
    b.to_csv()
    c = CsvRecorder(tmp_path / "b.csv", COLUMNS[:2])
    for r in rows.tolist():
        c.append(tuple(r))
    c.close()
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert not block_path(tmp_path / "a.csv").exists()


def test_a_text_column_is_written_as_its_words(tmp_path):
    rows = _rows()
    b = BlockRecorder(tmp_path / "op.csv", COLUMNS, labels={"driver": WORDS})
    b.append_rows(rows)
    b.to_csv()
    lines = (tmp_path / "op.csv").read_text().splitlines()
    assert lines[0] == "t_s,x_m,driver" and len(lines) == 301
    assert [ln.rsplit(",", 1)[1] for ln in lines[1:]] == [WORDS[int(k)] for k in rows[:, 2]]
    assert lines[8].split(",")[1] == "nan"


def test_a_killed_writer_leaves_whole_rows_that_settle_with_their_words(tmp_path):
    rows = _rows()
    b = BlockRecorder(tmp_path / "op.csv", COLUMNS, labels={"driver": WORDS})
    b.append_rows(rows[:100])
    b.close()  # what a killed process leaves: its last flush, then the OS closes the file
    with block_path(tmp_path / "op.csv").open("ab") as fh:  # killed in the middle of a row
        fh.write(rows[100, :2].tobytes())
    columns, _fmt, kept = read_blocks(block_path(tmp_path / "op.csv"))
    assert columns == list(COLUMNS)
    np.testing.assert_array_equal(kept, rows[:100])
    assert settle_blocks(tmp_path) == [tmp_path / "op.csv"]
    lines = (tmp_path / "op.csv").read_text().splitlines()
    assert len(lines) == 101 and lines[-1].endswith("," + WORDS[int(rows[99, 2])])
