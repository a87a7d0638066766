"""Fate traces on disk: every packet's fate as a compact .npz, and a pcap of the emulated link.

The .npz holds the `netem.fates.FateLog` columns, one array per column, plus ``meta`` (a JSON
string: scenario, model, seed, rate, thresholds, the outcome names, the channel settings). It is
written with fixed zip timestamps, so the same scenario and seed give a byte-identical file.

Reading it back (`read_trace`) gives a `FateTrace`; the columns, one row per offered packet in the
order fates were decided:

    direction    uint8    0 = master->slave (m2s), 1 = slave->master (s2m)
    seq          int64    the frame's sequence number (per direction)
    t_enqueue_s  float64  when the frame was offered to the channel
    attempts     uint16   transmissions made (0: dropped at the queue; 1 for models without a MAC)
    outcome      uint8    index into meta["outcomes"]: delivered, queue, retries, collision, phy
    t_deliver_s  float64  emulated delivery time at the far side, NaN if lost
    t_mac_s      float64  when the MAC took the frame off its queue (NaN: no MAC, or never)
    rx_offset    int64    where this packet's attempts start in rx_dBm / ack_dBm
    rx_dBm       float32  per attempt: the DATA frame's received power at the receiver
    ack_dBm      float32  per attempt: the ACK's received power at the sender (NaN: no ACK sent)

``trace.powers(i)`` returns packet i's (rx_dBm, ack_dBm) slices; models without a radio record
no powers (empty slices). Plain NumPy works too: ``z = np.load(path); json.loads(str(z["meta"]))``.

The pcap (`write_pcap`) is the emulated link as a capture: one frame per transmission attempt
(and one for a packet dropped at the queue, never transmitted), so the drops are in it, each frame
being a pseudo-header and then the datagram in the emulator's own wire format (common/wire.py,
version 3: ``TE``, version, type, seq, t_send_ns, t_tick_s, t_due_s, two float64, then zero padding),
``payload_B`` bytes long as the real-time testbed sends it: the size the models charged airtime for.
A ``payload_B`` under 48, which the models take but no datagram can hold, is captured as the bare
48 bytes (and one over UDP's 65507 as 65507). Nanosecond pcap, link type LINKTYPE_USER0 (147).
The pseudo-header, big-endian, `PSEUDO_HEADER` (24 bytes):

    offset size  field
    0      1     version (PSEUDO_VERSION)
    1      1     direction: 0 master->slave, 1 slave->master
    2      1     fate of the packet: index into OUTCOMES (0 delivered, 1 queue, 2 retries, 3 collision, 4 phy)
    3      1     flags: bit 0 = last attempt of the packet, bit 1 = this attempt delivered the packet
    4      2     attempt number, 1-based (0: dropped at the queue, never transmitted)
    6      2     attempts: transmissions of the packet in all
    8      4     rx_dBm  float32: this attempt's DATA received power at the receiver (NaN: not recorded)
    12     4     ack_dBm float32: the ACK's received power at the sender (NaN: no ACK, or no radio)
    16     8     t_enqueue_ns uint64: when the packet was offered to the channel (run ns)

A frame's time stamp is the packet's offer time plus the run's epoch, except the attempt that
delivered it, stamped with its delivery time. The fate log keeps no payload values, so the two
float64 of the datagram are 0 and its t_send_ns is the offer time; type and seq are the real ones.
tools/teleop.lua is a Wireshark dissector for both layers (``wireshark -X lua_script:tools/teleop.lua``).
"""

from __future__ import annotations

import json
import math
import struct
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import InputFileError
from common.records import json_default
from netem.fates import OUTCOMES, FateLog

FORMAT = "teleop-fate-trace"
VERSION = 1
COLUMNS = (
    "direction",
    "seq",
    "t_enqueue_s",
    "attempts",
    "outcome",
    "t_deliver_s",
    "t_mac_s",
    "rx_offset",
    "rx_dBm",
    "ack_dBm",
)
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


