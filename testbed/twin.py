"""The virtual-time twin: master, channel and slave cores wired together without sockets.

Time jumps from one deadline to the next (trio's MockClock idea), so a trial runs as fast as the
CPU allows; the cores are the very objects the real-time processes run. Order of work at one
instant t (documented because it decides a tick of latency): due deliveries, then the master's
tick, then the slave's tick; a zero-delay packet offered at t is delivered at t. The slave ticks
``traffic.slave_phase`` (half) a period after the master, so its tick at t + P/2 uses x_m(t) and
the master's tick at t + P the slave's reply from t + P/2 -- the same information flow as the
real-time testbed, where a loopback packet takes ~0.1-0.2 ms.
Instants closer than ``SIMULTANEOUS_S`` count as one: t0 + 5 ms of delay and the tick k*1 ms that
it lands on differ only by float rounding, and must not slip a whole tick apart.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.rng import stream
from common.traffic import SIMULTANEOUS_S, TrafficParams
from master.core import MASTER_TRACE_COLUMNS, MasterCore
from master.operator import intentions, make_source
from master.recording import driver_label
from netem.channel_sim import build_model
from netem.fates import FateLog, NullFateLog
from netem.link import ChannelModel, Delivery, Direction, DirectionStats, Frame
from slave.core import SLAVE_TRACE_COLUMNS, SlaveCore
from slave.plant import Plant, warm_up
from testbed.energy import EnergyAccumulator, EnergyAudit, audit, judged
from testbed.heap import keep_freed_memory
from testbed.indices import IndexAccumulator, Indices, check_trial_length, compute_indices, short_trial_warning
from testbed.scenario import Scenario


@dataclass
class Cores:
    master: MasterCore
    slave: SlaveCore
    channel: ChannelModel
    traffic: TrafficParams


@dataclass
class TrialResult:
    scenario: Scenario
    seed: int
    duration_s: float
    master: dict[str, np.ndarray]
    slave: dict[str, np.ndarray]
    stats: dict[Direction, DirectionStats]
    indices: Indices
    region: str
    wall_s: float
    extra: dict = field(default_factory=dict)
    energy: EnergyAudit | None = None

    def loss(self) -> dict[str, float]:
        return {d.label: self.stats[d].loss_ratio for d in Direction}

    def summary(self) -> dict:
        th = self.scenario.indices.thresholds
        return {
            "scenario": self.scenario.name,
            "seed": self.seed,
            "duration_s": self.duration_s,
            "channel": self.scenario.channel.model,
            "scheme": {"name": self.scenario.control.scheme, "loss_handling": self.scenario.control.loss_handling},
            "indices": self.indices.as_dict(),
            "region": self.region,
            "binding": self.extra.get("binding") or self.indices.binding(th),
            "loss": self.loss(),
            "send": self.extra.get("send"),
            "packets": {d.label: {"offered": s.offered, "delivered": s.delivered, "lost": dict(s.lost)}
                        for d, s in self.stats.items()},
            "energy": self.energy.as_dict() if self.energy is not None else None,
            "indices_aligned": self.extra.get("indices_aligned"),
            "warning": short_trial_warning(self.duration_s, self.scenario.indices),
            "wall_s": self.wall_s,
            "realtime_factor": self.duration_s / self.wall_s if self.wall_s > 0 else None,
        }


def build_cores(scn: Scenario, seed: int, record: bool = True, record_fates: bool = False) -> Cores:
    period = scn.traffic.period_s
    source = make_source(scn.operator, scn.spring, stream(seed, "operator"))
    master = MasterCore(scn.control, scn.master, source, period, record=record)
    slave = SlaveCore(scn.control, Plant(scn.plant), period, t0_s=scn.traffic.slave_t0_s, record=record)
    channel = build_model(scn.channel, seed, scn.traffic.rate_hz)
    if not record_fates and isinstance(getattr(channel, "fates", None), FateLog):
        channel.fates = NullFateLog()  # type: ignore[attr-defined]
    return Cores(master, slave, channel, scn.traffic)


def run_cores(cores: Cores, t_end_s: float, planned: bool = True) -> None:
    """Step the three cores in virtual time until ``t_end_s`` (exclusive).

    Both cores tick at their own instants; a tick offers its datagram, at that instant, only if
    ``traffic.directions`` says its direction sends (a silent station still ticks: the master
    renders, the slave's plant moves). A channel that can decide fates ahead of time (``plan``:
    the per-packet models, whose fates do not depend on the payload) has every tick's fate decided
    at once here, and the loop only moves the cores and hands over deliveries; any other channel
    is driven through offer / advance (`_run_offered`). Both give the same trial to the last bit
    (tests/test_twin_speed.py); ``planned=False`` forces the second.
    """
    # the deadband codec decides at each tick whether it sends: nothing to plan ahead
    codec = getattr(getattr(cores.master, "c", None), "send", "every_tick") == "deadband"
    plan = getattr(cores.channel, "plan", None) if planned and not codec else None
    if plan is None:
        _run_offered(cores, t_end_s)
    else:
        _run_planned(cores, t_end_s, plan)


def _run_offered(cores: Cores, t_end_s: float) -> None:
    """The loop through the ChannelModel interface. It is the twin's whole overhead (a 10 s trial
    is ~30 000 passes), so it is written for speed: bound methods in locals, comparisons instead
    of min()."""
    master, slave, channel = cores.master, cores.slave, cores.channel
    m2s, s2m = Direction.M2S, Direction.S2M
    payload_B = cores.traffic.payload_B
    send_m, send_s = cores.traffic.sends("m2s"), cores.traffic.sends("s2m")

    def deliver(dvs: list[Delivery]) -> None:
        for dv in dvs:
            f = dv.frame
            if f.direction is m2s:
                slave.on_master_state(f.payload, dv.t_s)  # type: ignore[arg-type]
            else:
                master.on_slave_state(f.payload, dv.t_s)  # type: ignore[arg-type]

    def pump(t: float) -> None:
        tc = channel.next_deadline_s()
        if tc is not None and tc <= t + SIMULTANEOUS_S:
            deliver(channel.advance(t + SIMULTANEOUS_S))

    eps = SIMULTANEOUS_S
    t_stop = t_end_s - eps  # k * period can land a rounding error short of the end: not a tick
    next_deadline, advance, offer = channel.next_deadline_s, channel.advance, channel.offer
    master_tick, slave_tick = master.tick, slave.tick
    while True:
        tm = master.next_deadline_s()
        ts = slave.next_deadline_s()
        tc = next_deadline()
        t = tm if tm < ts else ts
        if tc is not None and tc < t:
            t = tc
        if t >= t_stop:
            break
        te = t + eps
        if tc is not None and tc <= te:
            deliver(advance(te))
        # Each core is handed its own deadline, not the pass's instant: a delivery a rounding error
        # before a tick opens the pass, and the real-time shells tick on the deadline itself.
        if tm <= te:
            msg = master_tick(tm)
            if send_m and msg is not None:  # None: the send policy kept it home
                offer(Frame(m2s, msg.seq, tm, payload_B, msg), tm)  # at the tick's own instant
                pump(t)  # a zero-delay frame reaches the slave before its tick at this instant
        if ts <= te:
            smsg = slave_tick(ts)
            if send_s and smsg is not None:
                offer(Frame(s2m, smsg.seq, ts, payload_B, smsg), ts)
            # a zero-delay reply is delivered at the top of the next pass, still at instant t


Upcoming = tuple[np.ndarray, int]  # a core's `upcoming_ticks`: the instants, the first one's seq


def _plan_ticks(cores: Cores, t_end_s: float, plan, ticks: tuple[Upcoming, Upcoming] | None = None,
                alternating: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Every fate of the ticks before ``t_end_s``, decided now in the order the loop would offer
    them (time order, the master's first at equal instants): per core, each tick's delivery time
    (NaN: lost or not sent). ``ticks``: the two cores' `upcoming_ticks`, when the caller has them;
    ``alternating``: they alternate master, slave, master, ... (`_alternate`). Where no fate is
    recorded, a direction at a time (`_plan_each`)."""
    tr = cores.traffic
    (tm, km), (ts, ks) = ticks or (cores.master.upcoming_ticks(t_end_s), cores.slave.upcoming_ticks(t_end_s))
    send_m, send_s = tr.sends("m2s"), tr.sends("s2m")
    if isinstance(getattr(cores.channel, "fates", None), NullFateLog):
        return _plan_each(plan, ((tm, km) if send_m else None, (ts, ks) if send_s else None), (len(tm), len(ts)))
    tm_tx, ts_tx = tm if send_m else tm[:0], ts if send_s else ts[:0]
    n_m, n_s = len(tm_tx), len(ts_tx)
    pos_m, pos_s = _offer_positions(tm_tx, ts_tx, alternating)
    t, d, seq = np.empty(n_m + n_s), np.empty(n_m + n_s, dtype=np.int64), np.empty(n_m + n_s, dtype=np.int64)
    for pos, tk, direction, k0 in ((pos_m, tm_tx, Direction.M2S, km), (pos_s, ts_tx, Direction.S2M, ks)):
        t[pos] = tk
        d[pos] = int(direction)
        seq[pos] = k0 + np.arange(len(tk))
    td = plan(d, seq, t, at={Direction.M2S: pos_m, Direction.S2M: pos_s}) if send_m or send_s else t
    # a silent core's ticks are all NaN: nothing sent
    return (np.ascontiguousarray(td[pos_m]) if send_m else np.full(len(tm), np.nan),
            np.ascontiguousarray(td[pos_s]) if send_s else np.full(len(ts), np.nan))


