"""The evidence of every packet: one fate record per offered frame.

Models append to a ``FateLog`` as fates become known; the log is columnar so a 10-minute run at
5 kHz stays small. Outcomes are the same strings used as loss causes in ``DirectionStats.lost``.
netem/trace.py writes the columns to disk (.npz) and reads them back.

Per attempt the log keeps the DATA frame's received power at the receiver (``rx_dBm``) and, for
models with ACKs, the ACK's received power back at the sender (``ack_dBm``, NaN when no ACK was
sent because the DATA frame was not decoded). Models without a radio record no powers at all.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DELIVERED = "delivered"
DROP_QUEUE = "queue"  # interface queue full (tail drop)
DROP_RETRIES = "retries"  # retry limit reached, last failure a shadowing/threshold loss
DROP_COLLISION = "collision"  # retry limit reached, last failure a collision
DROP_PHY = "phy"  # dropped by a per-packet loss model (Eq. 5 draw, Bernoulli, schedule, GE)
OUTCOMES = (DELIVERED, DROP_QUEUE, DROP_RETRIES, DROP_COLLISION, DROP_PHY)
_OUTCOME_INDEX = {name: i for i, name in enumerate(OUTCOMES)}
NAN = float("nan")


@dataclass
class FateLog:
    """Columns of fates; ``rx_dBm``/``ack_dBm`` hold every attempt's powers, indexed by offsets."""

    direction: list[int] = field(default_factory=list)
    seq: list[int] = field(default_factory=list)
    t_enqueue_s: list[float] = field(default_factory=list)
    attempts: list[int] = field(default_factory=list)
    outcome: list[int] = field(default_factory=list)  # index into OUTCOMES
    t_deliver_s: list[float] = field(default_factory=list)  # NaN when not delivered
    rx_dBm: list[float] = field(default_factory=list)
    rx_offset: list[int] = field(default_factory=list)  # start of this record's attempts in rx_dBm
    ack_dBm: list[float] = field(default_factory=list)  # parallel to rx_dBm
    t_mac_s: list[float] = field(
        default_factory=list
    )  # MAC took the frame off the queue (NaN: never/no MAC)

    def record(
        self,
        direction: int,
        seq: int,
        t_enqueue_s: float,
        outcome: str,
        t_deliver_s: float = NAN,
        rx_dBm: tuple[float, ...] | list[float] = (),
        attempts: int | None = None,
        ack_dBm: tuple[float, ...] | list[float] = (),
        t_mac_s: float = NAN,
    ) -> None:
        # One call per packet in every model: kept to plain appends (it is the twin's hot path).
        n = len(rx_dBm)
        self.direction.append(direction)  # an IntEnum is an int: to_arrays converts
        self.seq.append(seq)
        self.t_enqueue_s.append(t_enqueue_s)
        self.attempts.append(n if attempts is None else attempts)
        self.outcome.append(_OUTCOME_INDEX[outcome])
        self.t_deliver_s.append(t_deliver_s)
        self.rx_offset.append(len(self.rx_dBm))
        self.t_mac_s.append(t_mac_s)
        if n:
            self.rx_dBm.extend(rx_dBm)
            self.ack_dBm.extend(ack_dBm if len(ack_dBm) == n else [NAN] * n)

    # Records added many at a time (a model's `plan`), as columns: kept as arrays, not turned into
    # Python floats and back (that round trip was ~1 ms per 1 000 frames of a netem's SCHED_FIFO
    # planning at 5 kHz). Each block's rx_offset counts from its own powers; to_arrays re-bases.
    _blocks: list[dict[str, np.ndarray]] = field(default_factory=list, repr=False)

    def extend(self, cols: dict[str, np.ndarray]) -> None:
        """Records appended as columns (those of `to_arrays`), after every record so far."""
        if self.seq:
            self._blocks.append(self._lists_as_arrays())
            self._clear_lists()
        self._blocks.append(cols)

    def __len__(self) -> int:
        return len(self.seq) + sum(len(b["seq"]) for b in self._blocks)

    def take_arrays(self) -> dict[str, np.ndarray]:
        """The columns so far, emptying the log (a long run streams its fates to disk in chunks)."""
        cols = self.to_arrays()
        self._clear_lists()
        self._blocks.clear()
        return cols

    def _clear_lists(self) -> None:
        for lst in (self.direction, self.seq, self.t_enqueue_s, self.attempts, self.outcome, self.t_deliver_s,
                    self.rx_dBm, self.rx_offset, self.ack_dBm, self.t_mac_s):
            lst.clear()

    def to_arrays(self) -> dict[str, np.ndarray]:
        if not self._blocks:
            return self._lists_as_arrays()
        parts = [*self._blocks, self._lists_as_arrays()] if self.seq else self._blocks
        if len(parts) == 1:
            return dict(parts[0])
        out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        base = np.cumsum([0] + [len(p["rx_dBm"]) for p in parts[:-1]])
        out["rx_offset"] = np.concatenate([p["rx_offset"] + b for p, b in zip(parts, base, strict=True)])
        return out

    def _lists_as_arrays(self) -> dict[str, np.ndarray]:
        return {
            "direction": np.asarray(self.direction, dtype=np.uint8),
            "seq": np.asarray(self.seq, dtype=np.int64),
            "t_enqueue_s": np.asarray(self.t_enqueue_s, dtype=np.float64),
            "attempts": np.asarray(self.attempts, dtype=np.uint16),
            "outcome": np.asarray(self.outcome, dtype=np.uint8),
            "t_deliver_s": np.asarray(self.t_deliver_s, dtype=np.float64),
            "rx_dBm": np.asarray(self.rx_dBm, dtype=np.float32),
            "rx_offset": np.asarray(self.rx_offset, dtype=np.int64),
            "ack_dBm": np.asarray(self.ack_dBm, dtype=np.float32),
            "t_mac_s": np.asarray(self.t_mac_s, dtype=np.float64),
        }


class NullFateLog(FateLog):
    """A sink for runs that keep no per-packet evidence (the twin's sweeps): ``record`` is a no-op.

    Every model records each packet; at ~1 us a record that is the largest single cost of a
    virtual-time trial, so a caller that will not write a trace swaps this in.
    """

    def record(self, *args: object, **kwargs: object) -> None:
        return None
