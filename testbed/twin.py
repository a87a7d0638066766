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


def _plan_ticks(cores: Cores, t_end_s: float, plan) -> tuple[list[float], list[float]]:
    """Every fate of the ticks before ``t_end_s``, decided now in the order the loop would offer
    them (time order, the master's first at equal instants): per core, each tick's delivery time
    (NaN: lost or not sent)."""
    tr = cores.traffic
    (tm, km), (ts, ks) = cores.master.upcoming_ticks(t_end_s), cores.slave.upcoming_ticks(t_end_s)
    parts = [(Direction.M2S, tm, km)] if tr.sends("m2s") else []
    parts += [(Direction.S2M, ts, ks)] if tr.sends("s2m") else []
    out = {Direction.M2S: np.full(len(tm), np.nan), Direction.S2M: np.full(len(ts), np.nan)}
    if parts:
        t = np.concatenate([p[1] for p in parts])
        d = np.concatenate([np.full(len(p[1]), int(p[0])) for p in parts])
        seq = np.concatenate([p[2] + np.arange(len(p[1])) for p in parts])
        order = np.lexsort((d, t))
        td = np.empty(len(t))
        td[order] = plan(d[order], seq[order], t[order])
        for p in parts:
            mine = d == int(p[0])
            out[p[0]] = td[mine]
    return out[Direction.M2S].tolist(), out[Direction.S2M].tolist()


def _run_planned(cores: Cores, t_end_s: float, plan) -> None:
    """`_run_offered`'s loop, step for step, with the fates decided by `_plan_ticks` up front: a
    delivered datagram waits in a FIFO per direction as (delivery time, offer time, message) and
    is handed to the far core when due, as the model's delay line would; at the end the model
    counts what was delivered and queues back what is still in flight."""
    master, slave, channel = cores.master, cores.slave, cores.channel
    line = channel.line  # type: ignore[attr-defined]
    if line.immediate:
        tm_all, _ = master.upcoming_ticks(t_end_s)
        ts_all, _ = slave.upcoming_ticks(t_end_s)
        if _alternate(tm_all, ts_all):
            _run_alternating(cores, t_end_s, plan, tm_all, ts_all)
            return
    td_m, td_s = _plan_ticks(cores, t_end_s, plan)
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


def _run_alternating(cores: Cores, t_end_s: float, plan, tm: np.ndarray, ts: np.ndarray) -> None:
    """`_run_planned` when the channel adds no delay (phy, bernoulli, ideal without delay_s or
    jitter: S1-S8) and the ticks alternate master, slave, master, ... (`_alternate`; any phase in
    [0, 1)): a delivered datagram reaches the far core at its own tick instant, before anything
    later happens, so there is nothing to queue and no instant to compare -- the loop is the two
    cores' ticks, each at its own instant (both at the same one when the phase is 0)."""
    master, slave = cores.master, cores.slave
    td_m, td_s = _plan_ticks(cores, t_end_s, plan)
    if COMPILED_LOOP and isinstance(master, MasterCore) and isinstance(slave, SlaveCore):  # not a stand-in
        _run_alternating_compiled(cores, tm, ts, td_m, td_s)
        return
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


