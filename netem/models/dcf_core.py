"""The event loop of the ``dcf`` model: NS2 2.35's Mac802_11 for the master, the slave and any
background stations on one medium, as one numba kernel.

Theory of operation
-------------------
This is a transcription of the parts of ns-2.35 ``mac/mac-802_11.cc``, ``mac/mac-timers.cc``,
``mac/wireless-phy.cc``, ``mac/channel.cc``, ``mac/ll.cc`` and ``queue/drop-tail.cc`` that two
ad-hoc stations exchanging unicast DATA/ACK use (no RTS/CTS, no beacons, no ARP). Function names
follow NS2's (``tx_resume``, ``recv_timer``, ``check_pktTx``...), and so do the quirks that move the
numbers:

- six timers per station (IF, NAV, Recv, Send, Defer, Backoff); the backoff timer draws its slots
  when *started* (``Random % cw``), pauses while the medium is busy (keeping whole elapsed slots,
  ``int((now - (stime + difs)) / slot)``) and resumes with a fresh DIFS;
- a backoff is started after every success (``recvACK``), after every failure (``RetransmitDATA``,
  after ``cw = 2 cw + 1``), when a frame reaches an idle MAC (``send``: DIFS + backoff), and when
  the medium is found busy as the backoff ends (``check_pktTx``: that one also doubles ``cw``);
- ``is_idle`` = no reception, no transmission state, NAV expired; EIFS is a NAV of
  ``usec(EIFS)`` set at the end of an errored or collided reception, then DIFS on top;
- the ACK timeout is ``T_DATA + 2 us + SIFS + T_ACK + 2 us`` from the start of DATA; a retry
  counter reaching the limit drops the frame (total transmissions = limit);
- receivers ACK after SIFS regardless of carrier sense, drop duplicates by the 16-bit sequence
  number of the last frame from that source, and drop a DATA frame outright while an ACK of
  theirs is still pending;
- a frame arriving while another is being received is captured (ignored, NAV = EIFS + its
  airtime) when the first is >= CPThresh (10 dB) stronger, else both are lost (collision);
  a frame arriving while the station transmits is lost; a station that starts transmitting
  (an ACK) during a reception destroys that reception;
- the interface queue holds ``limit - 1`` frames (DropTail drops when ``len + 1 >= limit``) and
  hands the next one to the MAC synchronously inside ``tx_resume``;
- link layer: + 25 us down (before the queue) and + 25 us up (after the MAC), propagation d / c.

Stations 0 and 1 are the master and the slave (their frames come from the input list and go back
to the caller as deliveries and fate rows); stations 2.. are background stations (``channel.stations``,
netem/models/dcf.py), whose frames the kernel makes itself -- saturated (a new frame the moment the
MAC finishes one), CBR or Poisson into their own interface queue (a Gen timer, drawn from their own
uniform buffer) -- and counts in per-station counters and a delay histogram (`HIST_*`), never one
row per frame. Every station hears every other (one collision domain, no hidden terminals); each
frame reaches every other station after its pair's propagation delay with its pair's mean power
(``mean[src, r]``) plus a shadowing draw, and a station not addressed by a frame sets its NAV to
the frame's duration field and discards it (NS2 ``recv_timer`` address filtering). The link between
the master and the slave may also carry a correlated shadowing and fading process
(netem/fading.py): its samples on a time grid (``lk``, refilled by the caller through
STATUS_RADIO) are interpolated at each frame's arrival and added to the power.

Events are kept in fixed slots (12 timers, a small ring of frame arrivals and of link-layer
deliveries per station, and the input list) and the next one is found by a linear scan; ties go
to the earliest scheduled, which is NS2's calendar-queue order (FIFO among equal times), and every
event time is computed with the same floating-point expression NS2 uses (``now + delay``), so
exact ties (both stations resuming after DIFS with zero backoff) resolve the same way.

All state lives in two flat buffers, ``I`` (int64) and ``F`` (float64), laid out below (``SI + s *
N_SI + S_TX_STATE`` is station s's tx state); every offset is computed at import from a
declaration (`Layout`), and `DcfState` also exposes the blocks as named numpy views for the Python
side. Flat buffers are a speed decision: numba reference-counts every array argument of every
non-inlined call, and passing two arrays instead of twenty made an event ~5x cheaper. `run`
mutates the buffers in place and returns when the next event is past ``t_end``, or when it needs
more random numbers, output room or a new radio setting (the STATUS_* codes). Random numbers come
from pre-drawn buffers the caller refills (netem/models/dcf.py documents which generator fills
which buffer).
"""

from __future__ import annotations

import math

import numpy as np

from common.aot import Kernels
from common.layout import Layout  # the house's declared layouts

# Built ahead of time by `make` (common/aot.py): `teleop channel` then never imports numba. F, I,
# in_t, in_i as DcfState allocates them (C-contiguous); the status code back.
KERNELS = Kernels(__file__, "netem.models._dcf_aot", {"run": "i8(f8, f8, i8, f8[::1], i8[::1], f8[::1], i8[:, ::1])"})
njit = KERNELS.njit()  # numba's, or as written when the build runs

# --- event kinds and statuses -------------------------------------------------------------------
STATUS_DONE = 0  # next event is past t_end
STATUS_RNG = 1  # a random buffer is nearly empty: refill and call again
STATUS_OUT = 2  # an output buffer is nearly full: drain both and call again
STATUS_RADIO = 3  # next event is at or past t_radio: update the radio settings and call again

# the kinds of event `run` picks from (inputs win ties: their LL-down was scheduled earliest)
EV_INPUT, EV_TIMER, EV_ARRIVAL, EV_LLUP = range(4)

# deliveries: dv_i[n] = idx, dv_t[n] = delivery time (drained by the caller after every run)
# fate rows: out_i[n, RO_*] (ints), out_f[n, RO_F*] (floats)
OUT_DONE = 1  # the fate is final; f0 = delivery time (NaN), f1 = t_mac (NaN), f2 = t_offer;
#               followed by `attempts` OUT_ATTEMPT rows
OUT_ATTEMPT = 2  # one transmission of the frame above: f0 = DATA power at the receiver (dBm),
#                  f1 = its ACK's power back at the sender (NaN: no ACK was sent)
_ro = Layout()
RO_KIND = _ro.field()  # OUT_DONE / OUT_ATTEMPT
RO_IDX = _ro.field()  # input index of the frame
RO_OUTCOME = _ro.field()  # OC_*
RO_ATTEMPTS = _ro.field()
RO_STATION = _ro.field()
RO_SEQ = _ro.field()  # Frame.seq
N_OI = _ro.size
_rf = Layout()
RO_F0 = _rf.field()
RO_F1 = _rf.field()
RO_F2 = _rf.field()
N_OF = _rf.size

# inputs: in_t[n] = offer time, in_i[n, IN_*]
_in = Layout()
IN_STATION = _in.field()
IN_SEQ = _in.field()
IN_IDX = _in.field()
N_IN = _in.size

# outcomes, same order as netem.fates.OUTCOMES
OC_DELIVERED = 0
OC_QUEUE = 1
OC_RETRIES = 2
OC_COLLISION = 3

# --- timers -------------------------------------------------------------------------------------
N_TIMERS = 7
T_IF, T_NAV, T_RECV, T_SEND, T_DEFER, T_BACKOFF, T_GEN = range(N_TIMERS)  # Gen: background traffic

# stations: 0 master, 1 slave, then background ones; their kinds (si[s, S_KIND])
MAX_STA = 64
K_TELEOP, K_SATURATED, K_CBR, K_POISSON = range(4)
# background delay histogram: bin k holds delays in [HIST_T0 * HIST_R^k, HIST_T0 * HIST_R^(k+1))
N_HIST = 160
HIST_T0 = 1e-4
HIST_R = 1.1
LK_N = 1024  # link-process samples per window (lk[k, LK_*])

# MAC states (NS2 MacState subset)
MAC_IDLE, MAC_RECV, MAC_COLL, MAC_SEND, MAC_ACK = range(5)

