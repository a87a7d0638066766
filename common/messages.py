"""The two messages of the bilateral loop, as the cores see them (the wire format is netem-free).

A state carries its scheme's payload fields in order (``pay``; common/schemes/: pf's are x_m, v_m
one way and x_s, F_s the other, which the named properties read). ``__slots__`` classes rather
than dataclasses: one of each is built per tick in the hot path. Times are the sender's core time
(seconds since the run's epoch).
"""

from __future__ import annotations


class _State:
    __slots__ = ("seq", "t_s", "pay")

    def __init__(self, seq: int, t_s: float, *pay: float) -> None:
        self.seq = seq
        self.t_s = t_s
        self.pay = pay

    def __repr__(self) -> str:
        vals = ", ".join(f"{v:.6g}" for v in self.pay)
        return f"{type(self).__name__}(seq={self.seq}, t_s={self.t_s:.6f}, pay=({vals}))"


class MasterState(_State):
    """master -> slave: the scheme's fields (pf: the master position, slave frame, m, and velocity, m/s)."""

    __slots__ = ()

    @property
    def xm_m(self) -> float:
        return self.pay[0]

    @property
    def vm_m_per_s(self) -> float:
        return self.pay[1]


class SlaveState(_State):
    """slave -> master: the scheme's fields (pf: the slave position, m, and environment force, N)."""

    __slots__ = ()

    @property
    def xs_m(self) -> float:
        return self.pay[0]

    @property
    def fs_N(self) -> float:
        return self.pay[1]


class FateNotice:
    """netem -> receiver, outside the emulated link: the channel's fate of one frame, sent when the
    frame is offered and not released at once, so that a receiver can tell a dropped or delayed
    packet from a late one (conservative synchronisation: docs/realtime.md). ``t_s`` is the frame's
    intended tick, ``t_due_s`` its emulated delivery (meaningless when ``dropped``)."""

    __slots__ = ("seq", "t_s", "t_due_s", "dropped")

    def __init__(self, seq: int, t_s: float, t_due_s: float, dropped: bool) -> None:
        self.seq = seq
        self.t_s = t_s
        self.t_due_s = t_due_s
        self.dropped = dropped

    def __repr__(self) -> str:
        return f"FateNotice(seq={self.seq}, t_s={self.t_s:.6f}, t_due_s={self.t_due_s:.6f}, dropped={self.dropped})"
