"""``dcf``: NS2 2.35's 802.11 DCF with the master and the slave as two stations on one medium.

The event loop is `netem.models.dcf_core` (a numba kernel; its docstring lists the NS2 semantics it
reproduces). This module is the sans-I/O shell around it: ``offer`` appends a frame to the input
list, ``advance(now)`` runs the kernel up to ``now`` and turns its output rows into deliveries,
`DirectionStats` and `FateLog` records. The same object serves the virtual-time twin, ``teleop
channel`` and the real-time netem; for a batch run, offer everything first and advance once.

Time contract. ``offer(frame, t)`` needs ``t`` no earlier than the last ``advance`` or ``offer``
(inputs carry their own time stamps, so MAC events between two calls are processed lazily, in time
order, by the next call -- the result does not depend on how often ``advance`` is called).
``next_deadline_s()`` is a lower bound on the next delivery, not the next MAC event (a DATA frame
starts only when a backoff or defer timer fires, or SIFS after any other event, and is passed up
its airtime + 25 us later), so a shell wakes up about once per frame instead of once per MAC timer.
Cost: one kernel call is ~0.6 us plus ~75 ns per MAC event (~12 events per delivered frame).

Random numbers (deterministic for a seed; each buffer has a generator of its own, so how often
the kernel asks for refills changes nothing):

- ``rngs[M2S].spawn(2)``: child 0 draws the master station's backoff slots (one uniform per
  backoff start, ``int(u * cw)``, or ``int(u * (cw + 1))`` with ``mac.backoff: standard``);
  child 1 draws the shadowing N(0, 1) of every frame of the master->slave exchange: each DATA
  copy at the slave and each ACK back at the master (``Pr = mean(d) + sigma * z``);
- ``rngs[S2M]`` the same for the slave station and the slave->master exchange;
- background station j of group g (``channel.stations``): two streams of its own derived from the
  master->slave generator's seed (`BG_KEY` + g, j, 0 | 1: netem.fading.derived_seed), for its
  backoffs and Poisson gaps, and for the shadowing of its exchanges and of every frame it
  overhears (the master and the slave draw what they overhear from their own normal stream);
  so with no background stations every fate is what it was before they existed;
- the master-slave link's correlated shadowing and fading (``channel.fading``, netem/fading.py)
  from streams of their own; the kernel interpolates the process's samples, every `LK_DT_S`.

Background stations (docs/channel.md): all in one collision domain with the master and the slave
(everyone hears everyone: no hidden terminals), on the perpendicular bisector of the master-slave
line (`positions`), each pair's mean power from Eq. 4 at their distance with the link's radio
settings and NS2's iid shadowing; they make their frames inside the kernel (no Python per frame)
and are counted per group (`background_stats`).

Deviations from NS2, all documented in docs/ns2-validation.md: no ARP (NS2 runs one before the
first packet), no RTS/CTS (frames above ``mac.rts_threshold_B`` only switch to the long retry
limit), airtimes from ``mac.packet_B`` (the IP packet of ``traffic.payload_B``) like the ``retry``
model, radio schedules sampled every
`RADIO_STEP_S`.
"""

from __future__ import annotations

import math

import numpy as np

from common.traffic import SIMULTANEOUS_S
from netem.config import ChannelConfig, StationGroup
from netem.fading import derived_seed, link_process
from netem.fates import OUTCOMES, FateLog, NullFateLog
from netem.link import Delivery, Direction, DirectionStats, Frame
from netem.mac_params import ACK_BITS, MAC_HDR_B
from netem.models import dcf_core as core
from netem.models.phy import RadioTimeline
from netem.propagation import C_M_PER_S, mean_rx_dbm

RADIO_STEP_S = 1e-3  # a scheduled radio setting is re-read every millisecond of virtual time
CP_THRESH_DB = 10.0  # NS2 CPThresh_ 10 (linear power ratio) = 10 dB
DSSS_MAX_PROP_S = 2e-6  # NS2 DSSS_MaxPropagationDelay, twice in the ACK timeout
PLCP_RATE_BPS = 1e6  # NS2 PLCPDataRate_: preamble and PLCP header always at 1 Mbit/s
PLCP_LEN_B = 24  # (PreambleLength_ 144 + PLCPHeaderLength_ 48) / 8
NS2_HDR_LEN_B = PLCP_LEN_B + MAC_HDR_B  # NS2 getHdrLen11(): 58 bytes added to the IP packet
ACK_LEN_B = PLCP_LEN_B + ACK_BITS // 8  # 38
BG_KEY = 0xB600  # spawn keys of the background groups' streams (netem.fading.derived_seed)
LK_DT_S = 1e-4  # the link process is sampled every 0.1 ms (64 samples per Doppler cycle at 150 Hz)
BG_KINDS = {"saturated": core.K_SATURATED, "cbr": core.K_CBR, "poisson": core.K_POISSON}