def _plan_each(plan, ticks: tuple[Upcoming | None, Upcoming | None], n: tuple[int, int],
               ) -> tuple[np.ndarray, np.ndarray]:
    """`_plan_ticks` where no fate is recorded, a direction at a time (None: it does not send):
    the same fates, because a model's plan goes through its frames a direction at a time anyway
    (M2S first: netem/models/simple.py) and its draws, delay line and schedules are per direction
    (netem/fate_table.py plans so too). Only the fate records' order needs the two interleaved,
    and the merged arrays (three of both cores' ticks: fresh memory, faulted in page by page) cost
    ~0.2 ms of a 10 s trial."""
    out = []
    for d, tk, n_d in zip((Direction.M2S, Direction.S2M), ticks, n, strict=True):
        if tk is None:
            out.append(np.full(n_d, np.nan))  # a silent core's ticks: nothing sent
            continue
        t, k0 = tk
        other = Direction.S2M if d is Direction.M2S else Direction.M2S
        out.append(plan(np.broadcast_to(np.int64(d), len(t)), k0 + np.arange(len(t)), t,
                        at={d: slice(0, len(t)), other: slice(0, 0)}))
    return out[0], out[1]


def _offer_positions(tm: np.ndarray, ts: np.ndarray, alternating: bool,
                     ) -> tuple[slice | np.ndarray, slice | np.ndarray]:
    """Where each master and each slave tick falls in the offer order (time order, the master's
    first at equal instants) of the two ascending tick arrays: a merge, not a sort. Before master
    tick i come its i predecessors and the slave's ticks strictly earlier; before slave tick j its
    j predecessors and the master's ticks at or before it. Alternating ticks (and one core's
    alone) are in a known order: the positions are slices."""
    if not len(ts) or not len(tm):
        return slice(0, len(tm)), slice(len(tm), len(tm) + len(ts))
    if alternating:
        return slice(0, None, 2), slice(1, None, 2)
    return (np.arange(len(tm)) + np.searchsorted(ts, tm, "left"),
            np.arange(len(ts)) + np.searchsorted(tm, ts, "right"))


