"""Cross-validate ``teleop channel`` (model ``dcf``) against NS2 2.35: cases, runs, rule, tables.

A case is a list of ``teleop channel`` options (a scenario and ``--set``s). The dcf side runs
exactly what the command runs (a `Command`: teleop/cmd_ns2.py hands in ``teleop channel``'s own
function, run in this process -- netem, a lower layer, cannot import the CLI itself) with
``--seed N --duration D --ns2-stop --drain 0.25``; the NS2 side is the Tcl equivalent of the same
resolved scenario (`netem.ns2.script.Ns2Setup.from_scenario`): the same channel, the same
traffic (rate, directions, the slave's phase, the IP packet size) and the same stop (the traffic's
end plus 0.25 s; what is still queued then is lost on both sides). Each side runs several seeds
(NS2: ``$defaultRNG seed N`` for the backoffs, ``$prop seed predef N`` for the shadowing; the
command: ``--seed N``) and the two are compared on the mean over seeds of, per direction:

- delivered loss ``1 - received / sent`` -- agreement when the means differ by at most
  ``max(2 pp, NS2's own range over its seeds)``;
- median one-way delay (application to application) -- within ``max(5 %, 3 standard errors of
  the difference of the two means)``, the standard error from NS2's own spread over its seeds
  (`delay_criterion`). Near saturation, where queueing sets the delay and NS2's median moves by
  +-6 % from one seed to the next, a case runs at least SATURATED_SEEDS seeds per side
  (`near_saturation`, `run_case`).

The split of the losses (interface queue vs MAC retry limit) is shown but not judged: NS2 logs retry
drops only with its MAC trace on, so its "mac" column is "sent - received - queue drops".
"""

from __future__ import annotations

import json
import math
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Any, Protocol

import numpy as np

from common.traffic import DRAIN_S
from netem.mac_params import NS2_DEFAULTS
from netem.ns2.script import Ns2Setup

LOSS_TOL_PP = 2.0
DELAY_TOL = 0.05
# The delay's spread term: this many standard errors of the difference between the two sides' mean
# medians, from NS2's seed-to-seed spread (the reference's own noise; a model noisier than NS2 does
# not widen its own bound). It was max(5 %, NS2's range over its seeds): a range of three seeds
# is an erratic measure of the spread, and of ten a lax one for a difference of means (at +-6 %
# a seed, ten seeds' range is ~19 %, wide enough to pass a real 15 % offset).
DELAY_Z = 3.0
# Near saturation (queueing sets the delay): at least this many seeds per side. On a two-way 1 kHz
# case near the medium's capacity NS2's median delay spread over 10 seeds as 25.85 +- 1.60 ms
# (dcf 26.78 +- 0.96, loss 21.7 and 21.9 %): three seeds could not tell that from an offset.
SATURATED_SEEDS = 10
NEAR_SATURATION = 0.8  # of the medium, shared by the sending directions (netem.channel_sim.medium_load)
MIN_DELIVERED = 20  # fewer deliveries (over all seeds) on either side: no median delay to compare

# Table VI's S5 radio (n = 3.0, Pt = 30 mW, Pmin = CS = -70 dBm) puts ~0 % to ~100 % frame loss
# between 25 m and 70 m, far below the 600 m where NS2's ACK timeout (2 us of propagation slack
# each way) stops holding. Both MACs keep RTS off (the paper's RTSThreshold 10000).
BASE = ("S5", "--set", "channel.model=dcf", "--set", "traffic.payload_B=50")
PAPER_MAC: tuple[str, ...] = ()  # Table IV: CW 1-31, SRL 2, LRL 1, 11 Mbit/s DATA, 1 Mbit/s ACK
# NS2's own contention window and retry limits (CW 31-1023, SRL 7, LRL 4), with the paper's rates
# and RTS still off (dcf has no RTS/CTS, and NS2's 1 Mbit/s default would not carry 1 kHz)
NS2_MAC = tuple(a for k in ("cw_min", "cw_max", "short_retry_limit", "long_retry_limit")
                for a in ("--set", f"channel.mac.{k}={NS2_DEFAULTS[k]}"))