@dataclass(frozen=True)
class FateTrace:
    meta: dict[str, Any]
    direction: np.ndarray
    seq: np.ndarray
    t_enqueue_s: np.ndarray
    attempts: np.ndarray
    outcome: np.ndarray
    t_deliver_s: np.ndarray
    t_mac_s: np.ndarray
    rx_offset: np.ndarray
    rx_dBm: np.ndarray
    ack_dBm: np.ndarray

    def __len__(self) -> int:
        return len(self.seq)

    @property
    def outcome_names(self) -> np.ndarray:
        return np.asarray(self.meta.get("outcomes", OUTCOMES))[self.outcome]

    def mask(self, direction: int | None = None, outcome: str | None = None) -> np.ndarray:
        m = np.ones(len(self), dtype=bool)
        if direction is not None:
            m &= self.direction == int(direction)
        if outcome is not None:
            m &= self.outcome == list(self.meta.get("outcomes", OUTCOMES)).index(outcome)
        return m

    def powers(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        lo = int(self.rx_offset[i])
        hi = int(self.rx_offset[i + 1]) if i + 1 < len(self) else len(self.rx_dBm)
        return self.rx_dBm[lo:hi], self.ack_dBm[lo:hi]

    @property
    def delay_s(self) -> np.ndarray:
        return self.t_deliver_s - self.t_enqueue_s


def write_trace(path: str | Path, fates: FateLog, meta: dict[str, Any]) -> Path:
    """Write ``fates`` and ``meta`` (JSON-able, no wall-clock values if it must be reproducible)."""
    return write_trace_columns(path, fates.to_arrays(), meta)


def concat_columns(chunks: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """FateLog columns of consecutive chunks as one set (``rx_offset`` re-based onto the joined powers)."""
    out: dict[str, np.ndarray] = {}
    base = 0
    offsets = []
    for ch in chunks:
        offsets.append(ch["rx_offset"] + base)
        base += len(ch["rx_dBm"])
    for name in COLUMNS:
        parts = offsets if name == "rx_offset" else [ch[name] for ch in chunks]
        out[name] = np.concatenate(parts) if parts else np.zeros(0)
    return out


_PER_ATTEMPT = ("rx_offset", "rx_dBm", "ack_dBm")  # the columns not one per record (rx_offset: rebuilt)


def take_rows(cols: dict[str, np.ndarray], rows: np.ndarray) -> dict[str, np.ndarray]:
    """FateLog columns of the records ``rows`` (indices, in the order given), each with its powers."""
    count = np.diff(np.append(cols["rx_offset"], len(cols["rx_dBm"])))  # powers per record
    starts = cols["rx_offset"][rows]
    k = count[rows]
    att = np.repeat(starts - np.cumsum(k) + k, k) + np.arange(int(k.sum()))  # each kept power's index
    out = {name: cols[name][rows] for name in COLUMNS if name not in _PER_ATTEMPT}
    out["rx_offset"] = np.cumsum(k) - k
    out["rx_dBm"], out["ack_dBm"] = cols["rx_dBm"][att], cols["ack_dBm"][att]
    return out


def time_order(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Records sorted by offer time, master->slave first at equal instants (the order a model
    offered frame by frame decides them in)."""
    return take_rows(cols, np.lexsort((cols["direction"], cols["t_enqueue_s"])))


def write_trace_columns(path: str | Path, cols: dict[str, np.ndarray], meta: dict[str, Any]) -> Path:
    path = Path(path)
    full_meta = {"format": FORMAT, "version": VERSION, "outcomes": list(OUTCOMES), **meta}
    arrays = {name: cols[name] for name in COLUMNS}
    arrays["meta"] = np.asarray(json.dumps(full_meta, sort_keys=True, default=json_default))
    try:
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name, arr in arrays.items():
                info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
                info.compress_type = zipfile.ZIP_DEFLATED
                with zf.open(info, "w", force_zip64=True) as f:
                    np.lib.format.write_array(
                        f, arr if arr.ndim == 0 else np.ascontiguousarray(arr), allow_pickle=False
                    )
    except OSError as e:
        raise InputFileError(f"{path}: cannot write trace ({e.strerror or e})") from None
    return path


def fate_files(run_dir: Path) -> list[Path]:
    """A run's (or a survey's) fates.npz and the segments of a restarted netem (fates.1.npz, ...),
    oldest first."""
    first = run_dir / "fates.npz"
    segs = sorted(run_dir.glob("fates.[0-9]*.npz"), key=lambda p: int(p.name.split(".")[1]))
    return ([first] if first.exists() else []) + [p for p in segs if "part" not in p.name]


def read_trace(path: str | Path) -> FateTrace:
    """Read a trace written by `write_trace`; a file that is not one is an InputFileError."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            names = set(z.files)
            missing = [c for c in (*COLUMNS, "meta") if c not in names]
            if missing:
                raise InputFileError(f"{path}: not a fate trace (missing {', '.join(missing)})")
            meta = json.loads(str(z["meta"].ravel()[0]))
            cols = {c: z[c] for c in COLUMNS}
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        raise InputFileError(f"{path}: cannot read fate trace ({e})") from None
    if meta.get("format") != FORMAT:
        raise InputFileError(f"{path}: not a fate trace (format {meta.get('format')!r})")
    if meta.get("version", 0) > VERSION:
        raise InputFileError(f"{path}: trace version {meta['version']} is newer than this reader ({VERSION})")
    return FateTrace(meta=meta, **cols)


# --- pcap --------------------------------------------------------------------------------------

PCAP_MAGIC_NS = 0xA1B23C4D  # nanosecond-resolution pcap
LINKTYPE_USER0 = 147  # DLT_USER0: a link layer of our own, the pseudo-header below
PSEUDO_VERSION = 1
PSEUDO_HEADER = struct.Struct(">BBBBHHffQ")  # see the module docstring
FLAG_LAST = 1
FLAG_DELIVERED = 2


def pcap_frames(fates: FateLog | dict[str, np.ndarray], epoch_s: float = 0.0,
                payload_B: int = 0) -> list[tuple[int, bytes]]:
    """(time stamp ns, pseudo-header + wire datagram) of every frame, in time order; the datagram
    is ``payload_B`` bytes (at least the 48 of the message: module docstring)."""
    from common.messages import MasterState, SlaveState
    from common.wire import MAX_UDP_PAYLOAD_B, MESSAGE_B, encode_master, encode_slave

    size = min(max(payload_B, MESSAGE_B), MAX_UDP_PAYLOAD_B)

    a = fates.to_arrays() if isinstance(fates, FateLog) else fates
    n = len(a["seq"])
    delivered = OUTCOMES.index("delivered")
    offsets = np.append(a["rx_offset"], len(a["rx_dBm"])).astype(np.int64) if n else np.zeros(1, np.int64)
    epoch_ns = int(round(epoch_s * 1e9))
    frames: list[tuple[int, bytes]] = []
    for i in range(n):
        d, seq, fate = int(a["direction"][i]), int(a["seq"][i]), int(a["outcome"][i])
        t_enq_ns = int(round(float(a["t_enqueue_s"][i]) * 1e9))
        msg = (encode_master(MasterState(seq, t_enq_ns * 1e-9, 0.0, 0.0), t_enq_ns, size) if d == 0 else
               encode_slave(SlaveState(seq, t_enq_ns * 1e-9, 0.0, 0.0), t_enq_ns, size))
        total = int(a["attempts"][i])
        lo, hi = int(offsets[i]), int(offsets[i + 1])
        for k in range(max(total, 1)):
            attempt = k + 1 if total else 0
            last = k == max(total, 1) - 1
            rx = float(a["rx_dBm"][lo + k]) if lo + k < hi else math.nan
            ack = float(a["ack_dBm"][lo + k]) if lo + k < hi else math.nan
            flags = (FLAG_LAST if last else 0) | (FLAG_DELIVERED if last and fate == delivered else 0)
            t_ns = t_enq_ns
            if flags & FLAG_DELIVERED and math.isfinite(float(a["t_deliver_s"][i])):
                t_ns = int(round(float(a["t_deliver_s"][i]) * 1e9))
            head = PSEUDO_HEADER.pack(PSEUDO_VERSION, d, fate, flags, attempt, total, rx, ack, max(0, t_enq_ns))
            frames.append((epoch_ns + max(0, t_ns), head + msg))
    frames.sort(key=lambda f: f[0])
    return frames


def write_pcap(path: str | Path, fates: FateLog | dict[str, np.ndarray], payload_B: int = 0,
               epoch_s: float = 0.0) -> int:
    """Write every frame of the emulated link (module docstring); return how many were written.
    ``payload_B``: the traffic's packet size, the captured datagram's length (48 at least)."""
    frames = pcap_frames(fates, epoch_s, payload_B)
    path = Path(path)
    try:
        with path.open("wb") as f:
            f.write(struct.pack("<IHHiIII", PCAP_MAGIC_NS, 2, 4, 0, 0, 65535, LINKTYPE_USER0))
            for t_ns, data in frames:
                f.write(struct.pack("<IIII", t_ns // 1_000_000_000, t_ns % 1_000_000_000, len(data), len(data)))
                f.write(data)
    except OSError as e:
        raise InputFileError(f"{path}: cannot write pcap ({e.strerror or e})") from None
    return len(frames)


def read_pcap(path: str | Path) -> list[dict[str, Any]]:
    """Parse a pcap written by `write_pcap` (for tests and quick looks without Wireshark)."""
    from common.wire import MESSAGE_B, decode

    data = Path(path).read_bytes()
    magic, _vmaj, _vmin, _tz, _sig, _snap, link = struct.unpack_from("<IHHiIII", data, 0)
    if magic != PCAP_MAGIC_NS or link != LINKTYPE_USER0:
        raise InputFileError(f"{path}: not a nanosecond LINKTYPE_USER0 pcap of the emulated link")
    outcomes = list(OUTCOMES)
    out: list[dict[str, Any]] = []
    off = 24
    while off < len(data):
        sec, nsec, incl, _orig = struct.unpack_from("<IIII", data, off)
        off += 16
        pkt = data[off : off + incl]
        off += incl
        ver, d, fate, flags, attempt, total, rx, ack, t_enq = PSEUDO_HEADER.unpack_from(pkt, 0)
        wire = pkt[PSEUDO_HEADER.size:]
        mtype, msg, t_send_ns, _t_due = decode(wire, size_B=max(len(wire), MESSAGE_B))  # the capture's size
        out.append({"t_ns": sec * 1_000_000_000 + nsec, "version": ver, "direction": d, "fate": outcomes[fate],
                    "last": bool(flags & FLAG_LAST), "delivered": bool(flags & FLAG_DELIVERED),
                    "attempt": attempt, "attempts": total, "rx_dBm": rx, "ack_dBm": ack, "t_enqueue_ns": t_enq,
                    "type": mtype, "seq": msg.seq, "t_send_ns": t_send_ns, "wire_B": len(pkt) - PSEUDO_HEADER.size})
    return out


