"""``teleop export RUN_DIR --mcap FILE``: a run's traces as one MCAP file, which Foxglove opens.

Every CSV of the run directory (``teleop run``'s master.csv, slave.csv, operator.csv, bridge.csv,
the timing and receive records, netem_releases.csv; ``teleop sim --out``'s trace.csv and
operator.csv) becomes one channel, ``/<file stem>``, one JSON message per row (``message_encoding``
json) with a JSON Schema per channel (numbers, or null for NaN; strings for text columns such as
``driver``). Each message's log time is its row's time column (``t_s``, else ``received_s``,
``actual_s``, ...) on the run's wall-clock epoch (`run_epoch_ns`), so the channels line up on one
time axis and Foxglove shows the date of the run, not 1970. Columns whose every value is a whole
number and whose name carries no unit (``seq``, ``watchdog``, ``direction``, ``m2s_rx``) are JSON
integers. The fate trace (fates.npz) becomes ``/fates``; ``/loss`` is derived: the loss per
direction in 100 ms windows and the mean received power (analysis/runs.py, what ``teleop plot``
draws). scenario.json, summary.json and the processes' JSON records are attachments; the
scenario's name, seed, channel, the version and the epoch are metadata (``teleop``). Rows are
streamed (merged by time), so a long run does not have to fit in memory. tools/foxglove-layout.json
is a Foxglove layout for these files.

Needs the optional ``mcap`` package (``pip install 'teleop-emulator[mcap]'``), imported only here.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import heapq
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from common.errors import InputFileError, TeleopError
from common.roles import ROLES
from teleop.cli import add_json_arg, output_file, print_json

TIME_COLUMNS = ("t_s", "received_s", "actual_s", "intended_s", "emulated_s", "offered_s", "sent_s")
#: suffixes of columns that are measurements (floats even when a value happens to be whole)
UNIT_SUFFIXES = ("_s", "_m", "_N", "_V", "_Pa", "_per_s", "_dBm", "_mW", "_Hz")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a run directory's traces as MCAP (Foxglove opens it)")
    p.add_argument("run_dir", type=Path, help="a run directory (teleop run, or teleop sim --out)")
    p.add_argument("--mcap", type=output_file, required=True, metavar="FILE", help="the MCAP file to write")
    add_json_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    res = export_mcap(args.run_dir, args.mcap)
    if args.json:
        print_json(res)
    else:
        chans = ", ".join(f"{k} {v}" for k, v in res["channels"].items())
        print(f"wrote {args.mcap}: {res['messages']} messages on {len(res['channels'])} channels ({chans})")
    return 0


def _cell(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text


class _Table:
    """One CSV of the run: its columns, their JSON types, and its rows as (t_ns, json bytes)."""

    def __init__(self, path: Path, epoch_ns: int = 0) -> None:
        self.path = path
        self.topic = "/" + path.stem
        self.epoch_ns = epoch_ns
        with path.open(newline="") as fh:
            reader = csv.reader(fh)
            self.columns = next(reader, [])
            first = next(reader, None)
            # a column is an integer when it has no unit and every value is a whole number
            ints = {c for c in self.columns if not c.endswith(UNIT_SUFFIXES)}
            if first is not None:
                for raw in (first, *reader):
                    if not ints:
                        break
                    for c, v in zip(self.columns, raw, strict=False):
                        if c in ints and not _is_int(v):
                            ints.discard(c)
        if not self.columns:
            raise InputFileError(f"{path}: empty, no header")
        self.text = {c for c, v in zip(self.columns, first or [], strict=False) if isinstance(_cell(v), str)}
        self.ints = ints - self.text if first is not None else set()
        tcols = [c for c in TIME_COLUMNS if c in self.columns] or [c for c in self.columns if c.endswith("_s")]
        self.time_col = tcols[0] if tcols else None

    def schema(self) -> dict[str, Any]:
        props = {c: ({"type": "string"} if c in self.text else {"type": "integer"} if c in self.ints
                     else {"type": ["number", "null"]}) for c in self.columns}
        return {"title": self.path.stem, "type": "object", "properties": props,
                "description": f"{self.path.name}: one row per message; units are in the field names "
                               f"(_s seconds, _m metres, _N newtons); log time = run epoch + "
                               f"{self.time_col or 'row index (ms)'}"}

    def rows(self) -> Iterator[tuple[int, bytes]]:
        cols = self.columns
        ti = cols.index(self.time_col) if self.time_col else None
        with self.path.open(newline="") as fh:
            reader = csv.reader(fh)
            next(reader, None)
            for k, raw in enumerate(reader):
                if len(raw) != len(cols):
                    continue  # a torn last line of a killed run
                vals: dict[str, Any] = {}
                for c, v in zip(cols, raw, strict=True):
                    x: Any = v if c in self.text else int(float(v)) if c in self.ints else _cell(v)
                    vals[c] = None if isinstance(x, float) and not math.isfinite(x) else x
                t = vals[cols[ti]] if ti is not None else k * 1e-3
                t_ns = int(round(t * 1e9)) if isinstance(t, float | int) else k * 1_000_000
                yield self.epoch_ns + max(0, t_ns), json.dumps(vals, separators=(",", ":")).encode()


def _is_int(text: str) -> bool:
    try:
        x = float(text)
    except ValueError:
        return False
    return math.isfinite(x) and x == int(x) and abs(x) < 2**53


def run_epoch_ns(run_dir: Path) -> tuple[int, str]:
    """Where the run's t = 0 lies on the wall clock (Unix ns), and how that was found.

    In order: ``epoch_unix_ns`` in summary.json (``teleop sim --out`` writes it); each process's
    record (``master.json`` etc.), written at run time ``ran_s`` -- its modification time minus
    ``ran_s``, the median over the processes; summary.json's modification time minus the run's
    length. A copied directory keeps its times only if the copy preserved them (``cp -p``)."""
    summ = run_dir / "summary.json"
    data: dict[str, Any] = {}
    with contextlib.suppress(OSError, ValueError):
        data = json.loads(summ.read_text())
    if isinstance(data.get("epoch_unix_ns"), int):
        return int(data["epoch_unix_ns"]), "summary.json epoch_unix_ns"
    est = []
    for role in ROLES:
        p = run_dir / f"{role}.json"
        with contextlib.suppress(OSError, ValueError, TypeError):
            ran = float(json.loads(p.read_text())["ran_s"])
            est.append(p.stat().st_mtime_ns - int(ran * 1e9))
    if est:
        return int(sorted(est)[len(est) // 2]), "process records (mtime - ran_s)"
    if summ.exists():
        length = data.get("wall_s") or data.get("duration_s") or 0.0
        return summ.stat().st_mtime_ns - int(float(length) * 1e9), "summary.json mtime - run length"
    import time

    return time.time_ns(), "export time (no record of the run's time)"


def _loss_rows(run_dir: Path, epoch_ns: int) -> tuple[dict[str, Any], Iterator[tuple[int, bytes]]] | None:
    from analysis.runs import load_run

    try:
        rt = load_run(run_dir)
    except TeleopError:
        return None
    schema = {"title": "loss", "type": "object",
              "description": f"loss per direction per {rt.window_s * 1e3:g} ms window ({rt.loss_source}) and the "
                             "mean received power of the window's transmissions; log time = window start",
              "properties": {"t_s": {"type": "number"}, "m2s": {"type": ["number", "null"]},
                             "s2m": {"type": ["number", "null"]}, "rx_dBm": {"type": ["number", "null"]}}}
    power = {}
    if rt.power_t_s is not None and rt.power_dBm is not None:
        power = {round(float(t), 9): float(p) for t, p in zip(rt.power_t_s, rt.power_dBm, strict=True)}

    def num(x: Any) -> float | None:
        x = float(x)
        return x if math.isfinite(x) else None

    def rows() -> Iterator[tuple[int, bytes]]:
        for i, t in enumerate(rt.loss_t_s.tolist()):
            msg = {"t_s": t, **{d: num(v[i]) for d, v in rt.loss.items()}, "rx_dBm": power.get(round(t, 9))}
            yield epoch_ns + int(round(t * 1e9)), json.dumps(msg, separators=(",", ":")).encode()

    return schema, rows()


def _fate_rows(path: Path, epoch_ns: int = 0) -> tuple[dict[str, Any], Iterator[tuple[int, bytes]]]:
    from netem.trace import read_trace

    tr = read_trace(path)
    names = tr.outcome_names.tolist()
    schema = {"title": "fates", "type": "object", "description": "every packet's fate in the channel model "
              "(docs/channel.md); log time = t_enqueue_s",
              "properties": {"direction": {"type": "string"}, "seq": {"type": "integer"},
                             "t_enqueue_s": {"type": "number"}, "attempts": {"type": "integer"},
                             "outcome": {"type": "string"}, "t_deliver_s": {"type": ["number", "null"]},
                             "rx_dBm": {"type": ["number", "null"],
                                        "description": "received power of the first transmission"}}}

    def rows() -> Iterator[tuple[int, bytes]]:
        order = sorted(range(len(tr)), key=lambda i: float(tr.t_enqueue_s[i]))
        for i in order:
            td = float(tr.t_deliver_s[i])
            rx, _ = tr.powers(i)
            p = float(rx[0]) if len(rx) else math.nan
            msg = {"direction": "m2s" if int(tr.direction[i]) == 0 else "s2m", "seq": int(tr.seq[i]),
                   "t_enqueue_s": float(tr.t_enqueue_s[i]), "attempts": int(tr.attempts[i]), "outcome": names[i],
                   "t_deliver_s": td if math.isfinite(td) else None, "rx_dBm": p if math.isfinite(p) else None}
            t_ns = epoch_ns + max(0, int(round(float(tr.t_enqueue_s[i]) * 1e9)))
            yield t_ns, json.dumps(msg, separators=(",", ":")).encode()

    return schema, rows()


def _tagged(rows: Iterator[tuple[int, bytes]], cid: int, topic: str) -> Iterator[tuple[int, int, str, bytes]]:
    for t, d in rows:
        yield t, cid, topic, d


def export_mcap(run_dir: Path, out: Path) -> dict[str, Any]:
    try:
        from mcap.writer import Writer
    except ImportError:
        raise TeleopError("teleop export --mcap needs the mcap package: pip install 'teleop-emulator[mcap]' "
                          "(or pip install mcap)") from None
    if not run_dir.is_dir():
        raise InputFileError(f"{run_dir}: not a run directory")
    epoch_ns, epoch_source = run_epoch_ns(run_dir)
    tables = [_Table(p, epoch_ns) for p in sorted(run_dir.glob("*.csv"))]
    fates = run_dir / "fates.npz"
    if not tables and not fates.exists():
        raise InputFileError(f"{run_dir}: no traces (*.csv, fates.npz) to export")
    counts: dict[str, int] = {}
    with out.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="teleop-emulator")
        streams = []
        for tb in tables:
            sid = w.register_schema(name=tb.path.stem, encoding="jsonschema", data=json.dumps(tb.schema()).encode())
            cid = w.register_channel(topic=tb.topic, message_encoding="json", schema_id=sid)
            counts[tb.topic] = 0
            streams.append(_tagged(tb.rows(), cid, tb.topic))
        extra = []
        if fates.exists():
            extra.append(("/fates", "fates", _fate_rows(fates, epoch_ns)))
        loss = _loss_rows(run_dir, epoch_ns)
        if loss is not None:
            extra.append(("/loss", "loss", loss))
        for topic, name, (schema, rows) in extra:
            sid = w.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            cid = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            counts[topic] = 0
            streams.append(_tagged(rows, cid, topic))
        seqs: dict[int, int] = {}
        for t_ns, cid, topic, data in heapq.merge(*streams, key=lambda r: r[0]):
            n = seqs.get(cid, 0)
            w.add_message(channel_id=cid, log_time=t_ns, publish_time=t_ns, data=data, sequence=n)
            seqs[cid] = n + 1
            counts[topic] += 1
        meta = _metadata(run_dir, epoch_ns, epoch_source)
        for name in sorted(p.name for p in run_dir.glob("*.json")):
            data = (run_dir / name).read_bytes()
            w.add_attachment(create_time=epoch_ns, log_time=epoch_ns, name=name, media_type="application/json",
                             data=data)
        w.add_metadata("teleop", meta)
        w.finish()
    return {"file": str(out), "channels": counts, "messages": sum(counts.values()), "bytes": out.stat().st_size,
            "metadata": meta}


def _metadata(run_dir: Path, epoch_ns: int, epoch_source: str) -> dict[str, str]:
    """The run's identity for the MCAP file: scenario, seed, channel, versions, epoch (strings: MCAP)."""
    from teleop.cli import package_version

    meta: dict[str, str] = {"run_dir": str(run_dir), "exported_by": f"teleop-emulator {package_version()}",
                            "epoch_unix_ns": str(epoch_ns), "epoch_source": epoch_source}
    summary: dict[str, Any] = {}
    with contextlib.suppress(OSError, ValueError):
        summary = json.loads((run_dir / "summary.json").read_text())
    scn: dict[str, Any] = {}
    with contextlib.suppress(OSError, ValueError):
        scn = json.loads((run_dir / "scenario.json").read_text())
    kind = "run" if (run_dir / "master.csv").exists() else "sim" if (run_dir / "trace.csv").exists() else "?"
    meta["kind"] = {"run": "teleop run", "sim": "teleop sim --out"}.get(kind, "unknown")
    meta["scenario"] = str(scn.get("name") or summary.get("scenario", ""))
    meta["seed"] = str(scn.get("seed", summary.get("seed", "")))
    meta["channel"] = str((scn.get("channel") or {}).get("model") or summary.get("channel", ""))
    meta["duration_s"] = str(scn.get("duration_s", summary.get("duration_s", "")))
    meta["version"] = str(summary.get("version") or package_version())
    if "region" in summary:
        from testbed.summary import verdict_text

        meta["region"] = str(summary["region"])
        meta["verdict"] = verdict_text(summary)  # "host-limited: ..." where the region is not the channel's
    return meta