MACS = {"paper": PAPER_MAC, "ns2": NS2_MAC}


class Command(Protocol):
    """``teleop channel`` as functions of its argument list (without the word ``channel``)."""

    def scenario(self, argv: list[str]) -> Any:
        """The resolved scenario (testbed.scenario.Scenario) the command would run."""

    def summary(self, argv: list[str]) -> tuple[dict[str, Any], Any]:
        """What the command computes: its JSON summary and its run (netem.channel_sim.ChannelRun)."""


@dataclass(frozen=True)
class Case:
    name: str
    options: tuple[str, ...]  # teleop channel options, without --seed / --duration / the stop

    def argv(self, seed: int, duration_s: float) -> list[str]:
        return [*self.options, "--seed", str(seed), "--duration", repr(float(duration_s)), "--ns2-stop",
                "--drain", repr(DRAIN_S)]

    @property
    def command(self) -> str:
        return "teleop channel " + " ".join(self.options)

    def scenario(self, cmd: Command, seed: int, duration_s: float) -> Any:
        """The scenario the command resolves these options to: what NS2 is given too."""
        return cmd.scenario(self.argv(seed, duration_s))

    def setup(self, cmd: Command, seed: int, duration_s: float) -> Ns2Setup:
        return Ns2Setup.from_scenario(self.scenario(cmd, seed, duration_s), seed, DRAIN_S, label=self.name)

    @property
    def describe(self) -> str:
        return " ".join(o for o in self.options[len(BASE):] if o != "--set") or "(base)"


def case(name: str, *sets: str, mac: str = "paper", rate: float = 1000.0, ways: str = "both",
         phase: float = 0.5) -> Case:
    opts = [*BASE, *MACS[mac], "--rate-hz", f"{rate:g}", "--set", f"traffic.directions={ways}",
            "--set", f"traffic.slave_phase={phase:g}"]
    for s in sets:
        opts += ["--set", s]
    return Case(name, tuple(opts))


def _d(d: float) -> str:
    return f"channel.radio.d_m={d:g}"


CASES: tuple[Case, ...] = (
    # Table IV's MAC, one way, the distance from no loss to most frames lost: at 1 kHz the retries
    # of a lossy link saturate the station, at 250 Hz they fit
    case("paper-1w-1k-25m", _d(25), ways="m2s"),
    case("paper-1w-1k-40m", _d(40), ways="m2s"),
    case("paper-1w-1k-50m", _d(50), ways="m2s"),
    case("paper-1w-1k-70m", _d(70), ways="m2s"),
    case("paper-1w-250-50m", _d(50), rate=250, ways="m2s"),
    case("paper-s2m-1k-45m", _d(45), ways="s2m"),
    # two way: the twin's phase (0.5) and both stations at the same instants (0: CWMin 1 collides);
    # 1 kHz both ways needs ~127 % of the medium with the default 78 B IP packet
    case("paper-2w-1k-25m", _d(25)),
    case("paper-2w-1k-40m", _d(40)),
    case("paper-2w-1k-25m-ph0", _d(25), phase=0.0),
    case("paper-2w-1k-45m-ph0", _d(45), phase=0.0),
    case("paper-2w-250-25m-ph0-s6", _d(25), "channel.radio.sigma_dB=6", rate=250, phase=0.0),
    case("paper-2w-500-45m", _d(45), rate=500),
    case("paper-2w-250-40m-s8", _d(40), "channel.radio.sigma_dB=8", rate=250),
    case("paper-1w-250-45m-s2", _d(45), "channel.radio.sigma_dB=2", rate=250, ways="m2s"),
    case("paper-2w-1k-120m-n2.3", _d(120), "channel.radio.n=2.3", "channel.radio.pt_mW=60"),
    case("paper-1w-250-30m-n3.5", _d(30), "channel.radio.n=3.5", rate=250, ways="m2s"),
    case("paper-1w-1k-45m-ip50", _d(45), "traffic.payload_B=22", ways="m2s"),
    # saturated: the 0.2 ms interval of Table IV
    case("paper-1w-5k-25m", _d(25), rate=5000, ways="m2s"),
    case("paper-2w-5k-30m", _d(30), rate=5000),
    # NS2's own MAC defaults (CW 31-1023, SRL 7, LRL 4; 11 Mbit/s, RTS off)
    case("ns2-1w-250-40m", _d(40), mac="ns2", rate=250, ways="m2s"),
    case("ns2-1w-1k-45m", _d(45), mac="ns2", ways="m2s"),
    case("ns2-2w-100-45m", _d(45), mac="ns2", rate=100),
    case("ns2-2w-1k-25m-ph0", _d(25), mac="ns2", phase=0.0),
    case("ns2-2w-1k-45m", _d(45), mac="ns2"),
    case("ns2-2w-250-50m-s6", _d(50), "channel.radio.sigma_dB=6", mac="ns2", rate=250),
    case("ns2-2w-5k-30m", _d(30), mac="ns2", rate=5000),
)


