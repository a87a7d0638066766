"""A recorded link, per direction: what it did to each packet, read from any of the files that say so.

`load_link_trace(path)` reads

* a survey directory (`teleop survey`) or a run directory: its ``fates.npz`` (and the segments of
  a restarted netem, ``fates.1.npz`` ...);
* a fate trace (``.npz``: a run's ``fates.npz``, ``teleop channel --trace``);
* NS2's own new-format trace of a ``teleop ns2`` case (``out.tr``; the measured flows 1 = m2s and
  2 = s2m, whose packets are numbered in send order and whose times are counted from the
  measured traffic's start, ``netem.ns2.script.T0_S``);
* a plain CSV: ``seq, t_send_s, t_recv_s`` (``t_recv_s`` empty, ``lost`` or ``nan``: lost) and
  optionally ``direction`` (``m2s``/``s2m`` or 0/1); without it the one link is replayed in both
  directions.

Every direction becomes dense arrays indexed by sequence number (the tick index, from 0): the send
and delivery instants (trial time: 0 is the master's first tick) and the outcome (an index into
netem.fates.OUTCOMES, `MISSING` where the file holds no record of that packet). Any problem is one
InputFileError naming the file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.errors import InputFileError
from common.records import csv_rows
from netem.fates import DELIVERED, DROP_PHY, DROP_QUEUE, DROP_RETRIES, OUTCOMES
from netem.link import Direction
from netem.trace import fate_files, read_trace

MISSING = 255  # no record of this sequence number in the file
_DELIVERED = OUTCOMES.index(DELIVERED)
_LOST_WORDS = ("", "lost", "nan", "-")
_DIR_WORDS = {"m2s": 0, "0": 0, "s2m": 1, "1": 1}


@dataclass(frozen=True)
class DirectionTrace:
    """One direction's packets by sequence number (index = seq)."""

    t_send_s: np.ndarray  # float64, NaN where MISSING
    t_recv_s: np.ndarray  # float64, NaN: lost or MISSING
    outcome: np.ndarray  # uint8: OUTCOMES index, or MISSING

    def __len__(self) -> int:
        return len(self.outcome)

    @property
    def present(self) -> np.ndarray:
        return self.outcome != MISSING

    def rate_hz(self) -> float | None:
        """Packets per second, from the recorded send instants (None: fewer than two)."""
        k = np.flatnonzero(self.present)
        if len(k) < 2:
            return None
        per = np.diff(self.t_send_s[k]) / np.diff(k)
        p = float(np.median(per))
        return 1.0 / p if p > 0 else None

    def loss(self) -> float:
        """Lost / recorded."""
        n = int(np.count_nonzero(self.present))
        return int(np.count_nonzero(self.present & (self.outcome != _DELIVERED))) / n if n else 0.0

    def delays_s(self) -> np.ndarray:
        ok = self.outcome == _DELIVERED
        return self.t_recv_s[ok] - self.t_send_s[ok]


@dataclass(frozen=True)
class LinkTrace:
    source: str  # the path as given
    kind: str  # survey, run, fates, ns2, csv
    dirs: dict[Direction, DirectionTrace]

    def problem(self, msg: str) -> InputFileError:
        return InputFileError(f"{self.source}: {msg}")


def _dense(source: str, seq: np.ndarray, t_send: np.ndarray, t_recv: np.ndarray,
           outcome: np.ndarray) -> DirectionTrace:
    if not len(seq):
        return DirectionTrace(np.zeros(0), np.zeros(0), np.zeros(0, np.uint8))
    if int(seq.min()) < 0:
        raise InputFileError(f"{source}: negative sequence number {int(seq.min())}")
    n = int(seq.max()) + 1
    if n > 50_000_000:
        raise InputFileError(f"{source}: sequence number {n - 1} is beyond any trace this reads")
    ts, tr = np.full(n, math.nan), np.full(n, math.nan)
    oc = np.full(n, MISSING, np.uint8)
    # a packet recorded twice (a restarted netem's overlap) keeps its first record
    seq_u, first = np.unique(seq, return_index=True)
    ts[seq_u], tr[seq_u], oc[seq_u] = t_send[first], t_recv[first], outcome[first]
    bad = (oc == _DELIVERED) & ~(tr >= ts)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputFileError(f"{source}: packet {k} is received ({float(tr[k])!r} s) "
                             f"before it was sent ({float(ts[k])!r} s)")
    if not np.all(np.isfinite(ts[oc != MISSING])):
        raise InputFileError(f"{source}: a send time is not a finite number")
    return DirectionTrace(ts, tr, oc)


def from_fate_files(source: str, kind: str, paths: list[Path]) -> LinkTrace:
    cols: dict[str, list[np.ndarray]] = {"direction": [], "seq": [], "t_enqueue_s": [], "t_deliver_s": [],
                                         "outcome": []}
    for p in paths:
        tr = read_trace(p)
        names = list(tr.meta.get("outcomes", OUTCOMES))
        remap = np.array([OUTCOMES.index(n) if n in OUTCOMES else OUTCOMES.index(DROP_PHY) for n in names], np.uint8)
        if len(tr) and int(tr.outcome.max()) >= len(remap):
            raise InputFileError(f"{p}: outcome {int(tr.outcome.max())} is not one of {names}")
        for name, arr in (("direction", tr.direction), ("seq", tr.seq), ("t_enqueue_s", tr.t_enqueue_s),
                          ("t_deliver_s", tr.t_deliver_s), ("outcome", remap[tr.outcome])):
            cols[name].append(np.asarray(arr))
    c = {k: np.concatenate(v) if v else np.zeros(0) for k, v in cols.items()}
    dirs = {}
    for d in Direction:
        m = c["direction"] == int(d)
        dirs[d] = _dense(source, c["seq"][m].astype(np.int64), c["t_enqueue_s"][m].astype(np.float64),
                         c["t_deliver_s"][m].astype(np.float64), c["outcome"][m].astype(np.uint8))
    return LinkTrace(source, kind, dirs)