# frame kinds
FR_DATA, FR_ACK = range(2)
# frame fates at their receiver (fr_i[:, FI_CAUSE])
CA_OK, CA_BELOW_CS, CA_BELOW_RX, CA_COLLISION, CA_BUSY = range(5)

FRAME_RING = 256  # frame ids are reused after this many frames (> what one reception can overlap)
ARRIVAL_RING = MAX_STA  # a receiver has at most one frame per other station still propagating
LLUP_RING = 64
DV_CAP = 1024  # deliveries per kernel call before it returns to have them drained
OUT_CAP = 4096  # fate rows before the caller flushes them into the FateLog
RNG_BLOCK = 1024  # pre-drawn random numbers per buffer
RNG_LOW = 4  # refill when fewer than this many draws remain (an event takes at most 2)
OUT_ROOM = 8  # + the retry limit: output rows one event may write at most
INF = math.inf

# --- per-station int fields: si[s, *] -----------------------------------------------------------
_si = Layout()
S_TX_STATE = _si.field()
S_RX_STATE = _si.field()
S_TX_ACTIVE = _si.field()
S_PKT_RX = _si.field()  # frame id being received, -1 none
S_PKT_CTRL = _si.field()  # 1: an ACK waits to be sent
S_CALLBACK = _si.field()  # 1: the MAC owes the queue a callback (NS2 callback_)
S_CW = _si.field()
S_SSRC = _si.field()
S_SLRC = _si.field()
S_STA_SEQNO = _si.field()
S_TX_IDX = _si.field()  # input index of pktTx_, -1 none
S_TX_SIZE = _si.field()  # its size at the MAC (bytes, header included)
S_TX_SCTRL = _si.field()
S_TX_ATT = _si.field()  # transmissions so far
S_TX_DELIVERED = _si.field()  # the receiver has passed it up
S_TX_LAST_FR = _si.field()  # frame id of its last transmission
S_Q_HEAD = _si.field()
S_Q_LEN = _si.field()
S_Q_BLOCKED = _si.field()
S_BO_PAUSED = _si.field()
S_BUSY0 = _si.field(N_TIMERS)  # timer busy flags, S_BUSY0 + T_*
S_AR_HEAD = _si.field()  # arrival ring
S_AR_LEN = _si.field()
S_LU_HEAD = _si.field()  # link-layer-up ring
S_LU_LEN = _si.field()
S_Q_PEAK = _si.field()
S_CTRL_IDX = _si.field()  # input index of the DATA frame the pending ACK acknowledges
S_TX_SEQ = _si.field()  # Frame.seq of pktTx_
S_KIND = _si.field()  # K_*
S_DST = _si.field()  # background: the station its frames go to
S_MAC_SIZE = _si.field()  # its DATA frames' size at the MAC (bytes, header included)
S_CTRL_DST = _si.field()  # the station the pending ACK goes to
S_SERIAL = _si.field()  # background: frames made so far (their input index)
S_N_GEN = _si.field()  # background counters: frames made, passed up at the receiver,
S_N_DELIV = _si.field()  # dropped at the queue, dropped at the retry limit, transmissions
S_N_QDROP = _si.field()
S_N_RDROP = _si.field()
S_N_TX = _si.field()
N_SI = _si.size

# --- per-station float fields: sf[s, *] ---------------------------------------------------------
_sf = Layout()
SF_NAV = _sf.field()
SF_BO_STIME = _sf.field()
SF_BO_RTIME = _sf.field()
SF_BO_DIFS = _sf.field()
SF_RECV_STIME = _sf.field()
SF_RECV_RTIME = _sf.field()
SF_TX_TXTIME = _sf.field()
SF_TX_T_DELIVER = _sf.field()
SF_TX_T_MAC = _sf.field()
SF_TX_T_OFFER = _sf.field()
SF_GEN_IVL = _sf.field()  # background: CBR interval or Poisson mean interval (s)
SF_DELAY_SUM = _sf.field()  # background: sum of the delays of the frames passed up
N_SF = _sf.size

# --- frame table (ring): fr_i[k, *], fr_f[k, *] -------------------------------------------------
_fi = Layout()
FI_KIND = _fi.field()
FI_SRC = _fi.field()
FI_IDX = _fi.field()
FI_SCTRL = _fi.field()
FI_ERR = _fi.field()
FI_CAUSE = _fi.field()
FI_ATT = _fi.field()
FI_DST = _fi.field()  # the station it is addressed to
FI_DUR = _fi.field()  # its duration field (us): the NAV of stations it is not addressed to
N_FI = _fi.size
_ff = Layout()
FF_TXTIME = _ff.field()
FF_PR = _ff.field()
N_FF = _ff.size

# --- per-attempt powers: at_f[s, attempt, *] ----------------------------------------------------
_powers = Layout()
AT_RX = _powers.field()  # the DATA copy at the receiver (dBm)
AT_ACK = _powers.field()  # its ACK back at the sender (dBm, NaN: none sent)
N_AT = _powers.size

# --- globals: gi[*], gf[*] ----------------------------------------------------------------------
_gi = Layout()
G_SEQ = _gi.field()  # scheduling counter (FIFO tie-break)
G_FR_NEXT = _gi.field()
G_IN_POS = _gi.field()  # next unconsumed input
G_OUT_N = _gi.field()
G_RN0 = _gi.field(MAX_STA)  # normal buffer positions, G_RN0 + station (its exchanges)
G_RU0 = _gi.field(MAX_STA)  # uniform buffer positions, G_RU0 + station
G_RNG_LOW = _gi.field()  # 1: some buffer has fewer than RNG_LOW draws left
G_EVENTS = _gi.field()  # events processed (for the benchmark)
G_DV_N = _gi.field()  # deliveries written
N_GI = _gi.size
_gf = Layout()
GF_NOW = _gf.field()
GF_NEXT_T = _gf.field()  # time of the next pending event (inf: none)
GF_LB = _gf.field()  # lower bound on the next delivery (inf: none foreseeable); right after GF_NEXT_T
N_GF = _gf.size

# --- configuration: cf[*] (floats), ci[*] (ints) ------------------------------------------------
_cf = Layout()
C_SLOT = _cf.field()
C_SIFS = _cf.field()
C_DIFS = _cf.field()
C_EIFS = _cf.field()
C_DATA_RATE = _cf.field()
C_BASIC_RATE = _cf.field()
C_PLCP_RATE = _cf.field()
C_LL = _cf.field()
C_PROP = _cf.field()
C_MEAN = _cf.field()
C_SIGMA = _cf.field()
C_RX = _cf.field()
C_CS = _cf.field()
C_CP_DB = _cf.field()
C_MAXPROP = _cf.field()
C_SIGMA_TP = _cf.field()  # the iid shadowing sigma of the master-slave pair (0 under correlated shadowing)
C_LK_T0 = _cf.field()  # the link process's window: first sample time, sample step
C_LK_DT = _cf.field()
N_CF = _cf.size
_ci = Layout()
CI_CW_MIN = _ci.field()
CI_CW_MAX = _ci.field()
CI_SRL = _ci.field()
CI_LRL = _ci.field()
CI_RTS_THR = _ci.field()
CI_QLIM = _ci.field()
CI_BACKOFF_STD = _ci.field()
CI_PLCP_LEN = _ci.field()  # bytes, as NS2's PHY_MIB computes them
CI_HDR_LEN = _ci.field()
CI_ACK_LEN = _ci.field()
CI_SIZE = _ci.field()  # IP packet size of every frame (NS2 'size'; airtime only)
CI_NSTA = _ci.field()  # stations on the medium (2 + background)
CI_LINK = _ci.field()  # 1: the master-slave link carries the correlated process (lk)
N_CI = _ci.size