def _run_planned(cores: Cores, t_end_s: float, plan) -> None:
    """`_run_offered`'s loop, step for step, with the fates decided by `_plan_ticks` up front: a
    delivered datagram waits in a FIFO per direction as (delivery time, offer time, message) and
    is handed to the far core when due, as the model's delay line would; at the end the model
    counts what was delivered and queues back what is still in flight."""
    master, slave, channel = cores.master, cores.slave, cores.channel
    line = channel.line  # type: ignore[attr-defined]
    ticks = master.upcoming_ticks(t_end_s), slave.upcoming_ticks(t_end_s)
    if line.immediate and _alternate(ticks[0][0], ticks[1][0]):
        _run_alternating(cores, t_end_s, plan, ticks)
        return
    td_m, td_s = (a.tolist() for a in _plan_ticks(cores, t_end_s, plan, ticks))
    qm: deque[tuple[float, float, object]] = deque()
    qs: deque[tuple[float, float, object]] = deque()
    for q, held in zip((qm, qs), line.take_pending(), strict=True):  # in flight from the last call
        q.extend((dv.t_s, dv.frame.t_offer_s, dv.frame.payload) for dv in held)
    delays_m: list[float] = []
    delays_s: list[float] = []
    on_m, on_s = slave.on_master_state, master.on_slave_state
    inf = math.inf
    eps = SIMULTANEOUS_S

    def deliver(te: float) -> None:  # everything due by te, in time order, m2s first at ties
        while True:
            hm = qm[0][0] if qm else inf
            hs = qs[0][0] if qs else inf
            if hm <= te and hm <= hs:
                t, t0, msg = qm.popleft()
                on_m(msg, t)  # type: ignore[arg-type]
                delays_m.append(t - t0)
            elif hs <= te:
                t, t0, msg = qs.popleft()
                on_s(msg, t)  # type: ignore[arg-type]
                delays_s.append(t - t0)
            else:
                return

    t_stop = t_end_s - eps
    master_tick, slave_tick = master.tick, slave.tick
    i = j = 0
    while True:
        tm = master.next_deadline_s()
        ts = slave.next_deadline_s()
        t = tm if tm < ts else ts
        if qm and qm[0][0] < t:
            t = qm[0][0]
        if qs and qs[0][0] < t:
            t = qs[0][0]
        if t >= t_stop:
            break
        te = t + eps
        if (qm and qm[0][0] <= te) or (qs and qs[0][0] <= te):
            deliver(te)
        if tm <= te:
            msg = master_tick(tm)  # its own deadline, as in _run_offered and the real-time shells
            td = td_m[i]
            i += 1
            if td == td:  # delivered (NaN: lost or not sent)
                qm.append((td, tm, msg))
                if td <= te:  # a zero-delay frame reaches the slave before its tick at this instant
                    deliver(te)
        if ts <= te:
            smsg = slave_tick(ts)
            td = td_s[j]
            j += 1
            if td == td:
                qs.append((td, ts, smsg))
                if td <= te:  # what _run_offered delivers at the top of its next pass, still at t
                    deliver(te)
    _settle_planned(cores, qm, qs, delays_m, delays_s)