def from_fates(fates: dict[tuple[int, int], tuple[int, float]], source: str = "fates") -> LinkTrace:
    """A link from ``(direction, seq) -> (outcome, t_recv_s)`` (no send instants: NaN)."""
    dirs = {}
    for d in Direction:
        items = [(s, o, t) for (dd, s), (o, t) in fates.items() if dd == int(d)]
        a = np.array(items, dtype=np.float64).reshape(-1, 3)
        seq = a[:, 0].astype(np.int64)
        n = int(seq.max()) + 1 if len(seq) else 0
        tr, oc = np.full(n, math.nan), np.full(n, MISSING, np.uint8)
        tr[seq], oc[seq] = a[:, 2], a[:, 1].astype(np.uint8)
        dirs[d] = DirectionTrace(np.full(n, math.nan), tr, oc)
    return LinkTrace(source, "fates", dirs)


def _from_ns2(source: str, path: Path) -> LinkTrace:
    from netem.ns2.script import T0_S
    from netem.ns2.trace import parse_trace

    flows = parse_trace(str(path))
    if not any(ft.sent for ft in flows.values()):
        raise InputFileError(f"{source}: an NS2 trace without the measured flows (-If 1 or 2 of a teleop ns2 case)")
    dirs = {}
    for d in Direction:
        ft = flows[d.label]
        uids = sorted(ft.t_send_s, key=lambda u: (ft.t_send_s[u], u))  # numbered in send order
        ts = np.array([ft.t_send_s[u] - T0_S for u in uids])
        tr = np.array([ft.t_recv_s[u] - T0_S if u in ft.t_recv_s else math.nan for u in uids])
        oc = np.array([_DELIVERED if u in ft.t_recv_s else OUTCOMES.index(DROP_QUEUE if u in ft.queue_uids
                                                                          else DROP_RETRIES) for u in uids], np.uint8)
        dirs[d] = _dense(source, np.arange(len(uids), dtype=np.int64), ts, tr, oc)
    return LinkTrace(source, "ns2", dirs)


def _number(source: str, line: int, col: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise InputFileError(f"{source}: line {line}: {col} = {text!r} is not a number") from None


def _from_csv(source: str, path: Path) -> LinkTrace:
    rows: dict[int, list[tuple[int, float, float]]] = {0: [], 1: []}
    both = False
    with csv_rows(path) as (header, it):
        need = ("seq", "t_send_s", "t_recv_s")
        missing = [c for c in need if c not in header]
        if missing:
            raise InputFileError(f"{source}: not a link trace CSV (no column {', '.join(missing)}; "
                                 "expected seq, t_send_s, t_recv_s and optionally direction)")
        i_seq, i_s, i_r = (header.index(c) for c in need)
        i_d = header.index("direction") if "direction" in header else None
        both = i_d is None
        for line, row in it:
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) < len(header):
                raise InputFileError(f"{source}: line {line}: {len(row)} fields, the header has {len(header)}")
            d = 0
            if i_d is not None:
                w = row[i_d].strip().lower()
                if w not in _DIR_WORDS:
                    raise InputFileError(f"{source}: line {line}: direction = {row[i_d]!r} (expected m2s or s2m)")
                d = _DIR_WORDS[w]
            k = _number(source, line, "seq", row[i_seq])
            if k != int(k):
                raise InputFileError(f"{source}: line {line}: seq = {row[i_seq]!r} is not a whole number")
            r = row[i_r].strip()
            t_r = math.nan if r.lower() in _LOST_WORDS else _number(source, line, "t_recv_s", r)
            rows[d].append((int(k), _number(source, line, "t_send_s", row[i_s]), t_r))
    if not rows[0] and not rows[1]:
        raise InputFileError(f"{source}: a link trace CSV with no packets")
    dirs = {}
    for d in Direction:
        rr = rows[0] if both else rows[int(d)]
        a = np.array(rr, dtype=np.float64).reshape(-1, 3)
        lost = np.isnan(a[:, 2])
        oc = np.where(lost, OUTCOMES.index(DROP_PHY), _DELIVERED).astype(np.uint8)
        dirs[d] = _dense(source, a[:, 0].astype(np.int64), a[:, 1], a[:, 2], oc)
    return LinkTrace(source, "csv", dirs)


def _looks_ns2(path: Path) -> bool:
    try:
        with path.open("rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    first = head.lstrip().split(b"\n", 1)[0]
    return first[:2] in (b"s ", b"r ", b"d ", b"f ", b"M ", b"N ", b"V ") and b" -t " in first


def load_link_trace(path: str) -> LinkTrace:
    """The recorded link at ``path`` (see the module docstring for the formats)."""
    p = Path(path)
    if p.is_dir():
        files = fate_files(p)
        if not files:
            raise InputFileError(f"{path}: a directory without fates.npz (neither a survey nor a run directory)")
        return from_fate_files(path, "survey" if (p / "survey.json").exists() else "run", files)
    if not p.is_file():
        raise InputFileError(f"{path}: no such trace file or directory")
    with p.open("rb") as fh:
        magic = fh.read(4)
    if magic.startswith(b"PK"):
        return from_fate_files(path, "fates", [p])
    if p.suffix == ".tr" or _looks_ns2(p):
        return _from_ns2(path, p)
    if p.suffix == ".csv":
        return _from_csv(path, p)
    raise InputFileError(f"{path}: unknown trace format (expected a survey or run directory, a fates .npz, "
                         "an NS2 .tr trace or a .csv of seq, t_send_s, t_recv_s)")