# --- packed state: every array above is a view into one int64 and one float64 buffer, so a
# kernel call passes a handful of arguments (numba's dispatch costs ~80 ns per array argument).
# The fixed part comes first; the queue and the per-attempt arrays come last and are sized from
# the configuration (queue_limit, retry limits): see `tail_layouts`.
_ib = Layout()
OI_CI = _ib.field(N_CI, view="ci")  # first, so the kernel writes I[CI_QLIM]
OI_SI = _ib.field(MAX_STA, N_SI, view="si")
OI_GI = _ib.field(N_GI, view="gi")
OI_TM_SEQ = _ib.field(MAX_STA, N_TIMERS, view="tm_seq")
OI_FR_I = _ib.field(FRAME_RING, N_FI, view="fr_i")
OI_AR_SEQ = _ib.field(MAX_STA, ARRIVAL_RING, view="ar_seq")
OI_AR_FR = _ib.field(MAX_STA, ARRIVAL_RING, view="ar_fr")
OI_CACHE = _ib.field(MAX_STA, MAX_STA, view="cache")  # cache[r, src]: NS2 cache_[src].seqno at r
OI_HIST = _ib.field(MAX_STA, N_HIST, view="hist")
OI_LU_SEQ = _ib.field(2, LLUP_RING, view="lu_seq")
OI_LU_IDX = _ib.field(2, LLUP_RING, view="lu_idx")
OI_OUT_I = _ib.field(OUT_CAP, N_OI, view="out_i")
OI_DV_I = _ib.field(DV_CAP, view="dv_i")
OI_Q = _ib.size  # then q_idx, q_seq
_fb = Layout()
OF_CF = _fb.field(N_CF, view="cf")  # first, so the kernel reads F[C_SLOT]
OF_SF = _fb.field(MAX_STA, N_SF, view="sf")
OF_GF = _fb.field(N_GF, view="gf")
OF_TM_T = _fb.field(MAX_STA, N_TIMERS, view="tm_t")
OF_FR_F = _fb.field(FRAME_RING, N_FF, view="fr_f")
OF_AR_T = _fb.field(MAX_STA, ARRIVAL_RING, view="ar_t")
OF_LU_T = _fb.field(2, LLUP_RING, view="lu_t")
OF_RN = _fb.field(MAX_STA, RNG_BLOCK, view="rn")
OF_RU = _fb.field(MAX_STA, RNG_BLOCK, view="ru")
OF_MEAN = _fb.field(MAX_STA, MAX_STA, view="mean")  # mean[src, r]: mean power at r of src's frames (dBm)
OF_PROP = _fb.field(MAX_STA, MAX_STA, view="prop")  # propagation delay between two stations (s)
_lk = Layout()
LK_SH = _lk.field()  # correlated shadowing (dB)
LK_I = _lk.field()  # small-scale fading gain, in phase and quadrature (E[I^2 + Q^2] = 1)
LK_Q = _lk.field()
N_LK = _lk.size
OF_LK = _fb.field(LK_N, N_LK, view="lk")
OF_OUT_F = _fb.field(OUT_CAP, N_OF, view="out_f")
OF_DV_T = _fb.field(DV_CAP, view="dv_t")
OF_Q = _fb.size  # then q_t, at_f
assert OI_CI == 0 and OF_CF == 0
# short names for the bases, as the kernel spells them: I[SI + s * N_SI + S_TX_STATE] is
# station s's tx state, F[TT + s * N_TIMERS + T_SEND] the expiry of its Send timer
SI, SF, GI, GF = OI_SI, OF_SF, OI_GI, OF_GF
TQ, TT = OI_TM_SEQ, OF_TM_T
FRI, FRF = OI_FR_I, OF_FR_F
ART, ARQ, ARF = OF_AR_T, OI_AR_SEQ, OI_AR_FR
LUT, LUQ, LUI = OF_LU_T, OI_LU_SEQ, OI_LU_IDX
RN, RU, OUTI, OUTF, DVI, DVT = OF_RN, OF_RU, OI_OUT_I, OF_OUT_F, OI_DV_I, OF_DV_T
CACHE, HIST, MEAN, PROP, LK = OI_CACHE, OI_HIST, OF_MEAN, OF_PROP, OF_LK


def tail_layouts(qcap: int, lim: int) -> tuple[Layout, Layout]:
    """The configuration-sized ends of the two buffers (the kernel's `_oq_seq`, `_oat` agree)."""
    ti = Layout(OI_Q)
    ti.field(MAX_STA, qcap, view="q_idx")
    ti.field(MAX_STA, qcap, view="q_seq")
    tf = Layout(OF_Q)
    tf.field(MAX_STA, qcap, view="q_t")
    tf.field(MAX_STA, lim, N_AT, view="at_f")
    return ti, tf


class DcfState:
    """Every array the kernel reads or writes; built once per model, mutated in place by `run`.

    The named attributes (``si``, ``gf``, ...) are views into ``ibuf`` / ``fbuf``, made from the
    layouts above.
    """

    ci: np.ndarray
    si: np.ndarray
    gi: np.ndarray
    tm_seq: np.ndarray
    fr_i: np.ndarray
    ar_seq: np.ndarray
    ar_fr: np.ndarray
    lu_seq: np.ndarray
    lu_idx: np.ndarray
    out_i: np.ndarray
    dv_i: np.ndarray
    q_idx: np.ndarray
    q_seq: np.ndarray
    cf: np.ndarray
    sf: np.ndarray
    gf: np.ndarray
    tm_t: np.ndarray
    fr_f: np.ndarray
    ar_t: np.ndarray
    lu_t: np.ndarray
    rn: np.ndarray
    ru: np.ndarray
    out_f: np.ndarray
    dv_t: np.ndarray
    q_t: np.ndarray
    at_f: np.ndarray
    cache: np.ndarray
    hist: np.ndarray
    mean: np.ndarray
    prop: np.ndarray
    lk: np.ndarray

    def __init__(self, cf: np.ndarray, ci: np.ndarray, in_cap: int = 1024) -> None:
        nsta = int(ci[CI_NSTA])
        if not 2 <= nsta <= MAX_STA:
            raise ValueError(f"dcf: {nsta} stations on the medium (at most {MAX_STA})")
        ti, tf = tail_layouts(int(ci[CI_QLIM]) + 1, max(int(ci[CI_SRL]), int(ci[CI_LRL])))
        self.ibuf = np.zeros(ti.size, dtype=np.int64)
        self.fbuf = np.zeros(tf.size, dtype=np.float64)
        for layout, buf in ((_ib, self.ibuf), (ti, self.ibuf), (_fb, self.fbuf), (tf, self.fbuf)):
            for name, view in layout.views(buf).items():
                setattr(self, name, view)
        self.ci[:] = ci
        self.cf[:] = cf
        self.tm_seq[:] = -1
        self.in_t = np.zeros(in_cap, dtype=np.float64)
        self.in_i = np.zeros((in_cap, N_IN), dtype=np.int64)
        for s in range(nsta):
            self.si[s, S_PKT_RX] = -1
            self.si[s, S_TX_IDX] = -1
            self.si[s, S_TX_LAST_FR] = -1
            self.si[s, S_CW] = ci[CI_CW_MIN]
            self.si[s, S_STA_SEQNO] = 1
            self.si[s, S_MAC_SIZE] = ci[CI_SIZE] + ci[CI_HDR_LEN]
        self.gi[G_RN0:G_RN0 + MAX_STA] = RNG_BLOCK  # empty: the caller fills before the first run
        self.gi[G_RU0:G_RU0 + MAX_STA] = RNG_BLOCK
        self.gi[G_RNG_LOW] = 1
        self.gf[GF_NEXT_T] = INF
        self.gf[GF_LB] = INF

    def run(self, t_end: float, t_radio: float, n_in: int) -> int:
        return run(t_end, t_radio, n_in, self.fbuf, self.ibuf, self.in_t, self.in_i)

    def add_background(self, s: int, kind: int, dst: int, mac_size_B: int, interval_s: float,
                       t_first_s: float) -> None:
        """Make station ``s`` a background station; its Gen timer first fires at ``t_first_s`` (the
        first frame's making + LL)
        (call in station order before the first run: the timers' FIFO order is the call order)."""
        si = self.si[s]
        si[S_KIND] = kind
        si[S_DST] = dst
        si[S_MAC_SIZE] = mac_size_B
        self.sf[s, SF_GEN_IVL] = interval_s
        si[S_BUSY0 + T_GEN] = 1
        self.tm_t[s, T_GEN] = t_first_s
        self.tm_seq[s, T_GEN] = self.gi[G_SEQ]
        self.gi[G_SEQ] += 1