def stations_set(n: int, traffic: str = "cbr") -> str:
    """n background stations at the midpoint sending 1000-byte frames to the master (25 Hz each)."""
    rate = ", rate_hz: 25" if traffic == "cbr" else ""
    return f"channel.stations=[{{count: {n}, traffic: {traffic}{rate}, packet_B: 1000}}]"


# Contention (issue 30): the teleoperation flows with 1, 2, 5 and 10 background stations on the
# medium, one way and two, judged by the same rule; a table of their own (the one above stays).
CONTENTION_CASES: tuple[Case, ...] = (
    *(case(f"bg{n}-ns2-1w-250-30m", _d(30), stations_set(n), mac="ns2", rate=250, ways="m2s") for n in (1, 2, 5, 10)),
    *(case(f"bg{n}-ns2-2w-250-30m", _d(30), stations_set(n), mac="ns2", rate=250) for n in (1, 2, 5, 10)),
    # a lossy link (40 m: NS2's 7 copies and 1023-slot windows fill the queue), with contention
    case("bg2-ns2-1w-250-40m", _d(40), stations_set(2), mac="ns2", rate=250, ways="m2s"),
    case("bg10-ns2-2w-250-40m", _d(40), stations_set(10), mac="ns2", rate=250),
    case("bg2-paper-2w-250-30m", _d(30), stations_set(2), rate=250),
    case("bgsat2-ns2-1w-100-30m", _d(30), stations_set(2, "saturated"), mac="ns2", rate=100, ways="m2s"),
)
# the speed benchmark's contention case (bench/bench_channel.py): ten saturated stations; not judged
# (the teleoperation flows get a twelfth of the medium each: their delay is all queueing)
BENCH_CONTENTION = case("bgsat10-ns2-2w-250-30m", _d(30), stations_set(10, "saturated"), mac="ns2", rate=250)
QUICK = ("paper-1w-1k-50m", "paper-2w-1k-25m-ph0", "paper-1w-5k-25m", "ns2-2w-1k-45m")
# the small stored NS2 result (tests/data/ns2/) that the tests compare against without `ns`
STORED = ("paper-1w-1k-50m", "paper-2w-1k-25m-ph0", "paper-1w-5k-25m")