def positions(d_m: float, groups: tuple[StationGroup, ...]) -> np.ndarray:
    """(x, y) of every station: master at 0, slave at d, group g's j-th on the bisector."""
    xy = [(0.0, 0.0), (d_m, 0.0)]
    for g in groups:
        xy += [(d_m / 2, g.offset_m + j * g.spacing_m) for j in range(g.count)]
    return np.array(xy)


def destinations(groups: tuple[StationGroup, ...]) -> list[int]:
    """The station each background station sends to (master 0, slave 1, or the next of its group)."""
    out: list[int] = []
    s = 2
    for g in groups:
        for j in range(g.count):
            out.append({"master": 0, "slave": 1}.get(g.to, s + (j + 1) % g.count))
        s += g.count
    return out


def _data_airtime(cfg: ChannelConfig) -> float:
    """NS2's txtime of a DATA frame of ``mac.packet_B`` (PLCP at 1 Mbit/s, the rest at the data rate)."""
    return PLCP_LEN_B * 8 / PLCP_RATE_BPS + 8 * (cfg.mac.packet_B + MAC_HDR_B) / cfg.mac.data_rate_bps


def _config_arrays(cfg: ChannelConfig) -> tuple[np.ndarray, np.ndarray]:
    mac = cfg.mac
    cf = np.zeros(core.N_CF)
    cf[core.C_SLOT] = mac.slot_s
    cf[core.C_SIFS] = mac.sifs_s
    cf[core.C_DIFS] = mac.sifs_s + 2 * mac.slot_s
    cf[core.C_EIFS] = mac.sifs_s + cf[core.C_DIFS] + (8 * ACK_LEN_B) / PLCP_RATE_BPS  # PHY_MIB::getEIFS
    cf[core.C_DATA_RATE] = mac.data_rate_bps
    cf[core.C_BASIC_RATE] = mac.basic_rate_bps
    cf[core.C_PLCP_RATE] = PLCP_RATE_BPS
    cf[core.C_LL] = mac.ll_delay_s
    cf[core.C_CP_DB] = CP_THRESH_DB
    cf[core.C_MAXPROP] = DSSS_MAX_PROP_S
    ci = np.zeros(core.N_CI, dtype=np.int64)
    ci[core.CI_CW_MIN] = mac.cw_min
    ci[core.CI_CW_MAX] = mac.cw_max
    ci[core.CI_SRL] = mac.short_retry_limit
    ci[core.CI_LRL] = mac.long_retry_limit
    ci[core.CI_RTS_THR] = mac.rts_threshold_B
    ci[core.CI_QLIM] = mac.queue_limit
    ci[core.CI_BACKOFF_STD] = 1 if mac.backoff == "standard" else 0
    ci[core.CI_PLCP_LEN] = PLCP_LEN_B
    ci[core.CI_HDR_LEN] = NS2_HDR_LEN_B
    ci[core.CI_ACK_LEN] = ACK_LEN_B
    ci[core.CI_SIZE] = mac.packet_B  # airtime size, as in `retry` (see module docstring)
    ci[core.CI_NSTA] = 2 + sum(g.count for g in cfg.stations)
    ci[core.CI_LINK] = 1 if cfg.fading.active else 0
    return cf, ci