# --- small helpers (NS2 inline functions) -------------------------------------------------------

@njit(cache=True, inline="always")
def _qcap(I):
    return I[CI_QLIM] + 1


@njit(cache=True, inline="always")
def _lim(I):
    return max(I[CI_SRL], I[CI_LRL])


@njit(cache=True, inline="always")
def _oq_seq(I):
    return OI_Q + MAX_STA * _qcap(I)  # q_seq follows q_idx in I


@njit(cache=True, inline="always")
def _oat(I):
    return OF_Q + MAX_STA * _qcap(I)  # at_f follows q_t in F


@njit(cache=True, inline="always")
def _at(s, j, I):
    """Offset in F of station s's attempt j powers (+ AT_RX, + AT_ACK)."""
    return _oat(I) + (s * _lim(I) + j) * N_AT


@njit(cache=True, inline="always")
def _txtime(size, rate, I, F):
    """Mac802_11::txtime(psz, drt): PLCP at the PLCP rate, the rest at ``rate``."""
    dsz = size - I[CI_PLCP_LEN]
    plcp_hdr = I[CI_PLCP_LEN] << 3
    return float(plcp_hdr) / F[C_PLCP_RATE] + float(dsz << 3) / rate


@njit(cache=True, inline="always")
def _usec(t):
    return math.floor(t * 1e6 + 0.5)


@njit(cache=True, inline="always")
def _draw(pos0, buf, s, I, F):
    """Station s's next number from buffer ``buf`` (RU: uniforms, for its backoffs and Poisson gaps;
    RN: normals, for its exchanges and what it overhears), its position at ``pos0`` + s; flags the
    buffers for a refill when it runs low."""
    p = I[GI + pos0 + s]
    I[GI + pos0 + s] = p + 1
    I[GI + G_RNG_LOW] = max(I[GI + G_RNG_LOW], int(p + 1 + RNG_LOW > RNG_BLOCK))
    return F[buf + s * RNG_BLOCK + p]


@njit(cache=True, inline="always")
def _link_db(F):
    """The master-slave link's correlated process at now: shadowing + 10 log10 |h|^2 (dB),
    linearly interpolated between the caller's samples (in phase and quadrature, not in dB)."""
    u = (F[GF + GF_NOW] - F[C_LK_T0]) / F[C_LK_DT]
    k = min(max(int(u), 0), LK_N - 2)
    fr = u - k
    a = LK + k * N_LK
    b = a + N_LK
    sh = F[a + LK_SH] + fr * (F[b + LK_SH] - F[a + LK_SH])
    gi = F[a + LK_I] + fr * (F[b + LK_I] - F[a + LK_I])
    gq = F[a + LK_Q] + fr * (F[b + LK_Q] - F[a + LK_Q])
    return sh + 10.0 * math.log10(gi * gi + gq * gq + 1e-30)


@njit(cache=True, inline="always")
def _is_idle(s, I, F):
    if I[SI + s * N_SI + S_RX_STATE] != MAC_IDLE or I[SI + s * N_SI + S_TX_STATE] != MAC_IDLE:
        return False
    return not F[SF + s * N_SF + SF_NAV] > F[GF + GF_NOW]


@njit(cache=True, inline="always")
def _sched(s, k, delay, I, F):
    """MacTimer::start(delay): busy, fires at now + delay."""
    I[SI + s * N_SI + S_BUSY0 + k] = 1
    F[TT + s * N_TIMERS + k] = F[GF + GF_NOW] + delay
    I[TQ + s * N_TIMERS + k] = I[GI + G_SEQ]
    I[GI + G_SEQ] += 1


@njit(cache=True, inline="always")
def _stop(s, k, I, F):
    I[SI + s * N_SI + S_BUSY0 + k] = 0
    I[TQ + s * N_TIMERS + k] = -1


@njit(cache=True, inline="always")
def _backoff_start(s, difs, I, F):
    """BackoffTimer::start(cw_, is_idle(), difs): the slots are drawn now, idle or not."""
    cw = I[SI + s * N_SI + S_CW]
    u = _draw(G_RU0, RU, s, I, F)
    slots = int(u * (cw + 1)) if I[CI_BACKOFF_STD] else int(u * cw)
    I[SI + s * N_SI + S_BUSY0 + T_BACKOFF] = 1
    I[SI + s * N_SI + S_BO_PAUSED] = 0
    F[SF + s * N_SF + SF_BO_STIME] = F[GF + GF_NOW]
    F[SF + s * N_SF + SF_BO_RTIME] = slots * F[C_SLOT]
    F[SF + s * N_SF + SF_BO_DIFS] = difs
    if not _is_idle(s, I, F):
        I[SI + s * N_SI + S_BO_PAUSED] = 1
        I[TQ + s * N_TIMERS + T_BACKOFF] = -1
    else:
        F[TT + s * N_TIMERS + T_BACKOFF] = F[GF + GF_NOW] + (F[SF + s * N_SF + SF_BO_RTIME] + difs)
        I[TQ + s * N_TIMERS + T_BACKOFF] = I[GI + G_SEQ]
        I[GI + G_SEQ] += 1


@njit(cache=True, inline="always")
def _backoff_pause(s, I, F):
    rt = F[SF + s * N_SF + SF_BO_STIME] + F[SF + s * N_SF + SF_BO_DIFS]
    sr = F[GF + GF_NOW] - rt
    slots = int(sr / F[C_SLOT])
    if slots < 0:
        slots = 0
    I[SI + s * N_SI + S_BO_PAUSED] = 1
    F[SF + s * N_SF + SF_BO_RTIME] -= slots * F[C_SLOT]
    F[SF + s * N_SF + SF_BO_DIFS] = 0.0
    I[TQ + s * N_TIMERS + T_BACKOFF] = -1


@njit(cache=True, inline="always")
def _backoff_resume(s, difs, I, F):
    I[SI + s * N_SI + S_BO_PAUSED] = 0
    F[SF + s * N_SF + SF_BO_STIME] = F[GF + GF_NOW]
    F[SF + s * N_SF + SF_BO_DIFS] = difs
    F[TT + s * N_TIMERS + T_BACKOFF] = F[GF + GF_NOW] + (F[SF + s * N_SF + SF_BO_RTIME] + difs)
    I[TQ + s * N_TIMERS + T_BACKOFF] = I[GI + G_SEQ]
    I[GI + G_SEQ] += 1


@njit(cache=True, inline="always")
def _check_backoff(s, I, F):
    """Mac802_11::checkBackoffTimer, run on every rx/tx state change."""
    idle = _is_idle(s, I, F)
    if idle and I[SI + s * N_SI + S_BO_PAUSED]:
        _backoff_resume(s, F[C_DIFS], I, F)
    if not idle and I[SI + s * N_SI + S_BUSY0 + T_BACKOFF] and not I[SI + s * N_SI + S_BO_PAUSED]:
        _backoff_pause(s, I, F)


@njit(cache=True, inline="always")
def _set_nav(s, us, I, F):
    t = us * 1e-6
    if F[GF + GF_NOW] + t > F[SF + s * N_SF + SF_NAV]:
        F[SF + s * N_SF + SF_NAV] = F[GF + GF_NOW] + t
        _sched(s, T_NAV, t, I, F)  # stop + start


@njit(cache=True, inline="always")
def _emit(kind, idx, outcome, attempts, station, seq, f0, f1, f2, I, F):
    n = I[GI + G_OUT_N]
    I[OUTI + n * N_OI + RO_KIND] = kind
    I[OUTI + n * N_OI + RO_IDX] = idx
    I[OUTI + n * N_OI + RO_OUTCOME] = outcome
    I[OUTI + n * N_OI + RO_ATTEMPTS] = attempts
    I[OUTI + n * N_OI + RO_STATION] = station
    I[OUTI + n * N_OI + RO_SEQ] = seq
    F[OUTF + n * N_OF + RO_F0] = f0
    F[OUTF + n * N_OF + RO_F1] = f1
    F[OUTF + n * N_OF + RO_F2] = f2
    I[GI + G_OUT_N] = n + 1