#: `_run_alternating` runs compiled (testbed/twin_loop.py); False: the Python loop, which a test
#: holds it to, bit for bit
COMPILED_LOOP = True


def _run_alternating(cores: Cores, t_end_s: float, plan, ticks: tuple[Upcoming, Upcoming]) -> None:
    """`_run_planned` when the channel adds no delay (phy, bernoulli, ideal without delay_s or
    jitter: S1-S8) and the ticks alternate master, slave, master, ... (`_alternate`; any phase in
    [0, 1)): a delivered datagram reaches the far core at its own tick instant, before anything
    later happens, so there is nothing to queue and no instant to compare -- the loop is the two
    cores' ticks, each at its own instant (both at the same one when the phase is 0)."""
    master, slave = cores.master, cores.slave
    (tm, _), (ts, _) = ticks
    td_arr_m, td_arr_s = _plan_ticks(cores, t_end_s, plan, ticks, alternating=True)
    if COMPILED_LOOP and isinstance(master, MasterCore) and isinstance(slave, SlaveCore):  # not a stand-in
        _run_alternating_compiled(cores, tm, ts, td_arr_m, td_arr_s)
        return
    td_m, td_s = td_arr_m.tolist(), td_arr_s.tolist()
    on_m, on_s = slave.on_master_state, master.on_slave_state
    master_tick, slave_tick = master.tick, slave.tick
    n_m = n_s = 0
    for t, td, t_s, tds in zip(tm.tolist(), td_m, ts.tolist(), td_s, strict=False):
        msg = master_tick(t)
        if td == td:  # delivered (NaN: lost or not sent), at its offer instant
            on_m(msg, td)  # type: ignore[arg-type]  # planned: every tick sends (run_cores)
            n_m += 1
        smsg = slave_tick(t_s)
        if tds == tds:
            on_s(smsg, tds)  # type: ignore[arg-type]
            n_s += 1
    if len(tm) > len(ts):  # the master's last tick; the slave's falls past the end
        msg = master_tick(float(tm[-1]))
        if td_m[-1] == td_m[-1]:
            on_m(msg, td_m[-1])  # type: ignore[arg-type]
            n_m += 1
    _settle_planned(cores, deque(), deque(), [0.0] * n_m, [0.0] * n_s)