def _run_alternating_compiled(cores: Cores, tm: np.ndarray, ts: np.ndarray, td_m: list[float],
                              td_s: list[float]) -> None:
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
    before = (tm[1:n + 1] - ts[:len(tm) - 1] > SIMULTANEOUS_S).all() if len(tm) > 1 else True
    return bool(after and before)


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
                    shift_m2s_s: float, shift_s2m_s: float) -> Indices:
    """The six indices with pure transport lag taken out, beside the paper's (docs/indices.md,
    "Indices under delay"): the slave's position against the master's one m2s delay earlier,
    x_m(t - d_m2s) - x_s(t), and the felt force against the slave's one s2m delay earlier,
    F_m(t) / H - F_s(t - d_s2m), on the master's ticks from the larger shift on. With no delay
    they are the paper's indices exactly."""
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
    return {d.label: float(np.median(s.delay_s)) if s.delay_s else 0.0 for d, s in stats.items()}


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
    w0 = time.perf_counter()
    if keep_traces:
        run_cores(cores, T)
        assert cores.master.trace is not None and cores.slave.trace is not None
        m = columns(cores.master.trace, MASTER_TRACE_COLUMNS)
        s = columns(cores.slave.trace, SLAVE_TRACE_COLUMNS)
        idx = indices_from_traces(scn, m, s)
        energy = audit(m, s, scn.traffic.period_s)
        d = one_way_delays_s(cores.channel.stats)
        al = {**aligned_indices(scn, m, s, d["m2s"], d["s2m"]).as_dict(), "shift_s": d}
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
    rows are kept for the shifted look-ups, so a shift up to SEGMENT_S is exact."""

    def __init__(self, scn: Scenario) -> None:
        self.scn = scn
        self.acc = IndexAccumulator(scn.control.H, scn.indices)
        self.shift: dict[str, float] | None = None
        self.hm = np.zeros((0, 3))  # t, x_m, F_m
        self.hs = np.zeros((0, 3))  # t, x_s, F_s
        self.done_s = -math.inf

    def add(self, m: dict[str, np.ndarray], s: dict[str, np.ndarray], last: bool) -> None:
        assert self.shift is not None
        self.hm = np.vstack((self.hm, np.column_stack((m["t_s"], m["xm_m"], m["fm_N"]))))
        self.hs = np.vstack((self.hs, np.column_stack((s["t_s"], s["xs_m"], s["fs_N"]))))
        if not len(self.hm) or not len(self.hs):
            return
        dm, ds = self.shift["m2s"], self.shift["s2m"]
        t = self.hm[:, 0]
        start = self.hm[0, 0] if self.done_s == -math.inf else -math.inf
        lim = math.inf if last else self.hs[-1, 0]
        sel = (t > self.done_s) & (t <= lim) & (t >= start + max(dm, ds))
        if sel.any():
            tk = t[sel]
            hm, hs = self.hm, self.hs
            self.acc.add(tk, *_aligned(tk, t, hm[:, 1], hm[:, 2], hs[:, 0], hs[:, 1], hs[:, 2], dm, ds))
            self.done_s = float(tk[-1])
        keep_from = self.hm[-1, 0] - SEGMENT_S  # enough history for any shift up to a segment
        self.hm, self.hs = self.hm[self.hm[:, 0] >= keep_from], self.hs[self.hs[:, 0] >= keep_from]

    def result(self) -> dict[str, Any]:
        return {**self.acc.result().as_dict(), "shift_s": self.shift}


def _run_segmented(scn: Scenario, cores: Cores, T: float) -> tuple[Indices, EnergyAudit, dict[str, Any]]:
    """`run_cores` to T in SEGMENT_S pieces -- the cores and the channel carry their state, so the
    pieces are the one run -- folding each piece's traces into an IndexAccumulator. A master
    sample is folded once the slave has a sample at or after it (the interpolation needs both
    neighbours); the last ones at the end, where np.interp holds the slave's last value. The
    energy audit and the delay-aligned indices are folded alongside."""
    acc = IndexAccumulator(scn.control.H, scn.indices)
    energy = EnergyAccumulator(scn.traffic.period_s)
    aligned = _AlignedAccumulator(scn)
    assert cores.master.trace is not None and cores.slave.trace is not None
    pending = np.zeros((0, len(MASTER_TRACE_COLUMNS)))
    prev_slave = np.zeros((0, len(SLAVE_TRACE_COLUMNS)))
    im = {n: i for i, n in enumerate(MASTER_TRACE_COLUMNS)}
    i_s = {n: i for i, n in enumerate(SLAVE_TRACE_COLUMNS)}
    k = 1
    while True:
        t_end = min(k * SEGMENT_S, T)
        run_cores(cores, t_end)
        m_new = cores.master.take_rows()[:, :pending.shape[1]]  # the intention left out
        s_new = cores.slave.take_rows()
        mc, sc_ = columns(m_new, MASTER_TRACE_COLUMNS), columns(s_new, SLAVE_TRACE_COLUMNS)
        energy.add(mc, sc_)
        m = np.vstack((pending, m_new))
        sl = np.vstack((prev_slave, s_new))
        if aligned.shift is None:
            aligned.shift = one_way_delays_s(cores.channel.stats)
        for stats in cores.channel.stats.values():
            stats.delay_s.clear()  # the summary needs no per-packet delays
        last = t_end >= T
        aligned.add(mc, sc_, last)
        n = len(m) if last or not len(sl) else int(np.searchsorted(m[:, im["t_s"]], sl[-1, i_s["t_s"]], "right"))
        if n:
            t = m[:n, im["t_s"]]
            xs = np.interp(t, sl[:, i_s["t_s"]], sl[:, i_s["xs_m"]])
            fs = np.interp(t, sl[:, i_s["t_s"]], sl[:, i_s["fs_N"]])
            acc.add(t, m[:n, im["xm_m"]], xs, m[:n, im["fm_N"]], fs)
        if last:
            return acc.result(), energy.result(), aligned.result()
        pending, prev_slave = m[n:], sl[-1:]
        k += 1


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