@njit(cache=True, inline="always")
def _new_frame(kind, src, dst, dur, idx, sctrl, txtime, I, F):
    f = I[GI + G_FR_NEXT]
    I[GI + G_FR_NEXT] = (f + 1) % FRAME_RING
    I[FRI + f * N_FI + FI_KIND] = kind
    I[FRI + f * N_FI + FI_SRC] = src
    I[FRI + f * N_FI + FI_IDX] = idx
    I[FRI + f * N_FI + FI_SCTRL] = sctrl
    I[FRI + f * N_FI + FI_ERR] = 0
    I[FRI + f * N_FI + FI_CAUSE] = CA_OK
    I[FRI + f * N_FI + FI_DST] = dst
    I[FRI + f * N_FI + FI_DUR] = dur
    F[FRF + f * N_FF + FF_TXTIME] = txtime
    F[FRF + f * N_FF + FF_PR] = math.nan
    return f


# --- the kernel ---------------------------------------------------------------------------------

@njit(cache=True)
def run(t_end, t_radio, n_in, F, I, in_t, in_i):
    """Process events in time order up to and including ``t_end``; see the module docstring."""
    status = STATUS_DONE
    while True:
        if _out_full(I):
            status = STATUS_OUT
            break
        if _rng_low(I):
            status = STATUS_RNG
            break
        # ---- the next event: inputs win ties (their LL-down was scheduled earliest) ----
        # (written out here: as a helper, inlined or not, numba adds reference counting of the
        # arrays to every event, ~20 % of the kernel's time; so do branchy inlined helpers)
        bt = INF
        bseq = -1
        bkind = -1
        bs = 0
        bk = 0
        pos = I[GI + G_IN_POS]
        if pos < n_in:
            bt = in_t[pos] + F[C_LL]
            bkind = EV_INPUT
        for s in range(I[CI_NSTA]):
            for k in range(N_TIMERS):
                q = I[TQ + s * N_TIMERS + k]
                if q >= 0:
                    t = F[TT + s * N_TIMERS + k]
                    if t < bt or (t == bt and bkind != EV_INPUT and q < bseq):
                        bt, bseq, bkind, bs, bk = t, q, EV_TIMER, s, k
            if I[SI + s * N_SI + S_AR_LEN] > 0:
                h = I[SI + s * N_SI + S_AR_HEAD]
                t = F[ART + s * ARRIVAL_RING + h]
                if t < bt or (t == bt and bkind != EV_INPUT and I[ARQ + s * ARRIVAL_RING + h] < bseq):
                    bt, bseq, bkind, bs = t, I[ARQ + s * ARRIVAL_RING + h], EV_ARRIVAL, s
        for s in range(2):  # only the master and the slave pass frames up to the caller
            if I[SI + s * N_SI + S_LU_LEN] > 0:
                h = I[SI + s * N_SI + S_LU_HEAD]
                t = F[LUT + s * LLUP_RING + h]
                if t < bt or (t == bt and bkind != EV_INPUT and I[LUQ + s * LLUP_RING + h] < bseq):
                    bt, bseq, bkind, bs = t, I[LUQ + s * LLUP_RING + h], EV_LLUP, s
        if bkind < 0 or bt > t_end:
            break
        if bt >= t_radio:
            status = STATUS_RADIO
            break
        # ---- handle it ----
        F[GF + GF_NOW] = bt
        I[GI + G_EVENTS] += 1
        if bkind == EV_INPUT:
            I[GI + G_IN_POS] = pos + 1
            _ifq_recv(in_i[pos, IN_STATION], in_i[pos, IN_IDX], in_i[pos, IN_SEQ], in_t[pos], I, F)
        elif bkind == EV_TIMER:
            I[TQ + bs * N_TIMERS + bk] = -1
            I[SI + bs * N_SI + S_BUSY0 + bk] = 0
            if bk == T_IF:
                I[SI + bs * N_SI + S_TX_ACTIVE] = 0  # txHandler
            elif bk == T_NAV:
                if _is_idle(bs, I, F) and I[SI + bs * N_SI + S_BO_PAUSED]:  # navHandler
                    _backoff_resume(bs, F[C_DIFS], I, F)
            elif bk == T_RECV:
                _recv_timer(bs, I, F)
            elif bk == T_SEND:
                _send_timer(bs, I, F)
            elif bk == T_DEFER:
                _defer_handler(bs, I, F)
            elif bk == T_BACKOFF:
                _backoff_handler(bs, I, F)
            else:
                _gen_handler(bs, I, F)
        elif bkind == EV_ARRIVAL:
            _phy_recv(bs, I, F)
        else:
            _llup(bs, bt, I, F)
    _summarise(n_in, in_t, I, F)
    return status


@njit(cache=True, inline="always")
def _out_full(I):
    """The next event might write more fate or delivery rows than there is room for."""
    # `|`, not `or`: a branch here would make numba count references to I on every event
    return (I[GI + G_OUT_N] + OUT_ROOM + _lim(I) > OUT_CAP) | (I[GI + G_DV_N] + 2 > DV_CAP)


@njit(cache=True, inline="always")
def _rng_low(I):
    """The next event might draw more random numbers than a buffer has left (`_draw`)."""
    return I[GI + G_RNG_LOW] != 0


@njit(cache=True, inline="always")
def _llup(s, t, I, F):
    """The link layer of station s passes the head of its ring up at t: one delivery row."""
    h = I[SI + s * N_SI + S_LU_HEAD]
    I[SI + s * N_SI + S_LU_HEAD] = (h + 1) % LLUP_RING
    I[SI + s * N_SI + S_LU_LEN] -= 1
    n = I[GI + G_DV_N]
    I[DVI + n] = I[LUI + s * LLUP_RING + h]
    F[DVT + n] = t
    I[GI + G_DV_N] = n + 1


@njit(cache=True)
def _summarise(n_in, in_t, I, F):
    """GF_NEXT_T: the next pending event; GF_LB: no delivery can happen before it.

    A delivery needs a DATA frame on the air. One being received cleanly is passed up at its end
    + LL; one still propagating at arrival + airtime + LL. A new one starts only when a backoff or
    defer timer fires (known times), and any other event can start those timers at the earliest
    SIFS later (a backoff always waits DIFS first; a defer is SIFS); then airtime + LL.
    """
    nxt = INF
    other = INF  # events that are neither backoff nor defer expiries
    tx = INF  # earliest possible start of a DATA transmission
    pos = I[GI + G_IN_POS]
    if pos < n_in:
        nxt = other = in_t[pos] + F[C_LL]
    lb = INF
    for s in range(I[CI_NSTA]):
        for k in range(N_TIMERS):
            if I[TQ + s * N_TIMERS + k] >= 0:
                t = F[TT + s * N_TIMERS + k]
                nxt = min(nxt, t)
                if k in (T_BACKOFF, T_DEFER):
                    tx = min(tx, t)
                else:
                    other = min(other, t)
        n = I[SI + s * N_SI + S_AR_LEN]
        if n > 0:
            h = I[SI + s * N_SI + S_AR_HEAD]
            nxt = min(nxt, F[ART + s * ARRIVAL_RING + h])
            other = min(other, F[ART + s * ARRIVAL_RING + h])
            for j in range(n):
                hh = (h + j) % ARRIVAL_RING
                f = I[ARF + s * ARRIVAL_RING + hh]
                if I[FRI + f * N_FI + FI_KIND] == FR_DATA:
                    lb = min(lb, F[ART + s * ARRIVAL_RING + hh] + F[FRF + f * N_FF + FF_TXTIME] + F[C_LL])
        if s < 2 and I[SI + s * N_SI + S_LU_LEN] > 0:
            t = F[LUT + s * LLUP_RING + I[SI + s * N_SI + S_LU_HEAD]]
            nxt = min(nxt, t)
            lb = min(lb, t)
        r = I[SI + s * N_SI + S_PKT_RX]
        clean_data = r >= 0 and I[FRI + r * N_FI + FI_KIND] == FR_DATA and not I[FRI + r * N_FI + FI_ERR]
        if I[SI + s * N_SI + S_RX_STATE] == MAC_RECV and clean_data:
            lb = min(lb, F[TT + s * N_TIMERS + T_RECV] + F[C_LL])
    tx = min(tx, other + F[C_SIFS])
    t_data = _txtime(I[CI_SIZE] + I[CI_HDR_LEN], F[C_DATA_RATE], I, F)
    F[GF + GF_NEXT_T] = nxt
    F[GF + GF_LB] = min(lb, tx + t_data + F[C_LL])