def _run_alternating_compiled(cores: Cores, tm: np.ndarray, ts: np.ndarray, td_m: np.ndarray,
                              td_s: np.ndarray) -> None:
    """`_run_alternating`'s loop in one compiled call (testbed/twin_loop.py): the same steps and
    takes in the same order, the operator's intentions asked first, at the same instants in the
    same order as the loop would ask them."""
    from testbed.twin_loop import alternating

    master, slave = cores.master, cores.slave
    xi, vi = intentions(master.source, tm)
    master.reserve(len(tm))
    slave.reserve(len(ts))
    packed = int(alternating(master.ci, master.cf, master.rows, xi, vi, slave.ci, slave.cf, slave.state, slave._p,
                             slave.rows, np.ascontiguousarray(tm), np.asarray(td_m, dtype=np.float64),
                             np.ascontiguousarray(ts), np.asarray(td_s, dtype=np.float64)))
    n_m, n_s = packed >> 32, packed & 0xFFFFFFFF
    _settle_planned(cores, deque(), deque(), [0.0] * n_m, [0.0] * n_s)


def _alternate(tm: np.ndarray, ts: np.ndarray) -> bool:
    """Whether the loop below would tick master, slave, master, slave... at exactly these instants:
    each slave tick at or after its master tick (at it exactly, or more than SIMULTANEOUS_S
    later) and more than SIMULTANEOUS_S before the next master tick."""
    n = len(ts)
    if not (n <= len(tm) <= n + 1) or n == 0:
        return False
    gap = ts - tm[:n]
    after = ((gap == 0) | (gap > SIMULTANEOUS_S)).all()
    if not after or len(tm) == 1:
        return bool(after)
    ahead = np.subtract(tm[1:n + 1], ts[:len(tm) - 1], out=gap[:min(n, len(tm) - 1)])  # gap's memory again
    return bool((ahead > SIMULTANEOUS_S).all())


def _settle_planned(cores: Cores, qm: deque, qs: deque, delays_m: list[float], delays_s: list[float]) -> None:
    channel = cores.channel
    payload_B = cores.traffic.payload_B
    for d, q, delays in ((Direction.M2S, qm, delays_m), (Direction.S2M, qs, delays_s)):
        st = channel.stats[d]
        st.delivered += len(delays)
        st.delay_s.extend(delays)
        channel.line.requeue(d, [Delivery(t, Frame(d, msg.seq, t0, payload_B, msg))  # type: ignore[attr-defined]
                                 for t, t0, msg in q])


