"""The evidence of every packet: one fate record per offered frame.

Models append to a ``FateLog`` as fates become known; the log is columnar so a 10-minute run at
5 kHz stays small. Outcomes are the same strings used as loss causes in ``DirectionStats.lost``.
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


@dataclass
class FateLog:
    """Columns of fates; ``rx_dBm`` holds every attempt's received power, indexed by offsets."""

    direction: list[int] = field(default_factory=list)
    seq: list[int] = field(default_factory=list)
    t_enqueue_s: list[float] = field(default_factory=list)
    attempts: list[int] = field(default_factory=list)
    outcome: list[int] = field(default_factory=list)  # index into OUTCOMES
    t_deliver_s: list[float] = field(default_factory=list)  # NaN when not delivered
    rx_dBm: list[float] = field(default_factory=list)
    rx_offset: list[int] = field(default_factory=list)  # start of this record's attempts in rx_dBm

    def record(
        self,
        direction: int,
        seq: int,
        t_enqueue_s: float,
        outcome: str,
        t_deliver_s: float = float("nan"),
        rx_dBm: tuple[float, ...] | list[float] = (),
        attempts: int | None = None,
    ) -> None:
        self.direction.append(int(direction))
        self.seq.append(seq)
        self.t_enqueue_s.append(t_enqueue_s)
        self.attempts.append(len(rx_dBm) if attempts is None else attempts)
        self.outcome.append(OUTCOMES.index(outcome))
        self.t_deliver_s.append(t_deliver_s)
        self.rx_offset.append(len(self.rx_dBm))
        self.rx_dBm.extend(rx_dBm)

    def __len__(self) -> int:
        return len(self.seq)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "direction": np.asarray(self.direction, dtype=np.uint8),
            "seq": np.asarray(self.seq, dtype=np.int64),
            "t_enqueue_s": np.asarray(self.t_enqueue_s, dtype=np.float64),
            "attempts": np.asarray(self.attempts, dtype=np.uint16),
            "outcome": np.asarray(self.outcome, dtype=np.uint8),
            "t_deliver_s": np.asarray(self.t_deliver_s, dtype=np.float64),
            "rx_dBm": np.asarray(self.rx_dBm, dtype=np.float32),
            "rx_offset": np.asarray(self.rx_offset, dtype=np.int64),
        }