# --- interface queue and MAC entry --------------------------------------------------------------

@njit(cache=True)
def _ifq_recv(s, idx, seq, t_offer, I, F):
    """Queue::recv with DropTail::enque: enqueue (or tail-drop), then hand over if unblocked."""
    qcap = _qcap(I)
    if I[SI + s * N_SI + S_Q_LEN] + 1 >= I[CI_QLIM]:
        if s >= 2:
            I[SI + s * N_SI + S_N_QDROP] += 1
        else:
            _emit(OUT_DONE, idx, OC_QUEUE, 0, s, seq, math.nan, math.nan, t_offer, I, F)
        return
    tail = (I[SI + s * N_SI + S_Q_HEAD] + I[SI + s * N_SI + S_Q_LEN]) % qcap
    I[OI_Q + s * _qcap(I) + tail] = idx
    I[_oq_seq(I) + s * _qcap(I) + tail] = seq
    F[OF_Q + s * _qcap(I) + tail] = t_offer
    I[SI + s * N_SI + S_Q_LEN] += 1
    if not I[SI + s * N_SI + S_Q_BLOCKED]:
        h = I[SI + s * N_SI + S_Q_HEAD]
        I[SI + s * N_SI + S_Q_HEAD] = (h + 1) % qcap
        I[SI + s * N_SI + S_Q_LEN] -= 1
        I[SI + s * N_SI + S_Q_BLOCKED] = 1
        _mac_send(s, I[OI_Q + s * _qcap(I) + h], I[_oq_seq(I) + s * _qcap(I) + h], F[OF_Q + s * _qcap(I) + h], I, F)
    if I[SI + s * N_SI + S_Q_LEN] > I[SI + s * N_SI + S_Q_PEAK]:
        I[SI + s * N_SI + S_Q_PEAK] = I[SI + s * N_SI + S_Q_LEN]


@njit(cache=True)
def _queue_resume(s, I, F):
    if I[SI + s * N_SI + S_KIND] == K_SATURATED:  # its queue is never empty: a new frame now
        _mac_send(s, _bg_make(s, I), 0, F[GF + GF_NOW], I, F)
    elif I[SI + s * N_SI + S_Q_LEN] > 0:
        qcap = _qcap(I)
        h = I[SI + s * N_SI + S_Q_HEAD]
        I[SI + s * N_SI + S_Q_HEAD] = (h + 1) % qcap
        I[SI + s * N_SI + S_Q_LEN] -= 1
        _mac_send(s, I[OI_Q + s * _qcap(I) + h], I[_oq_seq(I) + s * _qcap(I) + h], F[OF_Q + s * _qcap(I) + h], I, F)
    else:
        I[SI + s * N_SI + S_Q_BLOCKED] = 0


@njit(cache=True)
def _mac_send(s, idx, seq, t_offer, I, F):
    """Mac802_11::send + sendDATA: the frame becomes pktTx_; DIFS + backoff if the medium is idle."""
    I[SI + s * N_SI + S_CALLBACK] = 1
    mac_size = I[SI + s * N_SI + S_MAC_SIZE]
    I[SI + s * N_SI + S_TX_IDX] = idx
    I[SI + s * N_SI + S_TX_SEQ] = seq
    F[SF + s * N_SF + SF_TX_T_OFFER] = t_offer
    I[SI + s * N_SI + S_TX_SIZE] = mac_size
    I[SI + s * N_SI + S_TX_ATT] = 0
    I[SI + s * N_SI + S_TX_DELIVERED] = 0
    I[SI + s * N_SI + S_TX_LAST_FR] = -1
    F[SF + s * N_SF + SF_TX_TXTIME] = _txtime(mac_size, F[C_DATA_RATE], I, F)
    F[SF + s * N_SF + SF_TX_T_DELIVER] = math.nan
    F[SF + s * N_SF + SF_TX_T_MAC] = F[GF + GF_NOW]
    I[SI + s * N_SI + S_TX_SCTRL] = I[SI + s * N_SI + S_STA_SEQNO] & 0xFFFF  # dh_scontrol is a u_int16_t
    I[SI + s * N_SI + S_STA_SEQNO] += 1
    if not I[SI + s * N_SI + S_BUSY0 + T_BACKOFF]:
        if _is_idle(s, I, F):
            if not I[SI + s * N_SI + S_BUSY0 + T_DEFER]:
                _backoff_start(s, F[C_DIFS], I, F)
        else:
            _backoff_start(s, 0.0, I, F)


@njit(cache=True, inline="always")
def _bg_make(s, I):
    """A new frame of background station s: its input index (a serial of its own)."""
    n = I[SI + s * N_SI + S_SERIAL]
    I[SI + s * N_SI + S_SERIAL] = n + 1
    I[SI + s * N_SI + S_N_GEN] += 1
    return n


@njit(cache=True)
def _gen_handler(s, I, F):
    """Background station s's Gen timer, LL after the frame was made (its link layer's delay, as
    for the teleoperation frames): saturated, its first frame goes to the MAC (the next ones come
    in `_queue_resume`); CBR and Poisson, a frame enters its queue and the next is timed."""
    kind = I[SI + s * N_SI + S_KIND]
    t_made = F[GF + GF_NOW] - F[C_LL]
    if kind == K_SATURATED:
        I[SI + s * N_SI + S_Q_BLOCKED] = 1
        _mac_send(s, _bg_make(s, I), 0, t_made, I, F)
        return
    _ifq_recv(s, _bg_make(s, I), 0, t_made, I, F)
    ivl = F[SF + s * N_SF + SF_GEN_IVL]
    if kind == K_POISSON:
        ivl = -ivl * math.log(1.0 - _draw(G_RU0, RU, s, I, F))
    _sched(s, T_GEN, ivl, I, F)


@njit(cache=True)
def _bg_delivered(src, I, F):
    """src's current frame was passed up at its receiver: count it and its delay (queue included)."""
    I[SI + src * N_SI + S_TX_DELIVERED] = 1
    I[SI + src * N_SI + S_N_DELIV] += 1
    dly = F[GF + GF_NOW] + F[C_LL] - F[SF + src * N_SF + SF_TX_T_OFFER]
    F[SF + src * N_SF + SF_DELAY_SUM] += dly
    k = int(math.log(max(dly, HIST_T0) / HIST_T0) / math.log(HIST_R))
    I[HIST + src * N_HIST + min(k, N_HIST - 1)] += 1


# --- transmit side ------------------------------------------------------------------------------

@njit(cache=True, inline="always")
def _set_tx_state(s, v, I, F):
    I[SI + s * N_SI + S_TX_STATE] = v
    _check_backoff(s, I, F)


@njit(cache=True, inline="always")
def _set_rx_state(s, v, I, F):
    I[SI + s * N_SI + S_RX_STATE] = v
    _check_backoff(s, I, F)