def columns(rows: np.ndarray | list[tuple], names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """A core's trace rows (``trace``: the compiled cores' array, or an external role's stand-in's
    list of tuples, testbed/external.py) by column name."""
    arr = np.asarray(rows, dtype=np.float64).reshape(-1, len(names))
    return {n: arr[:, i] for i, n in enumerate(names)}


def indices_from_traces(scn: Scenario, master: dict[str, np.ndarray], slave: dict[str, np.ndarray]) -> Indices:
    """Indices on the master's time stamps, slave signals interpolated onto them (exact in the twin)."""
    t = master["t_s"]
    xs = np.interp(t, slave["t_s"], slave["xs_m"])
    fs = np.interp(t, slave["t_s"], slave["fs_N"])
    return compute_indices(t, master["xm_m"], xs, master["fm_N"], fs, scn.control.H, scn.indices)


def aligned_indices(scn: Scenario, master: dict[str, np.ndarray], slave: dict[str, np.ndarray],
                    shift_m2s_s: float, shift_s2m_s: float, paper: Indices | None = None) -> Indices:
    """The six indices with pure transport lag taken out, beside the paper's (docs/indices.md,
    "Indices under delay"): the slave's position against the master's one m2s delay earlier,
    x_m(t - d_m2s) - x_s(t), and the felt force against the slave's one s2m delay earlier,
    F_m(t) / H - F_s(t - d_s2m), on the master's ticks from the larger shift on. With no delay
    they are the paper's indices exactly (`indices_from_traces`: the same samples at the same
    instants), so ``paper``, those of these traces when the caller has them, is then returned as
    it is."""
    if paper is not None and shift_m2s_s == 0.0 and shift_s2m_s == 0.0:
        return paper
    tm, ts = master["t_s"], slave["t_s"]
    t = tm[tm >= tm[0] + max(shift_m2s_s, shift_s2m_s)]
    return compute_indices(t, *_aligned(t, tm, master["xm_m"], master["fm_N"], ts, slave["xs_m"], slave["fs_N"],
                                        shift_m2s_s, shift_s2m_s), scn.control.H, scn.indices)


def _aligned(t, tm, xm, fm, ts, xs, fs, shift_m2s_s: float, shift_s2m_s: float,
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """At instants ``t``: x_m one m2s delay earlier, x_s, F_m, and F_s one s2m delay earlier, from
    the master's samples (tm, xm, fm) and the slave's (ts, xs, fs)."""
    return (np.interp(t - shift_m2s_s, tm, xm), np.interp(t, ts, xs), np.interp(t, tm, fm),
            np.interp(t - shift_s2m_s, ts, fs))


def one_way_delays_s(stats: dict[Direction, DirectionStats]) -> dict[str, float]:
    """The median one-way delay of the packets delivered each way (0: none delivered)."""
    return {d.label: _median_delay_s(s.delay_s) for d, s in stats.items()}


def _median_delay_s(delays: list[float]) -> float:
    # A channel without delay delivers every packet at its offer instant: when every delay is 0
    # (what any() says in one pass over the floats) the median is 0 without the list's
    # conversion to an array, ~10x the time.
    return float(np.median(delays)) if any(delays) else 0.0


def send_summary(scn: Scenario, cores: Cores) -> dict[str, Any]:
    """What each direction put on the air against its ticks: the packets the send policy saved."""
    out: dict[str, Any] = {"policy": scn.control.send}
    for label, core in (("m2s", cores.master), ("s2m", cores.slave)):
        if not scn.traffic.sends(label):
            continue
        ticks = core.ticks
        sent = cores.channel.stats[Direction.M2S if label == "m2s" else Direction.S2M].offered
        out[label] = {"ticks": ticks, "sent": sent, "saved": 1.0 - sent / ticks if ticks else 0.0}
    return out


SEGMENT_S = 10.0  # a trial that keeps no traces runs in segments of this much virtual time


def run_trial(scn: Scenario, seed: int | None = None, duration_s: float | None = None,
              keep_traces: bool = True) -> TrialResult:
    """One trial. ``keep_traces=False``: the summary only, in memory that does not grow with the
    trial (the traces go segment by segment into running index accumulators); the result's
    ``master``/``slave`` are then empty."""
    seed = scn.seed if seed is None else seed
    T = scn.duration_s if duration_s is None else duration_s
    check_trial_length(scn.traffic, T)
    cores = build_cores(scn, seed)
    warm_up()  # numba's cache load is start-up, not the trial: wall_s (and "x real time") is the run
    keep_freed_memory()  # the next trial reuses this one's pages instead of faulting in fresh ones
    w0 = time.perf_counter()
    if keep_traces:
        run_cores(cores, T)
        assert cores.master.trace is not None and cores.slave.trace is not None
        m = columns(cores.master.trace, MASTER_TRACE_COLUMNS)
        s = columns(cores.slave.trace, SLAVE_TRACE_COLUMNS)
        idx = indices_from_traces(scn, m, s)
        energy = audit(m, s, scn.traffic.period_s)
        d = one_way_delays_s(cores.channel.stats)
        al = {**aligned_indices(scn, m, s, d["m2s"], d["s2m"], paper=idx).as_dict(), "shift_s": d}
    else:
        m, s = {}, {}
        idx, energy, al = _run_segmented(scn, cores, T)
    extra: dict[str, Any] = {"indices_aligned": al}
    wall = time.perf_counter() - w0
    th = scn.indices.thresholds
    region, binding = judged(idx.region(th), idx.binding(th), energy, th, scn.indices, T)
    extra["binding"] = binding
    extra["send"] = send_summary(scn, cores)
    return TrialResult(scn, seed, T, m, s, cores.channel.stats, idx, region, wall, extra=extra, energy=energy)


class _AlignedAccumulator:
    """`aligned_indices` folded segment by segment, with the shifts measured over the first
    segment (the median one-way delays of its packets; over the whole trial when the traces are
    kept: the same for a trial of one segment, and for any constant delay). The previous segment's
    samples are kept for the shifted look-ups, so a shift up to SEGMENT_S is exact."""

    def __init__(self, scn: Scenario, shift: dict[str, float]) -> None:
        self.scn = scn
        self.acc = IndexAccumulator(scn.control.H, scn.indices)
        self.shift = shift
        self.hm: tuple[np.ndarray, ...] = (np.zeros(0),) * 3  # t, x_m, F_m
        self.hs: tuple[np.ndarray, ...] = (np.zeros(0),) * 3  # t, x_s, F_s
        self.done_s = -math.inf

    def add(self, m: dict[str, np.ndarray], s: dict[str, np.ndarray], last: bool) -> None:
        self.hm = tuple(np.concatenate((h, m[k])) for h, k in zip(self.hm, ("t_s", "xm_m", "fm_N"), strict=True))
        self.hs = tuple(np.concatenate((h, s[k])) for h, k in zip(self.hs, ("t_s", "xs_m", "fs_N"), strict=True))
        (t, xm, fm), (ts, xs, fs) = self.hm, self.hs
        if not len(t) or not len(ts):
            return
        dm, ds = self.shift["m2s"], self.shift["s2m"]
        start = t[0] if self.done_s == -math.inf else -math.inf
        lim = math.inf if last else ts[-1]
        sel = (t > self.done_s) & (t <= lim) & (t >= start + max(dm, ds))
        if sel.any():
            tk = t[sel]
            self.acc.add(tk, *_aligned(tk, t, xm, fm, ts, xs, fs, dm, ds))
            self.done_s = float(tk[-1])
        keep_from = t[-1] - SEGMENT_S  # enough history for any shift up to a segment
        self.hm, self.hs = tuple(a[t >= keep_from] for a in self.hm), tuple(a[ts >= keep_from] for a in self.hs)

    def result(self) -> dict[str, Any]:
        return {**self.acc.result().as_dict(), "shift_s": self.shift}


#: with both measured shifts 0 the delay-aligned indices are the paper's (`aligned_indices`), and
#: the segmented trial reports those instead of folding them again; False: folded, which a test
#: holds the shortcut to
ALIGNED_SHORTCUT = True


def _run_segmented(scn: Scenario, cores: Cores, T: float) -> tuple[Indices, EnergyAudit, dict[str, Any]]:
    """`run_cores` to T in SEGMENT_S pieces -- the cores and the channel carry their state, so the
    pieces are the one run -- folding each piece's traces into an IndexAccumulator. A master
    sample is folded once the slave has a sample at or after it (the interpolation needs both
    neighbours); the last ones at the end, where np.interp holds the slave's last value. The
    energy audit and the delay-aligned indices are folded alongside. A piece's rows are read in
    place (`take_rows` without a copy) and done with before the next piece overwrites them."""
    acc = IndexAccumulator(scn.control.H, scn.indices)
    energy = EnergyAccumulator(scn.traffic.period_s)
    aligned: _AlignedAccumulator | None = None
    shift: dict[str, float] | None = None
    assert cores.master.trace is not None and cores.slave.trace is not None
    empty = np.zeros(0)
    pending = (empty, empty, empty)  # the master's t, x_m, F_m not folded yet
    prev_slave = (empty, empty, empty)  # the slave's last t, x_s, F_s: the interpolation's left neighbour
    k = 1
    while True:
        t_end = min(k * SEGMENT_S, T)
        run_cores(cores, t_end)
        mc = _folded_columns(cores.master.take_rows(copy=False), MASTER_TRACE_COLUMNS, ("xm_m", "fm_N"))
        sc_ = _folded_columns(cores.slave.take_rows(copy=False), SLAVE_TRACE_COLUMNS, ("xs_m", "fs_N"))
        energy.add(mc, sc_)
        if shift is None:
            shift = one_way_delays_s(cores.channel.stats)
            if not (ALIGNED_SHORTCUT and shift["m2s"] == 0.0 and shift["s2m"] == 0.0):
                aligned = _AlignedAccumulator(scn, shift)
        for stats in cores.channel.stats.values():
            stats.delay_s.clear()  # the summary needs no per-packet delays
        last = t_end >= T
        if aligned is not None:
            aligned.add(mc, sc_, last)
        tm, xm, fm = (_joined(p, mc[c]) for p, c in zip(pending, ("t_s", "xm_m", "fm_N"), strict=True))
        ts, xs, fs = (_joined(p, sc_[c]) for p, c in zip(prev_slave, ("t_s", "xs_m", "fs_N"), strict=True))
        n = len(tm) if last or not len(ts) else int(np.searchsorted(tm, ts[-1], "right"))
        if n:
            t = tm[:n]
            acc.add(t, xm[:n], np.interp(t, ts, xs), fm[:n], np.interp(t, ts, fs))
        if last:
            idx = acc.result()
            al = aligned.result() if aligned is not None else {**idx.as_dict(), "shift_s": shift}
            return idx, energy.result(), al
        pending, prev_slave = (tm[n:], xm[n:], fm[n:]), (ts[-1:], xs[-1:], fs[-1:])
        k += 1


def _folded_columns(rows: np.ndarray, names: tuple[str, ...], signals: tuple[str, str]) -> dict[str, np.ndarray]:
    """The columns of a piece's rows that the indices and the energy audit read: t and the two
    ``signals`` copied out (each is read several times, a column read in place strides over every
    row, and what is kept for the next piece must not be the rows that piece overwrites), the
    port's force and velocity and the observer in place (the audit reads each once, at once)."""
    out = {n: rows[:, names.index(n)].copy() for n in ("t_s", *signals)}
    out.update({n: rows[:, names.index(n)] for n in ("fport_N", "vport_m_per_s", "obs_J") if n in names})
    return out


def _joined(head: np.ndarray, tail: np.ndarray) -> np.ndarray:
    return np.concatenate((head, tail)) if len(head) else tail


def operator_columns(res: TrialResult) -> dict[str, Any]:
    """operator.csv's columns for a twin trial: the intention is re-evaluated from a fresh source
    with the trial's seed (every source the twin can run is a pure function of time and seed)."""
    scn = res.scenario
    m = res.master
    t = m["t_s"]
    src = make_source(scn.operator, scn.spring, stream(res.seed, "operator"))
    xi = np.empty_like(t)
    vi = np.empty_like(t)
    for k, tk in enumerate(t.tolist()):
        xi[k], vi[k] = src.intention(tk)
    return {"t_s": t, "xm_m": m["xm_m"], "vm_m_per_s": m["vm_m_per_s"], "xint_m": xi, "vint_m_per_s": vi,
            "fm_N": m["fm_N"], "driver": driver_label(scn.operator)}
