"""A study's repetitions: what changes from one trial of a study to the next.

A drawn channel (every model but ``trace``) changes with the seed: trial j of a study uses seed
``first_seed + j``. A recorded link (``channel.model: trace``) does not: its fates are the
recording's whatever the seed, so seed-based intervals over it say nothing about the link. Its
trials are **blocks** of the trace instead: trial j replays the trace from ``offset_s + j T``
(``offset_s`` the scenario's ``channel.trace.offset_s``, T the trial's length), so the trials of a
study are disjoint stretches of the recorded link and an interval across them is an interval
across the site's own behaviour over time. A trace holds ``floor((length - offset_s) / T)``
blocks; a study asking more is refused, unless ``channel.trace.end: loop``, where block j is block
``j mod held`` again (said: the repeated blocks are not new evidence). The seed still advances
with j (it draws what the trace does not decide: an added loss, the operator's noise).

Every study chooses its trials here (`repetitions`), so the seeds and the blocks are one mechanism.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from common.errors import ConfigError

EPS_S = 1e-9  # a block that ends on the trace's last slot still fits


@dataclass(frozen=True)
class Repetition:
    """One trial of a study: its seed, and for a trace its block (index and the override)."""

    seed: int
    overrides: tuple[str, ...] = ()
    block: int | None = None


@dataclass(frozen=True)
class Repetitions:
    trials: tuple[Repetition, ...]
    kind: str = "seeds"  # seeds | blocks
    block_s: float | None = None
    held: int | None = None  # blocks the trace holds from offset_s
    trace_s: float | None = None
    offset_s: float = 0.0
    path: str = ""

    @property
    def seeds(self) -> list[int]:
        return [r.seed for r in self.trials]

    @property
    def repeats(self) -> bool:
        return self.held is not None and len(self.trials) > self.held

    def describe(self) -> dict[str, Any]:
        """What the study's trials are, for its JSON (and `text` for people)."""
        out: dict[str, Any] = {"kind": self.kind, "trials": len(self.trials), "seeds": self.seeds}
        if self.kind == "blocks":
            out.update({"block_s": self.block_s, "blocks_held": self.held, "trace_s": self.trace_s,
                        "trace": self.path, "offsets_s": [self.offset_s + (r.block or 0) * (self.block_s or 0.0)
                                                          for r in self.trials],
                        "blocks": [r.block for r in self.trials], "repeated": self.repeats})
        out["text"] = self.text()
        return out

    def text(self) -> str:
        n = len(self.trials)
        if self.kind != "blocks":
            return f"{n} trials, seeds {self.seeds[0]}-{self.seeds[-1]}"
        s = (f"{n} trials = blocks of the trace: trial j replays {self.block_s:g} s of it from offset "
             f"{self.offset_s:g} + j x {self.block_s:g} s; the trace holds {self.held} such block(s) "
             f"({self.trace_s:g} s)")
        if self.repeats:
            s += f"; end: loop, so blocks repeat (only {self.held} are distinct: the interval overstates n)"
        return s


def repetitions(scn: Any, first_seed: int, n: int, trial_s: float, what: str = "--trials") -> Repetitions:
    """The ``n`` trials of a study of trials ``trial_s`` long on the system ``scn`` (a Scenario).

    Refuses (ConfigError, one line) a trace study asking more blocks than the trace holds, unless
    the trace loops."""
    seeds = range(first_seed, first_seed + n)
    ch = scn.channel
    if ch.model != "trace":
        return Repetitions(tuple(Repetition(s) for s in seeds))
    from netem.models.trace import trace_length_s

    p = ch.trace
    length = trace_length_s(p, scn.traffic.rate_hz, scn.traffic.sending)
    held = max(0, int(math.floor((length - p.offset_s) / trial_s + EPS_S)))
    if n > held and p.end != "loop":
        raise ConfigError(what, n, f"{p.path} holds {held} block(s) of {trial_s:g} s from offset {p.offset_s:g} s "
                          f"({length:g} s of trace): record longer, ask fewer trials, shorter trials, or set "
                          "channel.trace.end=loop to repeat blocks")
    if held == 0:  # loop, and not even one block: the trial wraps round the trace
        held = 1
    trials = tuple(Repetition(s, (f"channel.trace.offset_s={p.offset_s + (j % held) * trial_s!r}",), j % held)
                   for j, s in enumerate(seeds))
    return Repetitions(trials, "blocks", trial_s, held, length, p.offset_s, p.path)