def explore_cases(n: int, seed: int) -> list[Case]:
    """``n`` configurations drawn at random (reproducibly from ``seed``), none of them the table's:
    n in [2, 4], sigma in [1, 10] dB, Pt in [5, 100] mW, a rate from 100 Hz to 5 kHz, one way or
    two (either phase), Table IV's MAC or NS2's, and the distance that gives an Eq. 5 frame loss
    drawn in [0, 0.9] -- so most configurations lose something and some saturate."""
    from netem.propagation import mean_rx_dbm

    rng = random.Random(seed)
    out = []
    for i in range(n):
        nn = round(rng.uniform(2.0, 4.0), 2)
        sigma = round(rng.uniform(1.0, 10.0), 1)
        pt = round(rng.uniform(5.0, 100.0), 1)
        rate = rng.choice((100, 250, 400, 500, 1000, 2000, 2500, 5000))
        ways = rng.choice(("both", "both", "m2s", "s2m"))
        phase = rng.choice((0.0, 0.5, round(rng.uniform(0, 1), 2) % 1))
        mac = rng.choice(("paper", "ns2"))
        p = rng.uniform(0.0, 0.9)
        target = -70.0 - sigma * NormalDist().inv_cdf(max(p, 1e-4))  # mean Rx power giving loss p
        at_1m = mean_rx_dbm(pt, 2.0, 2.0, 2.4e9, 1.0, 1.0, nn, 1.0)
        d = round(min(500.0, max(2.0, 10 ** ((at_1m - target) / (10 * nn)))), 1)
        out.append(case(f"x{i + 1:02d}-{mac}-{ways}-{rate}-{d:g}m", _d(d), f"channel.radio.n={nn}",
                        f"channel.radio.sigma_dB={sigma}", f"channel.radio.pt_mW={pt}", mac=mac, rate=rate,
                        ways=ways, phase=phase))
    return out


@dataclass
class DirResult:
    """The per-direction numbers both NS2 and dcf runs reduce to."""

    sent: int
    delivered: int
    queue_drops: int
    mac_drops: int
    delays_s: np.ndarray = field(repr=False)
    arp_drops: int = 0

    @property
    def loss(self) -> float:
        return 1.0 - self.delivered / self.sent if self.sent else math.nan

    def p50_ms(self) -> float:
        return float(np.median(self.delays_s)) * 1e3 if len(self.delays_s) else math.nan

    @classmethod
    def from_flow(cls, ft) -> DirResult:  # ft: netem.ns2.trace.FlowTrace
        mac = ft.sent - ft.delivered - ft.queue_drops - ft.arp_drops
        return cls(ft.sent, ft.delivered, ft.queue_drops, mac, ft.delays_s(), ft.arp_drops)


@dataclass
class CommandRun:
    load_s: float  # the command's model build and cache load
    run_s: float  # the command's run (the model alone)
    dirs: dict[str, DirResult]


def run_command(c: Case, cmd: Command, seed: int, duration_s: float) -> CommandRun:
    """What ``teleop channel <case options> --seed N --duration D --ns2-stop --drain 0.25`` computes,
    reduced to the comparison's numbers (the queued frames at the stop count as not delivered)."""
    summary, res = cmd.summary(c.argv(seed, duration_s))
    dirs = {}
    for d in res.t_offer_s:
        st = res.model.stats[d]
        mac = st.lost.get("retries", 0) + st.lost.get("collision", 0)
        dirs[d.label] = DirResult(st.offered, st.delivered, st.lost.get("queue", 0), mac, np.asarray(st.delay_s))
    return CommandRun(summary["load_s"], summary["run_s"], dirs)


@dataclass
class Side:
    """One simulator's runs of one case: per seed, per direction."""

    runs: list[dict[str, DirResult]] = field(default_factory=list)
    wall_s: list[float] = field(default_factory=list)

    def losses(self, d: str) -> np.ndarray:
        return np.array([r[d].loss for r in self.runs])

    def p50s_ms(self, d: str) -> np.ndarray:
        return np.array([r[d].p50_ms() for r in self.runs])

    def delivered(self, d: str) -> int:
        return sum(r[d].delivered for r in self.runs)

    def share(self, d: str, what: str) -> float:
        sent = sum(r[d].sent for r in self.runs)
        lost = sum(getattr(r[d], what) for r in self.runs)
        return lost / sent if sent else math.nan


