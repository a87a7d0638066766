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
- ``rngs[S2M]`` the same for the slave station and the slave->master exchange.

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
from netem.config import ChannelConfig
from netem.fates import OUTCOMES, FateLog
from netem.link import Delivery, Direction, DirectionStats, Frame
from netem.mac_params import ACK_BITS, MAC_HDR_B
from netem.models import dcf_core as core
from netem.models.phy import RadioTimeline
from netem.propagation import C_M_PER_S

RADIO_STEP_S = 1e-3  # a scheduled radio setting is re-read every millisecond of virtual time
CP_THRESH_DB = 10.0  # NS2 CPThresh_ 10 (linear power ratio) = 10 dB
DSSS_MAX_PROP_S = 2e-6  # NS2 DSSS_MaxPropagationDelay, twice in the ACK timeout
PLCP_RATE_BPS = 1e6  # NS2 PLCPDataRate_: preamble and PLCP header always at 1 Mbit/s
PLCP_LEN_B = 24  # (PreambleLength_ 144 + PLCPHeaderLength_ 48) / 8
NS2_HDR_LEN_B = PLCP_LEN_B + MAC_HDR_B  # NS2 getHdrLen11(): 58 bytes added to the IP packet
ACK_LEN_B = PLCP_LEN_B + ACK_BITS // 8  # 38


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
    return cf, ci


class DcfChannel:
    """Two 802.11 stations (index = `Direction` of the traffic they send) on one shared medium."""

    def __init__(self, cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator]) -> None:
        self.cfg = cfg
        self.mac = cfg.mac
        self.radio = RadioTimeline(cfg.radio, cfg.schedule)
        cf, ci = _config_arrays(cfg)
        self._st = core.DcfState(cf, ci)
        kids = {d: rngs[d].spawn(2) for d in Direction}
        self._gen_u = [kids[Direction.M2S][0], kids[Direction.S2M][0]]
        self._gen_n = [kids[Direction.M2S][1], kids[Direction.S2M][1]]
        self._refill(force=True)
        self._t_radio = -math.inf
        if self.radio.static:
            self._set_radio(0.0)
            self._t_radio = math.inf
        self._stats = {d: DirectionStats() for d in Direction}
        self._fates = FateLog()
        self._frames: dict[int, Frame] = {}
        self._next_idx = 0
        self._n_in = 0
        self._t_last = -math.inf
        self._t_next = math.inf  # earliest pending event (kernel or unconsumed input)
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
                k = math.floor(t / RADIO_STEP_S)
                while (k + 1) * RADIO_STEP_S <= t:  # t / step may round down at a boundary
                    k += 1
                self._set_radio(k * RADIO_STEP_S)
                self._t_radio = (k + 1) * RADIO_STEP_S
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

    @property
    def events(self) -> int:
        """Kernel events processed so far (timers, arrivals, inputs, deliveries)."""
        return int(self._st.gi[core.G_EVENTS])

    # -- internals -----------------------------------------------------------------------------

    def _set_radio(self, t_s: float) -> None:
        mean, sigma, rx, cs, d = self.radio.at(t_s)
        cf = self._st.cf
        cf[core.C_MEAN] = mean
        cf[core.C_SIGMA] = sigma
        cf[core.C_RX] = rx
        cf[core.C_CS] = cs
        prop = d / C_M_PER_S
        cf[core.C_PROP] = prop if prop > 0 else 2 * np.finfo(float).eps  # NS2 get_pdelay

    def _refill(self, force: bool = False) -> None:
        st = self._st
        half = core.RNG_BLOCK // 2
        for s in range(2):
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
        else:  # a subclass (the twin's NullFateLog...) gets its own record() per fate
            self._record_each(log, oi, of)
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


def make_dcf(cfg: ChannelConfig, rngs: dict[Direction, np.random.Generator], rate_hz: float) -> DcfChannel:
    return DcfChannel(cfg, rngs)
