"""Trial traces on disk: CSV with units in the column names (t_s, xm_m, fs_N, ...)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


def write_columns_csv(path: Path, cols: dict[str, np.ndarray], fmt: str = "%.9g") -> None:
    names = list(cols)
    arr = np.column_stack([np.asarray(cols[n], dtype=float) for n in names]) if names else np.zeros((0, 0))
    with path.open("w", newline="") as fh:
        fh.write(",".join(names) + "\n")
        np.savetxt(fh, arr, fmt=fmt, delimiter=",")


def read_columns_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="") as fh:
        header = next(csv.reader(fh))
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(header)}