def delay_criterion(ns2_p50s_ms: Sequence[float] | np.ndarray,
                    dcf_p50s_ms: Sequence[float] | np.ndarray) -> dict[str, Any]:
    """The median-delay rule on the two sides' per-seed medians (ms; NaN: a seed with no delivery,
    left out): the mean of each, their difference, and the bound ``max(DELAY_TOL * NS2's mean,
    DELAY_Z * se)``, ``se = s * sqrt(1 / n_ns2 + 1 / n_dcf)`` with ``s`` NS2's sample standard
    deviation over its seeds -- what the difference of two means of ``n`` seeds each moves by
    when the model draws from NS2's distribution."""
    pn = np.asarray(ns2_p50s_ms, dtype=float)
    pd = np.asarray(dcf_p50s_ms, dtype=float)
    pn, pd = pn[np.isfinite(pn)], pd[np.isfinite(pd)]
    p50_n = float(pn.mean()) if len(pn) else math.nan
    p50_d = float(pd.mean()) if len(pd) else math.nan
    se = float(pn.std(ddof=1)) * math.sqrt(1 / len(pn) + 1 / len(pd)) if len(pn) > 1 and len(pd) else 0.0
    bound = max(DELAY_TOL * p50_n, DELAY_Z * se) if math.isfinite(p50_n) else math.nan
    dd = p50_d - p50_n
    return {"ns2_p50_ms": p50_n, "dcf_p50_ms": p50_d, "d_p50_ms": dd, "p50_se_ms": se, "p50_bound_ms": bound,
            "ok": bool(abs(dd) <= bound + 1e-12)}


@dataclass
class Row:
    case: Case
    direction: str
    ns2: Side
    dcf: Side

    def verdict(self) -> dict[str, Any]:
        d = self.direction
        ln, ld = self.ns2.losses(d) * 100, self.dcf.losses(d) * 100
        loss_bound = max(LOSS_TOL_PP, float(np.ptp(ln)) if len(ln) > 1 else 0.0)
        dl = float(ld.mean() - ln.mean())
        delay = delay_criterion(self.ns2.p50s_ms(d), self.dcf.p50s_ms(d))
        p50_n, p50_d, dd, delay_bound = (delay[k] for k in ("ns2_p50_ms", "dcf_p50_ms", "d_p50_ms", "p50_bound_ms"))
        loss_ok = abs(dl) <= loss_bound + 1e-9
        delay_na = min(self.ns2.delivered(d), self.dcf.delivered(d)) < MIN_DELIVERED
        delay_ok = delay_na or delay["ok"]
        return {
            "ns2_loss": float(ln.mean()), "ns2_loss_min": float(ln.min()), "ns2_loss_max": float(ln.max()),
            "dcf_loss": float(ld.mean()), "dcf_loss_min": float(ld.min()), "dcf_loss_max": float(ld.max()),
            "d_loss_pp": dl, "loss_bound_pp": loss_bound, "loss_ok": bool(loss_ok),
            "ns2_queue": self.ns2.share(self.direction, "queue_drops") * 100,
            "ns2_mac": self.ns2.share(self.direction, "mac_drops") * 100,
            "ns2_arp": self.ns2.share(self.direction, "arp_drops") * 100,
            "dcf_queue": self.dcf.share(self.direction, "queue_drops") * 100,
            "dcf_mac": self.dcf.share(self.direction, "mac_drops") * 100,
            "ns2_p50_ms": p50_n, "dcf_p50_ms": p50_d, "d_p50_ms": dd, "p50_bound_ms": delay_bound,
            "delay_ok": bool(delay_ok), "delay_na": bool(delay_na), "seeds": (len(self.ns2.runs), len(self.dcf.runs)),
        }

    @property
    def ok(self) -> bool:
        v = self.verdict()
        return v["loss_ok"] and v["delay_ok"]