@njit(cache=True)
def _transmit(s, f, timeout, I, F):
    """Mac802_11::transmit: on the air now, at the other station after d/c; Send and IF timers."""
    I[SI + s * N_SI + S_TX_ACTIVE] = 1
    if I[SI + s * N_SI + S_RX_STATE] != MAC_IDLE:  # sending (an ACK) over a reception destroys it
        r = I[SI + s * N_SI + S_PKT_RX]
        I[FRI + r * N_FI + FI_ERR] = 1
        I[FRI + r * N_FI + FI_CAUSE] = CA_COLLISION
    for o in range(I[CI_NSTA]):  # every other station hears it (one collision domain)
        if o == s:
            continue
        n = I[SI + o * N_SI + S_AR_LEN]
        if n >= ARRIVAL_RING:
            raise RuntimeError("dcf: arrival ring overflow")
        t = F[GF + GF_NOW] + F[PROP + s * MAX_STA + o]
        # kept in time order: a frame sent later from nearer can arrive first (with two stations,
        # or equal distances, every new arrival goes at the tail); equal times stay FIFO
        h = I[SI + o * N_SI + S_AR_HEAD]
        j = n
        while j > 0:
            prev = (h + j - 1) % ARRIVAL_RING
            if not F[ART + o * ARRIVAL_RING + prev] > t:
                break
            cur = (h + j) % ARRIVAL_RING
            F[ART + o * ARRIVAL_RING + cur] = F[ART + o * ARRIVAL_RING + prev]
            I[ARQ + o * ARRIVAL_RING + cur] = I[ARQ + o * ARRIVAL_RING + prev]
            I[ARF + o * ARRIVAL_RING + cur] = I[ARF + o * ARRIVAL_RING + prev]
            j -= 1
        slot = (h + j) % ARRIVAL_RING
        F[ART + o * ARRIVAL_RING + slot] = t
        I[ARQ + o * ARRIVAL_RING + slot] = I[GI + G_SEQ]
        I[GI + G_SEQ] += 1
        I[ARF + o * ARRIVAL_RING + slot] = f
        I[SI + o * N_SI + S_AR_LEN] = n + 1
    _sched(s, T_SEND, timeout, I, F)
    _sched(s, T_IF, F[FRF + f * N_FF + FF_TXTIME], I, F)


@njit(cache=True)
def _check_pktTx(s, I, F):
    if I[SI + s * N_SI + S_TX_IDX] < 0:
        return
    if not _is_idle(s, I, F):  # busy as the backoff ended: double cw and back off again
        I[SI + s * N_SI + S_CW] = min(2 * I[SI + s * N_SI + S_CW] + 1, I[CI_CW_MAX])
        _backoff_start(s, 0.0, I, F)
        return
    _set_tx_state(s, MAC_SEND, I, F)
    txt = F[SF + s * N_SF + SF_TX_TXTIME]
    t_ack = _txtime(I[CI_ACK_LEN], F[C_BASIC_RATE], I, F)
    timeout = txt + F[C_MAXPROP] + F[C_SIFS] + t_ack + F[C_MAXPROP]
    I[SI + s * N_SI + S_TX_ATT] += 1
    I[SI + s * N_SI + S_N_TX] += 1
    dst = 1 - s if s < 2 else I[SI + s * N_SI + S_DST]
    dur = _usec(t_ack + F[C_SIFS])  # NS2 sendDATA: dh_duration = usec(txtime(ACK) + SIFS)
    f = _new_frame(FR_DATA, s, dst, dur, I[SI + s * N_SI + S_TX_IDX], I[SI + s * N_SI + S_TX_SCTRL], txt, I, F)
    I[FRI + f * N_FI + FI_ATT] = I[SI + s * N_SI + S_TX_ATT] - 1
    a = _at(s, I[SI + s * N_SI + S_TX_ATT] - 1, I)
    F[a + AT_RX] = math.nan
    F[a + AT_ACK] = math.nan
    I[SI + s * N_SI + S_TX_LAST_FR] = f
    _transmit(s, f, timeout, I, F)


@njit(cache=True)
def _backoff_handler(s, I, F):
    """BackoffTimer::handle (the timer is done) then Mac802_11::backoffHandler."""
    I[SI + s * N_SI + S_BO_PAUSED] = 0
    F[SF + s * N_SF + SF_BO_STIME] = 0.0
    F[SF + s * N_SF + SF_BO_RTIME] = 0.0
    F[SF + s * N_SF + SF_BO_DIFS] = 0.0
    if not I[SI + s * N_SI + S_PKT_CTRL]:  # else an ACK goes first (NS2: its Defer timer is running)
        _check_pktTx(s, I, F)


@njit(cache=True)
def _defer_handler(s, I, F):
    # check_pktCTRL: the ACK goes out SIFS after the DATA, whatever the medium
    if I[SI + s * N_SI + S_PKT_CTRL] and I[SI + s * N_SI + S_TX_STATE] != MAC_ACK:
        _set_tx_state(s, MAC_ACK, I, F)
        t_ack = _txtime(I[CI_ACK_LEN], F[C_BASIC_RATE], I, F)
        f = _new_frame(FR_ACK, s, I[SI + s * N_SI + S_CTRL_DST], 0, I[SI + s * N_SI + S_CTRL_IDX], 0, t_ack, I, F)
        _transmit(s, f, t_ack, I, F)
        return
    _check_pktTx(s, I, F)


@njit(cache=True)
def _tx_resume(s, I, F):
    if I[SI + s * N_SI + S_PKT_CTRL]:
        _sched(s, T_DEFER, F[C_SIFS], I, F)
    elif I[SI + s * N_SI + S_TX_IDX] >= 0:
        if not I[SI + s * N_SI + S_BUSY0 + T_BACKOFF]:
            _backoff_start(s, F[C_DIFS], I, F)
    elif I[SI + s * N_SI + S_CALLBACK]:
        I[SI + s * N_SI + S_CALLBACK] = 0
        _queue_resume(s, I, F)
    _set_tx_state(s, MAC_IDLE, I, F)


@njit(cache=True)
def _frame_done(s, outcome, I, F):
    b, fb = SI + s * N_SI, SF + s * N_SF
    if s >= 2:  # a background frame: counted, no fate rows (its delivery was counted at the receiver)
        if not I[b + S_TX_DELIVERED]:
            I[b + S_N_RDROP] += 1
        I[b + S_TX_IDX] = -1
        return
    att = I[b + S_TX_ATT]
    idx = I[b + S_TX_IDX]
    _emit(OUT_DONE, idx, outcome, att, s, I[b + S_TX_SEQ], F[fb + SF_TX_T_DELIVER], F[fb + SF_TX_T_MAC],
          F[fb + SF_TX_T_OFFER], I, F)
    for j in range(att):
        a = _at(s, j, I)
        _emit(OUT_ATTEMPT, idx, 0, 0, s, 0, F[a + AT_RX], F[a + AT_ACK], 0.0, I, F)
    I[b + S_TX_IDX] = -1


@njit(cache=True)
def _send_timer(s, I, F):
    st = I[SI + s * N_SI + S_TX_STATE]
    if st == MAC_SEND:  # RetransmitDATA: no ACK in time
        short = I[SI + s * N_SI + S_TX_SIZE] <= I[CI_RTS_THR]
        rc = S_SSRC if short else S_SLRC
        limit = I[CI_SRL] if short else I[CI_LRL]
        I[SI + s * N_SI + rc] += 1
        if I[SI + s * N_SI + rc] >= limit:
            if I[SI + s * N_SI + S_TX_DELIVERED]:
                oc = OC_DELIVERED  # the receiver has it; only the ACKs were lost
            elif I[FRI + (I[SI + s * N_SI + S_TX_LAST_FR]) * N_FI + FI_CAUSE] == CA_COLLISION:
                oc = OC_COLLISION
            else:
                oc = OC_RETRIES
            _frame_done(s, oc, I, F)
            I[SI + s * N_SI + rc] = 0
            I[SI + s * N_SI + S_CW] = I[CI_CW_MIN]
        else:
            I[SI + s * N_SI + S_CW] = min(2 * I[SI + s * N_SI + S_CW] + 1, I[CI_CW_MAX])
            _backoff_start(s, 0.0, I, F)
    elif st == MAC_ACK:
        I[SI + s * N_SI + S_PKT_CTRL] = 0
    _tx_resume(s, I, F)


# --- receive side -------------------------------------------------------------------------------