class DcfChannel:
    """The master and the slave (index = `Direction` of the traffic they send), and any background
    stations, on one shared medium."""

    def __init__(self, cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator]) -> None:
        self.cfg = cfg
        self.mac = cfg.mac
        self.radio = RadioTimeline(cfg.radio, cfg.schedule)
        self.link = link_process(cfg.radio, cfg.fading, cfg.schedule, rngs[Direction.M2S])
        cf, ci = _config_arrays(cfg)
        self._nsta = int(ci[core.CI_NSTA])
        self._st = core.DcfState(cf, ci)
        kids = {d: rngs[d].spawn(2) for d in Direction}
        self._gen_u = [kids[Direction.M2S][0], kids[Direction.S2M][0]]
        self._gen_n = [kids[Direction.M2S][1], kids[Direction.S2M][1]]
        self._add_background(rngs[Direction.M2S])
        self._refill(force=True)
        self._t_sched = -math.inf  # next radio schedule step
        self._t_lk = math.inf  # the link process's samples run out here
        if self.radio.static:
            self._set_radio(0.0)
            self._t_sched = math.inf
        if self.link is not None:
            self._fill_link(0.0)
        self._t_radio = min(self._t_sched, self._t_lk)
        self._stats = {d: DirectionStats() for d in Direction}
        self._fates = FateLog()
        self._frames: dict[int, Frame] = {}
        self._next_idx = 0
        self._n_in = 0
        self._t_last = -math.inf
        # earliest pending event (kernel or unconsumed input); background stations start on their own
        self._t_next = -math.inf if self._nsta > 2 else math.inf
        self._lb = math.inf
        # an offered frame reaches the MAC after LL, goes on the air SIFS later at the earliest
        # (in truth DIFS), lasts T_DATA, and is passed up LL after its end
        self._min_span = 2 * cfg.mac.ll_delay_s + cfg.mac.sifs_s + _data_airtime(cfg)
        self._ll = cfg.mac.ll_delay_s
        # offered, not yet copied into the kernel's input arrays (the index is _next_idx - len)
        self._pend_t: list[float] = []
        self._pend_d: list[int] = []
        self._pend_seq: list[int] = []

    # -- the ChannelModel interface ----------------------------------------------------------

    def offer(self, frame: Frame, now_s: float) -> None:
        if now_s < self._t_last:
            if self._t_last - now_s > 2 * SIMULTANEOUS_S:  # 1 ps, and the rounding of t + 1 ps
                raise ValueError(f"dcf: frame offered at {now_s!r} s, before the last advance or offer "
                                 f"({self._t_last!r} s)")
            # The same instant (within 1 ps, the twin's rule): the twin delivers what is due a
            # rounding error after a tick before that tick offers, so its offer can land a hair
            # before the channel's clock, which never runs back.
            now_s = self._t_last
        self._t_last = now_s  # offers are time-ordered, so the first pending one is the earliest
        self._frames[self._next_idx] = frame
        self._next_idx += 1
        self._pend_t.append(now_s)
        self._pend_d.append(frame.direction)
        self._pend_seq.append(frame.seq)

    def advance(self, now_s: float) -> list[Delivery]:
        if now_s > self._t_last:
            self._t_last = now_s
        out: list[Delivery] = []
        pend = self._pend_t
        if now_s < self._t_next and not (pend and pend[0] + self._ll <= now_s):
            return out
        st = self._st
        if pend:
            self._push_inputs()
        while True:
            status = st.run(now_s, self._t_radio, self._n_in)
            if st.gi[core.G_DV_N]:
                self._deliver(out)
            if status == core.STATUS_DONE:
                break
            if status == core.STATUS_OUT:
                self._flush()
            elif status == core.STATUS_RNG:
                self._refill()
            elif status == core.STATUS_RADIO:
                t = float(st.gf[core.GF_NEXT_T])
                if t >= self._t_sched:
                    k = math.floor(t / RADIO_STEP_S)
                    while (k + 1) * RADIO_STEP_S <= t:  # t / step may round down at a boundary
                        k += 1
                    self._set_radio(k * RADIO_STEP_S)
                    self._t_sched = (k + 1) * RADIO_STEP_S
                if t >= self._t_lk:
                    self._fill_link(t)
                self._t_radio = min(self._t_sched, self._t_lk)
        self._t_next, self._lb = st.gf[core.GF_NEXT_T:core.GF_LB + 1].tolist()
        return out

    def next_deadline_s(self) -> float | None:
        lb = self._lb
        if self._pend_t:  # not yet in the kernel: at the earliest LL + SIFS + T_DATA + LL later
            lb = min(lb, self._pend_t[0] + self._min_span)
        return None if lb == math.inf else lb

    @property
    def stats(self) -> dict[Direction, DirectionStats]:
        if self._pend_t:
            self._push_inputs()  # counts them as offered
        self._flush()
        return self._stats

    @property
    def fates(self) -> FateLog:
        """Every final fate so far (rows are turned into records when read, not per event)."""
        self._flush()
        return self._fates

    @fates.setter
    def fates(self, log: FateLog) -> None:
        """Swap the log (e.g. the twin's NullFateLog); fates already final stay in the old one."""
        self._flush()
        self._fates = log

    # -- extras --------------------------------------------------------------------------------

    def load(self) -> None:
        """Load numba's cached kernel (or compile it) now, so that start-up is not counted in the
        first ``advance``. Runs the kernel once on a throwaway state: this model's is untouched."""
        cf, ci = _config_arrays(self.cfg)
        core.DcfState(cf, ci, in_cap=1).run(-1.0, math.inf, 0)

    def queue_peak(self, d: Direction) -> int:
        """Most frames ever waiting in station ``d``'s interface queue (the MAC's own not counted)."""
        return int(self._st.si[int(d), core.S_Q_PEAK])

    def background_stats(self, elapsed_s: float) -> list[dict]:
        """Per background group: frames made, delivered, lost (queue, retries), throughput and delay
        (mean, and the median from the kernel's histogram: HIST_R = 10 % bins)."""
        self._flush()
        st = self._st
        out = []
        s = 2
        for g in self.cfg.stations:
            rows = slice(s, s + g.count)
            si = st.si[rows]
            n_deliv = int(si[:, core.S_N_DELIV].sum())
            hist = st.hist[rows].sum(axis=0)
            out.append({
                "stations": g.count, "traffic": g.traffic, "to": g.to,
                "offered": int(si[:, core.S_N_GEN].sum()),
                "delivered": n_deliv,
                "lost": {"queue": int(si[:, core.S_N_QDROP].sum()), "retries": int(si[:, core.S_N_RDROP].sum())},
                "transmissions": int(si[:, core.S_N_TX].sum()),
                "throughput_bps": 8.0 * g.packet_B * n_deliv / elapsed_s if elapsed_s > 0 else math.nan,
                "mean_delay_s": float(st.sf[rows, core.SF_DELAY_SUM].sum() / n_deliv) if n_deliv else math.nan,
                "median_delay_s": _hist_median(hist),
            })
            s += g.count
        return out

    @property
    def events(self) -> int:
        """Kernel events processed so far (timers, arrivals, inputs, deliveries)."""
        return int(self._st.gi[core.G_EVENTS])

    # -- internals -----------------------------------------------------------------------------

    def _add_background(self, rng: np.random.Generator) -> None:
        st = self._st
        s = 2
        dsts = destinations(self.cfg.stations)
        for gi, g in enumerate(self.cfg.stations):
            ivl = 1.0 / g.rate_hz if g.traffic != "saturated" else 0.0
            for j in range(g.count):
                self._gen_u.append(np.random.Generator(np.random.PCG64(derived_seed(rng, BG_KEY + gi, j, 0))))
                self._gen_n.append(np.random.Generator(np.random.PCG64(derived_seed(rng, BG_KEY + gi, j, 1))))
                t_first = g.start_s + (j / g.count * ivl if g.traffic == "cbr" else 0.0)
                st.add_background(s, BG_KINDS[g.traffic], dsts[s - 2], g.packet_B + NS2_HDR_LEN_B, ivl,
                                  t_first + self.mac.ll_delay_s)
                s += 1

    def _fill_link(self, t_s: float) -> None:
        """The link process's next window of samples, from the step at or before ``t_s``."""
        assert self.link is not None
        st = self._st
        t0 = math.floor(t_s / LK_DT_S) * LK_DT_S
        sh, gi, gq = self.link.samples(t0 + LK_DT_S * np.arange(core.LK_N))
        st.lk[:, core.LK_SH] = sh
        st.lk[:, core.LK_I] = gi
        st.lk[:, core.LK_Q] = gq
        st.cf[core.C_LK_T0] = t0
        st.cf[core.C_LK_DT] = LK_DT_S
        self._t_lk = t0 + (core.LK_N - 2) * LK_DT_S

    def _set_radio(self, t_s: float) -> None:
        mean, sigma, rx, cs, d = self.radio.at(t_s)
        st = self._st
        cf = st.cf
        cf[core.C_MEAN] = mean
        cf[core.C_SIGMA] = sigma
        cf[core.C_SIGMA_TP] = sigma if self.link is None else self.link.iid_sigma(sigma)
        cf[core.C_RX] = rx
        cf[core.C_CS] = cs
        prop = d / C_M_PER_S
        cf[core.C_PROP] = prop if prop > 0 else 2 * np.finfo(float).eps  # NS2 get_pdelay
        st.mean[0, 1] = st.mean[1, 0] = mean
        st.prop[0, 1] = st.prop[1, 0] = cf[core.C_PROP]
        if self._nsta > 2:
            self._set_background_radio(t_s, d)

    def _set_background_radio(self, t_s: float, d_m: float) -> None:
        """Every other pair's mean power (Eq. 4 at its distance) and propagation delay."""
        n = self._nsta
        xy = positions(d_m, self.cfg.stations)
        dist = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        r = self.radio.settings_at(t_s)
        pr0 = mean_rx_dbm(r.pt_mW, r.gt_dBi, r.gr_dBi, r.freq_Hz, r.L, r.d0_m, r.n, r.d0_m)
        mean = pr0 - 10.0 * r.n * np.log10(np.maximum(dist, r.d0_m) / r.d0_m)
        prop = np.where(dist > 0, dist / C_M_PER_S, 2 * np.finfo(float).eps)
        keep_m, keep_p = self._st.mean[0, 1], self._st.prop[0, 1]  # the master-slave pair, as set
        self._st.mean[:n, :n] = mean
        self._st.prop[:n, :n] = prop
        self._st.mean[0, 1] = self._st.mean[1, 0] = keep_m
        self._st.prop[0, 1] = self._st.prop[1, 0] = keep_p

    def _refill(self, force: bool = False) -> None:
        st = self._st
        half = core.RNG_BLOCK // 2
        for s in range(self._nsta):
            for buf, pos_i, gen, normal in ((st.ru, core.G_RU0 + s, self._gen_u[s], False),
                                            (st.rn, core.G_RN0 + s, self._gen_n[s], True)):
                pos = int(st.gi[pos_i])
                if pos < half and not force:
                    continue
                keep = core.RNG_BLOCK - pos
                buf[s, :keep] = buf[s, pos:]
                k = core.RNG_BLOCK - keep
                buf[s, keep:] = gen.standard_normal(k) if normal else gen.random(k)
                st.gi[pos_i] = 0
        st.gi[core.G_RNG_LOW] = 0

    def _push_inputs(self) -> None:
        st = self._st
        pt, pd, ps = self._pend_t, self._pend_d, self._pend_seq
        k = len(pt)
        n = self._n_in
        if n + k > len(st.in_t):
            self._compact()
            n = self._n_in
            if n + k > len(st.in_t):
                grow = max(len(st.in_t), n + k - len(st.in_t))
                st.in_t = np.concatenate([st.in_t, np.zeros(grow)])
                st.in_i = np.concatenate([st.in_i, np.zeros((grow, core.N_IN), dtype=np.int64)])
        idx0 = self._next_idx - k
        m2s = pd.count(Direction.M2S)
        self._stats[Direction.M2S].offered += m2s
        self._stats[Direction.S2M].offered += k - m2s
        in_t, in_i = st.in_t, st.in_i
        if k <= 8:  # numpy slice assignment costs more than a few item writes
            for j in range(k):
                in_t[n + j] = pt[j]
                in_i[n + j, core.IN_STATION] = pd[j]
                in_i[n + j, core.IN_SEQ] = ps[j]
                in_i[n + j, core.IN_IDX] = idx0 + j
        else:
            in_t[n:n + k] = pt
            in_i[n:n + k, core.IN_STATION] = pd
            in_i[n:n + k, core.IN_SEQ] = ps
            in_i[n:n + k, core.IN_IDX] = np.arange(idx0, idx0 + k)
        self._n_in = n + k
        pt.clear()
        pd.clear()
        ps.clear()

    def _compact(self) -> None:
        """Drop the inputs the kernel has consumed (only when the array fills up)."""
        st = self._st
        pos = int(st.gi[core.G_IN_POS])
        if pos == 0:
            return
        n = self._n_in - pos
        if n:
            st.in_t[:n] = st.in_t[pos:self._n_in]
            st.in_i[:n] = st.in_i[pos:self._n_in]
        self._n_in = n
        st.gi[core.G_IN_POS] = 0

    def _deliver(self, out: list[Delivery]) -> None:
        st = self._st
        n = int(st.gi[core.G_DV_N])
        st.gi[core.G_DV_N] = 0
        frames, stats = self._frames, self._stats
        for idx, t in zip(st.dv_i[:n].tolist(), st.dv_t[:n].tolist(), strict=True):
            fr = frames.pop(idx)
            out.append(Delivery(t, fr))
            ds = stats[fr.direction]
            ds.delivered += 1
            ds.delay_s.append(t - fr.t_offer_s)

    def _flush(self) -> None:
        """Fate rows -> FateLog columns and loss counts, in bulk.

        Each final fate is one DONE row followed by its ATTEMPT rows, so the record needs no
        frame object; lost frames are forgotten here (delivered ones were at delivery).
        """
        st = self._st
        n = int(st.gi[core.G_OUT_N])
        if not n:
            return
        st.gi[core.G_OUT_N] = 0
        oi = st.out_i[:n]
        of = st.out_f[:n]
        log = self._fates
        dm = oi[:, core.RO_KIND] == core.OUT_DONE
        d_i = oi[dm]
        if type(log) is FateLog:
            self._extend(log, oi, of, dm, d_i, of[dm], d_i[:, core.RO_ATTEMPTS])
        elif not isinstance(log, NullFateLog):  # whose record() does nothing: the twin's, ~10 % of a trial
            self._record_each(log, oi, of)  # another subclass gets its own record() per fate
        lost = d_i[:, core.RO_OUTCOME] != core.OC_DELIVERED
        if lost.any():
            frames = self._frames
            for idx in d_i[lost, core.RO_IDX].tolist():
                frames.pop(idx, None)
            key = d_i[lost, core.RO_STATION] * 8 + d_i[lost, core.RO_OUTCOME]
            for k, c in zip(*np.unique(key, return_counts=True), strict=True):
                ds = self._stats[Direction(int(k) // 8)]
                name = OUTCOMES[int(k) % 8]
                ds.lost[name] = ds.lost.get(name, 0) + int(c)

    @staticmethod
    def _extend(log: FateLog, oi: np.ndarray, of: np.ndarray, dm: np.ndarray, d_i: np.ndarray,
                d_f: np.ndarray, att: np.ndarray) -> None:
        """``FateLog.record`` for a whole batch, column by column (same rules; see test_dcf)."""
        am = ~dm
        log.direction.extend(d_i[:, core.RO_STATION].tolist())
        log.seq.extend(d_i[:, core.RO_SEQ].tolist())
        log.t_enqueue_s.extend(d_f[:, core.RO_F2].tolist())
        log.attempts.extend(att.tolist())
        log.outcome.extend(d_i[:, core.RO_OUTCOME].tolist())  # the kernel's outcome codes index OUTCOMES
        log.t_deliver_s.extend(d_f[:, core.RO_F0].tolist())
        log.rx_offset.extend((len(log.rx_dBm) + np.cumsum(att) - att).tolist())
        log.t_mac_s.extend(d_f[:, core.RO_F1].tolist())
        log.rx_dBm.extend(of[am, core.RO_F0].tolist())
        log.ack_dBm.extend(of[am, core.RO_F1].tolist())

    @staticmethod
    def _record_each(log: FateLog, oi: np.ndarray, of: np.ndarray) -> None:
        rows_i, rows_f = oi.tolist(), of.tolist()
        j = 0
        while j < len(rows_i):
            ri, rf = rows_i[j], rows_f[j]
            att = ri[core.RO_ATTEMPTS]
            rx = [r[core.RO_F0] for r in rows_f[j + 1:j + 1 + att]]
            ack = [r[core.RO_F1] for r in rows_f[j + 1:j + 1 + att]]
            log.record(ri[core.RO_STATION], ri[core.RO_SEQ], rf[core.RO_F2], OUTCOMES[ri[core.RO_OUTCOME]],
                       rf[core.RO_F0], rx, att, ack, rf[core.RO_F1])
            j += 1 + att


def _hist_median(hist: np.ndarray) -> float:
    """The median of the kernel's log-binned delay histogram (geometric within the bin)."""
    n = int(hist.sum())
    if not n:
        return math.nan
    c = np.cumsum(hist)
    k = int(np.searchsorted(c, n / 2))
    below = c[k] - hist[k]
    fr = (n / 2 - below) / hist[k]
    return core.HIST_T0 * core.HIST_R ** (k + fr)


def make_dcf(cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], rate_hz: float) -> DcfChannel:
    return DcfChannel(cfg, rngs)