def near_saturation(c: Case, cmd: Command, duration_s: float, *sides: Side) -> bool:
    """Whether queueing sets the case's delay: the traffic needs NEAR_SATURATION of the medium or
    more (an estimate that ignores collisions), or either side's runs so far dropped a packet at
    the interface queue (the queue filled: whatever the estimate said)."""
    from netem.channel_sim import medium_load

    scn = c.scenario(cmd, 1, duration_s)
    directions = 2 if scn.traffic.directions == "both" else 1
    if medium_load(scn.channel, scn.traffic.rate_hz, directions)["shared"] >= NEAR_SATURATION:
        return True
    return any(r.queue_drops > 0 for side in sides for run in side.runs for r in run.values())


def run_case(c: Case, cmd: Command, seeds: Sequence[int], duration_s: float,
             ns2: Callable[[Ns2Setup], tuple[float, dict[str, DirResult]]] | None,
             stored: Side | None = None, saturated_seeds: int = SATURATED_SEEDS) -> list[Row]:
    """NS2 side from ``ns2`` (a runner) or from ``stored``; the command's side always run here.
    A case near saturation (`near_saturation`) that ``seeds`` leave short of ``saturated_seeds``
    runs the next seeds too, on both sides (not with a stored NS2 side: it has the seeds it has)."""
    ns_side = stored if stored is not None else Side()
    dcf_side = Side()

    def one(seed: int) -> None:
        if stored is None:
            assert ns2 is not None
            wall, dirs = ns2(c.setup(cmd, seed, duration_s))
            ns_side.runs.append(dirs)
            ns_side.wall_s.append(wall)
        r = run_command(c, cmd, seed, duration_s)
        dcf_side.runs.append(r.dirs)
        dcf_side.wall_s.append(r.run_s)

    for seed in seeds:
        one(seed)
    short = saturated_seeds - len(seeds)
    if stored is None and seeds and short > 0 and near_saturation(c, cmd, duration_s, ns_side, dcf_side):
        for seed in range(max(seeds) + 1, max(seeds) + 1 + short):
            one(seed)
    return [Row(c, d, ns_side, dcf_side) for d in dcf_side.runs[0]]


def warm_up(cmd: Command) -> None:
    """Load (or compile) the dcf kernel once, so no timed run pays for it."""
    run_command(CASES[0], cmd, 1, 0.01)


def ns2_runner(setup: Ns2Setup) -> tuple[float, dict[str, DirResult]]:
    from netem.ns2.runner import run_ns2

    r = run_ns2(setup)
    return r.wall_s, {d: DirResult.from_flow(r.flows[d]) for d in setup.directions}


# --- output -------------------------------------------------------------------------------------

def markdown_table(rows: list[Row]) -> str:
    head = ("| case | dir | NS2 loss % (min-max) | dcf loss % (min-max) | diff pp (bound) | "
            "NS2 queue/mac/arp % | dcf queue/mac % | NS2 p50 ms | dcf p50 ms | diff % (bound) | seeds | ok |")
    sep = "|" + "---|" * 12
    out = [head, sep]
    for r in rows:
        v = r.verdict()
        p50_rel = v["d_p50_ms"] / v["ns2_p50_ms"] * 100 if v["ns2_p50_ms"] else math.nan
        bound_rel = v["p50_bound_ms"] / v["ns2_p50_ms"] * 100 if v["ns2_p50_ms"] else math.nan
        ok = "yes" if v["loss_ok"] and v["delay_ok"] else ("NO (loss)" if not v["loss_ok"] else "NO (delay)")
        if v["delay_na"] and v["loss_ok"]:
            ok = "yes (delay n/a)"
        arp = f" / {v['ns2_arp']:.1f}" if v["ns2_arp"] else " / 0"
        out.append(
            f"| {r.case.name} | {r.direction} "
            f"| {v['ns2_loss']:.2f} ({v['ns2_loss_min']:.1f}-{v['ns2_loss_max']:.1f}) "
            f"| {v['dcf_loss']:.2f} ({v['dcf_loss_min']:.1f}-{v['dcf_loss_max']:.1f}) "
            f"| {v['d_loss_pp']:+.2f} ({v['loss_bound_pp']:.1f}) "
            f"| {v['ns2_queue']:.1f} / {v['ns2_mac']:.1f}{arp} | {v['dcf_queue']:.1f} / {v['dcf_mac']:.1f} "
            f"| {v['ns2_p50_ms']:.4g} | {v['dcf_p50_ms']:.4g} | {p50_rel:+.2f} ({bound_rel:.1f}) "
            f"| {v['seeds'][0]} | {ok} |"
        )
    return "\n".join(out)