@njit(cache=True)
def _phy_recv(r, I, F):
    """The frame at the head of r's arrival ring reaches it: WirelessPhy::sendUp (one shadowing
    draw per frame and receiver) then Mac802_11::recv."""
    h = I[SI + r * N_SI + S_AR_HEAD]
    f = I[ARF + r * ARRIVAL_RING + h]
    I[SI + r * N_SI + S_AR_HEAD] = (h + 1) % ARRIVAL_RING
    I[SI + r * N_SI + S_AR_LEN] -= 1
    kind = I[FRI + f * N_FI + FI_KIND]
    src = I[FRI + f * N_FI + FI_SRC]
    mine = I[FRI + f * N_FI + FI_DST] == r
    # the stream: the exchange's (DATA at its receiver, ACK back at the DATA's sender: the sender's
    # station), or the overhearing receiver's own
    g = src if kind == FR_DATA and mine else r
    z = _draw(G_RN0, RN, g, I, F)
    if src < 2 and r < 2:  # the master-slave link
        pr = F[MEAN + src * MAX_STA + r] + F[C_SIGMA_TP] * z
        if I[CI_LINK]:
            pr += _link_db(F)
    else:
        pr = F[MEAN + src * MAX_STA + r] + F[C_SIGMA] * z
    F[FRF + f * N_FF + FF_PR] = pr
    if not mine:
        pass
    elif kind == FR_DATA:
        F[_at(g, I[FRI + f * N_FI + FI_ATT], I) + AT_RX] = pr
    elif I[SI + r * N_SI + S_TX_IDX] == I[FRI + f * N_FI + FI_IDX] and I[SI + r * N_SI + S_TX_ATT] > 0:
        F[_at(r, I[SI + r * N_SI + S_TX_ATT] - 1, I) + AT_ACK] = pr  # the ACK of our latest attempt
    if pr < F[C_CS]:  # below carrier sense: this station never notices the frame
        I[FRI + f * N_FI + FI_CAUSE] = CA_BELOW_CS
        return
    if pr < F[C_RX]:  # sensed, not decodable: an error, and EIFS at its end
        I[FRI + f * N_FI + FI_ERR] = 1
        I[FRI + f * N_FI + FI_CAUSE] = CA_BELOW_RX
    if I[SI + r * N_SI + S_TX_ACTIVE] and I[FRI + f * N_FI + FI_ERR] == 0:
        I[FRI + f * N_FI + FI_ERR] = 1
        I[FRI + f * N_FI + FI_CAUSE] = CA_COLLISION
    if I[SI + r * N_SI + S_RX_STATE] == MAC_IDLE:
        _set_rx_state(r, MAC_RECV, I, F)
        I[SI + r * N_SI + S_PKT_RX] = f
        F[SF + r * N_SF + SF_RECV_STIME] = F[GF + GF_NOW]
        F[SF + r * N_SF + SF_RECV_RTIME] = F[FRF + f * N_FF + FF_TXTIME]
        _sched(r, T_RECV, F[FRF + f * N_FF + FF_TXTIME], I, F)
        return
    cur = I[SI + r * N_SI + S_PKT_RX]
    if F[FRF + cur * N_FF + FF_PR] - pr >= F[C_CP_DB]:  # capture: the new frame is ignored
        I[FRI + f * N_FI + FI_CAUSE] = CA_COLLISION
        _set_nav(r, _usec(F[C_EIFS] + F[FRF + f * N_FF + FF_TXTIME]), I, F)
        return
    # collision: both are lost; the one lasting longer stays as pktRx_
    if I[SI + r * N_SI + S_RX_STATE] == MAC_RECV:
        _set_rx_state(r, MAC_COLL, I, F)
    I[FRI + f * N_FI + FI_CAUSE] = CA_COLLISION
    I[FRI + cur * N_FI + FI_CAUSE] = CA_COLLISION
    remaining = (F[SF + r * N_SF + SF_RECV_STIME] + F[SF + r * N_SF + SF_RECV_RTIME]) - F[GF + GF_NOW]
    if F[FRF + f * N_FF + FF_TXTIME] > remaining:
        I[SI + r * N_SI + S_PKT_RX] = f
        F[SF + r * N_SF + SF_RECV_STIME] = F[GF + GF_NOW]
        F[SF + r * N_SF + SF_RECV_RTIME] = F[FRF + f * N_FF + FF_TXTIME]
        _sched(r, T_RECV, F[FRF + f * N_FF + FF_TXTIME], I, F)


@njit(cache=True)
def _recv_timer(r, I, F):
    f = I[SI + r * N_SI + S_PKT_RX]
    if I[SI + r * N_SI + S_TX_ACTIVE]:
        I[FRI + f * N_FI + FI_CAUSE] = CA_COLLISION  # transmitting: silently lost, no EIFS
    elif I[SI + r * N_SI + S_RX_STATE] == MAC_COLL or I[FRI + f * N_FI + FI_ERR]:
        _set_nav(r, _usec(F[C_EIFS]), I, F)
    elif I[FRI + f * N_FI + FI_DST] != r:  # not ours: NAV from its duration field, then discarded
        _set_nav(r, I[FRI + f * N_FI + FI_DUR], I, F)
    elif I[FRI + f * N_FI + FI_KIND] == FR_ACK:
        _recv_ack(r, I, F)
    else:
        _recv_data(r, f, I, F)
    I[SI + r * N_SI + S_PKT_RX] = -1
    _set_rx_state(r, MAC_IDLE, I, F)  # rx_resume


@njit(cache=True)
def _recv_data(r, f, I, F):
    if I[SI + r * N_SI + S_PKT_CTRL]:  # an ACK of ours is still pending: no room, the frame is dropped
        I[FRI + f * N_FI + FI_CAUSE] = CA_BUSY
        return
    s = I[FRI + f * N_FI + FI_SRC]
    I[SI + r * N_SI + S_PKT_CTRL] = 1  # sendACK
    I[SI + r * N_SI + S_CTRL_IDX] = I[FRI + f * N_FI + FI_IDX]
    I[SI + r * N_SI + S_CTRL_DST] = s
    if not I[SI + r * N_SI + S_BUSY0 + T_SEND]:
        _tx_resume(r, I, F)
    sc = I[FRI + f * N_FI + FI_SCTRL]
    c = CACHE + r * MAX_STA + s
    if I[c] != 0 and I[c] == sc:
        return  # DUPLICATE: ACKed again, not passed up
    I[c] = sc
    if s >= 2:  # a background frame: counted here, never passed to the caller
        if I[SI + s * N_SI + S_TX_IDX] == I[FRI + f * N_FI + FI_IDX]:
            _bg_delivered(s, I, F)
        return
    n = I[SI + r * N_SI + S_LU_LEN]
    if n >= LLUP_RING:
        raise RuntimeError("dcf: link-layer ring overflow")
    slot = (I[SI + r * N_SI + S_LU_HEAD] + n) % LLUP_RING
    t = F[GF + GF_NOW] + F[C_LL]
    F[LUT + r * LLUP_RING + slot] = t
    I[LUQ + r * LLUP_RING + slot] = I[GI + G_SEQ]
    I[GI + G_SEQ] += 1
    I[LUI + r * LLUP_RING + slot] = I[FRI + f * N_FI + FI_IDX]
    I[SI + r * N_SI + S_LU_LEN] = n + 1
    if I[SI + s * N_SI + S_TX_IDX] == I[FRI + f * N_FI + FI_IDX]:
        I[SI + s * N_SI + S_TX_DELIVERED] = 1
        F[SF + s * N_SF + SF_TX_T_DELIVER] = t


@njit(cache=True)
def _recv_ack(s, I, F):
    if I[SI + s * N_SI + S_TX_STATE] != MAC_SEND:
        return  # not waiting for one: discarded
    _stop(s, T_SEND, I, F)
    if I[SI + s * N_SI + S_TX_SIZE] <= I[CI_RTS_THR]:
        I[SI + s * N_SI + S_SSRC] = 0
    else:
        I[SI + s * N_SI + S_SLRC] = 0
    I[SI + s * N_SI + S_CW] = I[CI_CW_MIN]
    # an ACK for a frame the receiver never passed up is a late ACK of an earlier frame
    _frame_done(s, OC_DELIVERED if I[SI + s * N_SI + S_TX_DELIVERED] else OC_COLLISION, I, F)
    _backoff_start(s, 0.0, I, F)  # backoff before sending again
    _tx_resume(s, I, F)


KERNELS.rebind(globals())  # `run` is the built one, when there is a current build