def cases_table(cases: Sequence[Case]) -> str:
    out = ["| case | `teleop channel` options (besides `--seed N --duration D --ns2-stop --drain 0.25`) |",
           "|---|---|"]
    out += [f"| {c.name} | `{' '.join(c.options)}` |" for c in cases]
    return "\n".join(out)


def speed_table(results: list[tuple[Case, list[Row]]]) -> str:
    out = ["| case | NS2 s/run | teleop channel run_s | NS2 / run_s |", "|---|---|---|---|"]
    tot = [0.0, 0.0]
    for c, rows in results:
        ns_side, dcf_side = rows[0].ns2, rows[0].dcf
        n = float(np.mean(ns_side.wall_s)) if ns_side.wall_s else math.nan
        d = float(np.mean(dcf_side.wall_s))
        tot[0] += n
        tot[1] += d
        out.append(f"| {c.name} | {n:.3f} | {d:.3f} | {n / d:.2f} |")
    n, d = tot
    out.append(f"| **all cases** | {n:.3f} | {d:.3f} | {n / d:.2f} |")
    return "\n".join(out)


# --- the stored NS2 result (tests/data/ns2) -------------------------------------------------------

def to_json(results: list[tuple[Case, list[Row]]], seeds: Sequence[int], duration_s: float) -> dict[str, Any]:
    cases = []
    for c, rows in results:
        side = rows[0].ns2
        cases.append({
            "case": {"name": c.name, "options": list(c.options)},
            "runs": [{d: {"sent": r.sent, "delivered": r.delivered, "queue_drops": r.queue_drops,
                          "mac_drops": r.mac_drops, "arp_drops": r.arp_drops, "p50_ms": r.p50_ms()}
                      for d, r in run.items()} for run in side.runs],
            "wall_s": side.wall_s,
        })
    return {"generator": "teleop ns2 store", "ns": "NS2 2.35 (Debian ns2 2.35+dfsg)",
            "seeds": list(seeds), "duration_s": duration_s, "drain_s": DRAIN_S, "cases": cases}


class _Stored(DirResult):
    """A DirResult rebuilt from JSON: the median delay is stored, not the delays."""

    def __init__(self, d: dict[str, Any]) -> None:
        super().__init__(d["sent"], d["delivered"], d["queue_drops"], d["mac_drops"], np.array([]),
                         d.get("arp_drops", 0))
        self._p50 = d["p50_ms"]

    def p50_ms(self) -> float:
        return math.nan if self._p50 is None else float(self._p50)


def load_stored(path: str) -> tuple[dict[str, Any], list[tuple[Case, Side]]]:
    """The stored NS2 runs, each with the command options they were made for."""
    with open(path) as fh:
        data = json.load(fh)
    out = []
    for c in data["cases"]:
        side = Side([{d: _Stored(v) for d, v in run.items()} for run in c["runs"]], list(c["wall_s"]))
        out.append((Case(c["case"]["name"], tuple(c["case"]["options"])), side))
    return data, out
