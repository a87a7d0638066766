"""The event loop of the ``dcf`` model: NS2 2.35's Mac802_11 for two stations, as one numba kernel.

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

Events are kept in fixed slots (12 timers, a small ring of frame arrivals and of link-layer
deliveries per station, and the input list) and the next one is found by a linear scan; ties go
to the earliest scheduled, which is NS2's calendar-queue order (FIFO among equal times), and every
event time is computed with the same floating-point expression NS2 uses (``now + delay``), so
exact ties (both stations resuming after DIFS with zero backoff) resolve the same way.

All state lives in two flat buffers, ``I`` (int64) and ``F`` (float64), laid out below (``SI + s *
N_SI + S_TX_STATE`` is station s's tx state); `DcfState` also exposes them as named 2-D numpy
views for the Python side. Flat buffers are a speed decision: numba reference-counts every array
argument of every non-inlined call, and passing two arrays instead of twenty made an event ~5x
cheaper. `run` mutates the buffers in place and returns when the next event is past ``t_end``, or
when it needs more random numbers, output room or a new radio setting (the STATUS_* codes).
Random numbers come from pre-drawn buffers the caller refills (netem/models/dcf.py documents
which generator fills which buffer).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --- event kinds and statuses -------------------------------------------------------------------
STATUS_DONE = 0  # next event is past t_end
STATUS_RNG = 1  # a random buffer is nearly empty: refill and call again
STATUS_OUT = 2  # an output buffer is nearly full: drain both and call again
STATUS_RADIO = 3  # next event is at or past t_radio: update the radio settings and call again

# deliveries: dv_i[n] = idx, dv_t[n] = delivery time (drained by the caller after every run)
# fate rows: out_i[n] = (kind, idx, outcome, attempts, station, seq), out_f[n] = (f0, f1, f2)
OUT_DONE = 1  # the fate is final; f0 = delivery time (NaN), f1 = t_mac (NaN), f2 = t_offer;
#               followed by `attempts` OUT_ATTEMPT rows
OUT_ATTEMPT = 2  # one transmission of the frame above: f0 = DATA power at the receiver (dBm),
#                  f1 = its ACK's power back at the sender (NaN: no ACK was sent)
N_OI, N_OF = 6, 3

# outcomes, same order as netem.fates.OUTCOMES
OC_DELIVERED = 0
OC_QUEUE = 1
OC_RETRIES = 2
OC_COLLISION = 3

# --- timers -------------------------------------------------------------------------------------
T_IF, T_NAV, T_RECV, T_SEND, T_DEFER, T_BACKOFF = 0, 1, 2, 3, 4, 5
N_TIMERS = 6

# MAC states (NS2 MacState subset)
MAC_IDLE, MAC_RECV, MAC_COLL, MAC_SEND, MAC_ACK = 0, 1, 2, 3, 4

# frame kinds
FR_DATA, FR_ACK = 0, 1
# frame fates at their receiver (fr_i[:, FI_CAUSE])
CA_OK, CA_BELOW_CS, CA_BELOW_RX, CA_COLLISION, CA_BUSY = 0, 1, 2, 3, 4

# --- per-station int fields: si[s, *] -----------------------------------------------------------
S_TX_STATE = 0
S_RX_STATE = 1
S_TX_ACTIVE = 2
S_PKT_RX = 3  # frame id being received, -1 none
S_PKT_CTRL = 4  # 1: an ACK waits to be sent
S_CALLBACK = 5  # 1: the MAC owes the queue a callback (NS2 callback_)
S_CW = 6
S_SSRC = 7
S_SLRC = 8
S_STA_SEQNO = 9
S_CACHE_SEQ = 10  # last sequence number received from the other station (NS2 cache_[src].seqno)
S_TX_IDX = 11  # input index of pktTx_, -1 none
S_TX_SIZE = 12  # its size at the MAC (bytes, header included)
S_TX_SCTRL = 13
S_TX_ATT = 14  # transmissions so far
S_TX_DELIVERED = 15  # the receiver has passed it up
S_TX_LAST_FR = 16  # frame id of its last transmission
S_Q_HEAD = 17
S_Q_LEN = 18
S_Q_BLOCKED = 19
S_BO_PAUSED = 20
S_BUSY0 = 21  # timer busy flags, S_BUSY0 + T_*
S_AR_HEAD = S_BUSY0 + N_TIMERS  # arrival ring
S_AR_LEN = S_AR_HEAD + 1
S_LU_HEAD = S_AR_HEAD + 2  # link-layer-up ring
S_LU_LEN = S_AR_HEAD + 3
S_Q_PEAK = S_AR_HEAD + 4
S_CTRL_IDX = S_AR_HEAD + 5  # input index of the DATA frame the pending ACK acknowledges
S_TX_SEQ = S_AR_HEAD + 6  # Frame.seq of pktTx_
N_SI = S_AR_HEAD + 7

# --- per-station float fields: sf[s, *] ---------------------------------------------------------
SF_NAV = 0
SF_BO_STIME = 1
SF_BO_RTIME = 2
SF_BO_DIFS = 3
SF_RECV_STIME = 4
SF_RECV_RTIME = 5
SF_TX_TXTIME = 6
SF_TX_T_DELIVER = 7
SF_TX_T_MAC = 8
SF_TX_T_OFFER = 9
N_SF = 10

# --- frame table (ring): fr_i[k, *], fr_f[k, *] -------------------------------------------------
FI_KIND, FI_SRC, FI_IDX, FI_SCTRL, FI_ERR, FI_CAUSE, FI_ATT = 0, 1, 2, 3, 4, 5, 6
N_FI = 7
FF_TXTIME, FF_PR = 0, 1
N_FF = 2
FRAME_RING = 64
ARRIVAL_RING = 8
LLUP_RING = 64

# --- globals: gi[*], gf[*] ----------------------------------------------------------------------
G_SEQ = 0  # scheduling counter (FIFO tie-break)
G_FR_NEXT = 1
G_IN_POS = 2  # next unconsumed input
G_OUT_N = 3
G_RN0 = 4  # normal buffer positions, G_RN0 + direction
G_RU0 = 6  # uniform buffer positions, G_RU0 + station
G_EVENTS = 8  # events processed (for the benchmark)
G_DV_N = 9  # deliveries written
N_GI = 10
GF_NOW = 0
GF_NEXT_T = 1  # time of the next pending event (inf: none)
GF_LB = 2  # lower bound on the next delivery (inf: none foreseeable)
N_GF = 3

# --- configuration: cf[*] (floats), ci[*] (ints) ------------------------------------------------
C_SLOT, C_SIFS, C_DIFS, C_EIFS = 0, 1, 2, 3
C_DATA_RATE, C_BASIC_RATE, C_PLCP_RATE = 4, 5, 6
C_LL, C_PROP, C_MEAN, C_SIGMA, C_RX, C_CS, C_CP_DB, C_MAXPROP = 7, 8, 9, 10, 11, 12, 13, 14
N_CF = 15
CI_CW_MIN, CI_CW_MAX, CI_SRL, CI_LRL, CI_RTS_THR, CI_QLIM, CI_BACKOFF_STD = 0, 1, 2, 3, 4, 5, 6
CI_PLCP_LEN, CI_HDR_LEN, CI_ACK_LEN = 7, 8, 9  # bytes, as NS2's PHY_MIB computes them
CI_SIZE = 10  # IP packet size of every frame (NS2 'size'; airtime only)
N_CI = 11

DV_CAP = 1024  # deliveries per kernel call before it returns to have them drained
OUT_CAP = 4096  # fate rows before the caller flushes them into the FateLog
RNG_BLOCK = 1024  # pre-drawn random numbers per buffer
RNG_LOW = 4  # refill when fewer than this many draws remain (an event takes at most 2)
OUT_ROOM = 8  # + the retry limit: output rows one event may write at most
INF = math.inf


# --- packed state: every fixed-size array is a view into one float64 and one int64 buffer, so a
# kernel call passes a handful of arguments (numba's dispatch costs ~80 ns per array argument).
# Offsets of the fixed part are constants; the queue and the per-attempt arrays come last and are
# sized from the configuration (queue_limit, retry limits).
OI_CI = 0
OI_SI = OI_CI + N_CI
OI_GI = OI_SI + 2 * N_SI
OI_TM_SEQ = OI_GI + N_GI
OI_FR_I = OI_TM_SEQ + 2 * N_TIMERS
OI_AR_SEQ = OI_FR_I + FRAME_RING * N_FI
OI_AR_FR = OI_AR_SEQ + 2 * ARRIVAL_RING
OI_LU_SEQ = OI_AR_FR + 2 * ARRIVAL_RING
OI_LU_IDX = OI_LU_SEQ + 2 * LLUP_RING
OI_OUT_I = OI_LU_IDX + 2 * LLUP_RING
OI_DV_I = OI_OUT_I + OUT_CAP * N_OI
OI_Q = OI_DV_I + DV_CAP  # then q_idx, q_seq: 2 x qcap each
OF_CF = 0
OF_SF = OF_CF + N_CF
OF_GF = OF_SF + 2 * N_SF
OF_TM_T = OF_GF + N_GF
OF_FR_F = OF_TM_T + 2 * N_TIMERS
OF_AR_T = OF_FR_F + FRAME_RING * N_FF
OF_LU_T = OF_AR_T + 2 * ARRIVAL_RING
OF_RN = OF_LU_T + 2 * LLUP_RING
OF_RU = OF_RN + 2 * RNG_BLOCK
OF_OUT_F = OF_RU + 2 * RNG_BLOCK
OF_DV_T = OF_OUT_F + OUT_CAP * N_OF
OF_Q = OF_DV_T + DV_CAP  # then q_t (2 x qcap), at_f (2 x limit x 2)
assert OI_CI == 0 and OF_CF == 0  # so the kernel writes I[CI_QLIM], F[C_SLOT]
# short names for the bases, as the kernel spells them: I[SI + s * N_SI + S_TX_STATE] is
# station s's tx state, F[TT + s * N_TIMERS + T_SEND] the expiry of its Send timer
SI, SF, GI, GF = OI_SI, OF_SF, OI_GI, OF_GF
TQ, TT = OI_TM_SEQ, OF_TM_T
FRI, FRF = OI_FR_I, OF_FR_F
ART, ARQ, ARF = OF_AR_T, OI_AR_SEQ, OI_AR_FR
LUT, LUQ, LUI = OF_LU_T, OI_LU_SEQ, OI_LU_IDX
RN, RU, OUTI, OUTF, DVI, DVT = OF_RN, OF_RU, OI_OUT_I, OF_OUT_F, OI_DV_I, OF_DV_T


def _sizes(ci):
    qcap = ci[CI_QLIM] + 1
    lim = max(ci[CI_SRL], ci[CI_LRL])
    return qcap, lim


def _iviews(ibuf):
    ci = ibuf[OI_CI:OI_SI]
    qcap, _lim = _sizes(ci)
    return (ci, ibuf[OI_SI:OI_GI].reshape((2, N_SI)), ibuf[OI_GI:OI_TM_SEQ],
            ibuf[OI_TM_SEQ:OI_FR_I].reshape((2, N_TIMERS)), ibuf[OI_FR_I:OI_AR_SEQ].reshape((FRAME_RING, N_FI)),
            ibuf[OI_AR_SEQ:OI_AR_FR].reshape((2, ARRIVAL_RING)), ibuf[OI_AR_FR:OI_LU_SEQ].reshape((2, ARRIVAL_RING)),
            ibuf[OI_LU_SEQ:OI_LU_IDX].reshape((2, LLUP_RING)), ibuf[OI_LU_IDX:OI_OUT_I].reshape((2, LLUP_RING)),
            ibuf[OI_OUT_I:OI_DV_I].reshape((OUT_CAP, N_OI)), ibuf[OI_DV_I:OI_Q],
            ibuf[OI_Q:OI_Q + 2 * qcap].reshape((2, qcap)),
            ibuf[OI_Q + 2 * qcap:OI_Q + 4 * qcap].reshape((2, qcap)))


def _fviews(fbuf, ci):
    qcap, lim = _sizes(ci)
    return (fbuf[OF_CF:OF_SF], fbuf[OF_SF:OF_GF].reshape((2, N_SF)), fbuf[OF_GF:OF_TM_T],
            fbuf[OF_TM_T:OF_FR_F].reshape((2, N_TIMERS)), fbuf[OF_FR_F:OF_AR_T].reshape((FRAME_RING, N_FF)),
            fbuf[OF_AR_T:OF_LU_T].reshape((2, ARRIVAL_RING)), fbuf[OF_LU_T:OF_RN].reshape((2, LLUP_RING)),
            fbuf[OF_RN:OF_RU].reshape((2, RNG_BLOCK)), fbuf[OF_RU:OF_OUT_F].reshape((2, RNG_BLOCK)),
            fbuf[OF_OUT_F:OF_DV_T].reshape((OUT_CAP, N_OF)), fbuf[OF_DV_T:OF_Q],
            fbuf[OF_Q:OF_Q + 2 * qcap].reshape((2, qcap)),
            fbuf[OF_Q + 2 * qcap:OF_Q + 2 * qcap + 4 * lim].reshape((2, lim, 2)))


class DcfState:
    """Every array the kernel reads or writes; built once per model, mutated in place by `run`.

    The named attributes (``si``, ``gf``, ...) are views into ``ibuf`` / ``fbuf``.
    """

    def __init__(self, cf: np.ndarray, ci: np.ndarray, in_cap: int = 1024) -> None:
        qcap = int(ci[CI_QLIM]) + 1
        lim = max(int(ci[CI_SRL]), int(ci[CI_LRL]))
        self.ibuf = np.zeros(OI_Q + 4 * qcap, dtype=np.int64)
        self.fbuf = np.zeros(OF_Q + 2 * qcap + 4 * lim, dtype=np.float64)
        self.ibuf[OI_CI:OI_SI] = ci
        self.fbuf[OF_CF:OF_SF] = cf
        (self.ci, self.si, self.gi, self.tm_seq, self.fr_i, self.ar_seq, self.ar_fr, self.lu_seq,
         self.lu_idx, self.out_i, self.dv_i, self.q_idx, self.q_seq) = _iviews(self.ibuf)
        (self.cf, self.sf, self.gf, self.tm_t, self.fr_f, self.ar_t, self.lu_t, self.rn, self.ru, self.out_f,
         self.dv_t, self.q_t, self.at_f) = _fviews(self.fbuf, self.ci)
        self.tm_seq[:] = -1
        self.in_t = np.zeros(in_cap, dtype=np.float64)
        self.in_i = np.zeros((in_cap, 3), dtype=np.int64)  # station, seq, idx
        for s in range(2):
            self.si[s, S_PKT_RX] = -1
            self.si[s, S_TX_IDX] = -1
            self.si[s, S_TX_LAST_FR] = -1
            self.si[s, S_CW] = ci[CI_CW_MIN]
            self.si[s, S_STA_SEQNO] = 1
        self.gi[G_RN0] = self.gi[G_RN0 + 1] = RNG_BLOCK  # empty: the caller fills before the first run
        self.gi[G_RU0] = self.gi[G_RU0 + 1] = RNG_BLOCK
        self.gf[GF_NEXT_T] = INF
        self.gf[GF_LB] = INF

    def run(self, t_end: float, t_radio: float, n_in: int) -> int:
        return run(t_end, t_radio, n_in, self.fbuf, self.ibuf, self.in_t, self.in_i)


# --- small helpers (NS2 inline functions) -------------------------------------------------------

@njit(cache=True, inline="always")
def _qcap(I):
    return I[CI_QLIM] + 1


@njit(cache=True, inline="always")
def _lim(I):
    return max(I[CI_SRL], I[CI_LRL])


@njit(cache=True, inline="always")
def _oq_seq(I):
    return OI_Q + 2 * _qcap(I)  # q_seq follows q_idx in I


@njit(cache=True, inline="always")
def _oat(I):
    return OF_Q + 2 * _qcap(I)  # at_f follows q_t in F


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
    u = F[RU + s * RNG_BLOCK + I[GI + G_RU0 + s]]
    I[GI + G_RU0 + s] += 1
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
    I[OUTI + n * N_OI + 0] = kind
    I[OUTI + n * N_OI + 1] = idx
    I[OUTI + n * N_OI + 2] = outcome
    I[OUTI + n * N_OI + 3] = attempts
    I[OUTI + n * N_OI + 4] = station
    I[OUTI + n * N_OI + 5] = seq
    F[OUTF + n * N_OF + 0] = f0
    F[OUTF + n * N_OF + 1] = f1
    F[OUTF + n * N_OF + 2] = f2
    I[GI + G_OUT_N] = n + 1


@njit(cache=True, inline="always")
def _new_frame(kind, src, idx, sctrl, txtime, I, F):
    f = I[GI + G_FR_NEXT]
    I[GI + G_FR_NEXT] = (f + 1) % FRAME_RING
    I[FRI + f * N_FI + FI_KIND] = kind
    I[FRI + f * N_FI + FI_SRC] = src
    I[FRI + f * N_FI + FI_IDX] = idx
    I[FRI + f * N_FI + FI_SCTRL] = sctrl
    I[FRI + f * N_FI + FI_ERR] = 0
    I[FRI + f * N_FI + FI_CAUSE] = CA_OK
    F[FRF + f * N_FF + FF_TXTIME] = txtime
    F[FRF + f * N_FF + FF_PR] = math.nan
    return f


# --- the kernel ---------------------------------------------------------------------------------

@njit(cache=True)
def run(t_end, t_radio, n_in, F, I, in_t, in_i):
    """Process events in time order up to and including ``t_end``; see the module docstring."""
    nblk = RNG_BLOCK
    out_cap = OUT_CAP
    status = STATUS_DONE
    while True:
        if I[GI + G_OUT_N] + OUT_ROOM + _lim(I) > out_cap or I[GI + G_DV_N] + 2 > DV_CAP:
            status = STATUS_OUT
            break
        if (I[GI + G_RN0] + RNG_LOW > nblk or I[GI + G_RN0 + 1] + RNG_LOW > nblk
                or I[GI + G_RU0] + RNG_LOW > nblk or I[GI + G_RU0 + 1] + RNG_LOW > nblk):
            status = STATUS_RNG
            break
        # ---- the next event: inputs win ties (their LL-down was scheduled earliest) ----
        bt = INF
        bseq = -1
        bkind = -1  # 0 input, 1 timer, 2 arrival, 3 link-layer up
        bs = 0
        bk = 0
        pos = I[GI + G_IN_POS]
        if pos < n_in:
            bt = in_t[pos] + F[C_LL]
            bkind = 0
        for s in range(2):
            for k in range(N_TIMERS):
                q = I[TQ + s * N_TIMERS + k]
                if q >= 0:
                    t = F[TT + s * N_TIMERS + k]
                    if t < bt or (t == bt and bkind != 0 and q < bseq):
                        bt, bseq, bkind, bs, bk = t, q, 1, s, k
            if I[SI + s * N_SI + S_AR_LEN] > 0:
                h = I[SI + s * N_SI + S_AR_HEAD]
                t = F[ART + s * ARRIVAL_RING + h]
                if t < bt or (t == bt and bkind != 0 and I[ARQ + s * ARRIVAL_RING + h] < bseq):
                    bt, bseq, bkind, bs = t, I[ARQ + s * ARRIVAL_RING + h], 2, s
            if I[SI + s * N_SI + S_LU_LEN] > 0:
                h = I[SI + s * N_SI + S_LU_HEAD]
                t = F[LUT + s * LLUP_RING + h]
                if t < bt or (t == bt and bkind != 0 and I[LUQ + s * LLUP_RING + h] < bseq):
                    bt, bseq, bkind, bs = t, I[LUQ + s * LLUP_RING + h], 3, s
        if bkind < 0 or bt > t_end:
            break
        if bt >= t_radio:
            status = STATUS_RADIO
            break
        F[GF + GF_NOW] = bt
        I[GI + G_EVENTS] += 1
        if bkind == 0:
            I[GI + G_IN_POS] = pos + 1
            _ifq_recv(in_i[pos, 0], in_i[pos, 2], in_i[pos, 1], in_t[pos], I, F)
        elif bkind == 1:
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
            else:
                I[SI + bs * N_SI + S_BO_PAUSED] = 0  # BackoffTimer::handle
                F[SF + bs * N_SF + SF_BO_STIME] = 0.0
                F[SF + bs * N_SF + SF_BO_RTIME] = 0.0
                F[SF + bs * N_SF + SF_BO_DIFS] = 0.0
                if not I[SI + bs * N_SI + S_PKT_CTRL]:  # backoffHandler
                    _check_pktTx(bs, I, F)
        elif bkind == 2:
            h = I[SI + bs * N_SI + S_AR_HEAD]
            f = I[ARF + bs * ARRIVAL_RING + h]
            I[SI + bs * N_SI + S_AR_HEAD] = (h + 1) % ARRIVAL_RING
            I[SI + bs * N_SI + S_AR_LEN] -= 1
            _phy_recv(bs, f, I, F)
        else:
            h = I[SI + bs * N_SI + S_LU_HEAD]
            I[SI + bs * N_SI + S_LU_HEAD] = (h + 1) % LLUP_RING
            I[SI + bs * N_SI + S_LU_LEN] -= 1
            n = I[GI + G_DV_N]
            I[DVI + n] = I[LUI + bs * LLUP_RING + h]
            F[DVT + n] = bt
            I[GI + G_DV_N] = n + 1
    _summarise(n_in, in_t, I, F)
    return status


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
    for s in range(2):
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
        if I[SI + s * N_SI + S_LU_LEN] > 0:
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
    if I[SI + s * N_SI + S_Q_LEN] > 0:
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
    mac_size = I[CI_SIZE] + I[CI_HDR_LEN]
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
    o = 1 - s
    n = I[SI + o * N_SI + S_AR_LEN]
    if n >= ARRIVAL_RING:
        raise RuntimeError("dcf: arrival ring overflow")
    slot = (I[SI + o * N_SI + S_AR_HEAD] + n) % ARRIVAL_RING
    F[ART + o * ARRIVAL_RING + slot] = F[GF + GF_NOW] + F[C_PROP]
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
    f = _new_frame(FR_DATA, s, I[SI + s * N_SI + S_TX_IDX], I[SI + s * N_SI + S_TX_SCTRL], txt, I, F)
    I[FRI + f * N_FI + FI_ATT] = I[SI + s * N_SI + S_TX_ATT] - 1
    F[_oat(I) + s * 2 * _lim(I) + (I[SI + s * N_SI + S_TX_ATT] - 1) * 2 + 0] = math.nan
    F[_oat(I) + s * 2 * _lim(I) + (I[SI + s * N_SI + S_TX_ATT] - 1) * 2 + 1] = math.nan
    I[SI + s * N_SI + S_TX_LAST_FR] = f
    _transmit(s, f, timeout, I, F)


@njit(cache=True)
def _defer_handler(s, I, F):
    # check_pktCTRL: the ACK goes out SIFS after the DATA, whatever the medium
    if I[SI + s * N_SI + S_PKT_CTRL] and I[SI + s * N_SI + S_TX_STATE] != MAC_ACK:
        _set_tx_state(s, MAC_ACK, I, F)
        t_ack = _txtime(I[CI_ACK_LEN], F[C_BASIC_RATE], I, F)
        f = _new_frame(FR_ACK, s, I[SI + s * N_SI + S_CTRL_IDX], 0, t_ack, I, F)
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
    att = I[b + S_TX_ATT]
    idx = I[b + S_TX_IDX]
    _emit(OUT_DONE, idx, outcome, att, s, I[b + S_TX_SEQ], F[fb + SF_TX_T_DELIVER], F[fb + SF_TX_T_MAC],
          F[fb + SF_TX_T_OFFER], I, F)
    a = _oat(I) + s * 2 * _lim(I)  # this station's (rx, ack) power per attempt
    for j in range(att):
        _emit(OUT_ATTEMPT, idx, 0, 0, s, 0, F[a + 2 * j], F[a + 2 * j + 1], 0.0, I, F)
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
def _phy_recv(r, f, I, F):
    """WirelessPhy::sendUp (one shadowing draw per frame and receiver) then Mac802_11::recv."""
    kind = I[FRI + f * N_FI + FI_KIND]
    g = I[FRI + f * N_FI + FI_SRC] if kind == FR_DATA else r  # the direction whose exchange this frame is
    z = F[RN + g * RNG_BLOCK + I[GI + G_RN0 + g]]
    I[GI + G_RN0 + g] += 1
    pr = F[C_MEAN] + F[C_SIGMA] * z
    F[FRF + f * N_FF + FF_PR] = pr
    if kind == FR_DATA:
        F[_oat(I) + g * 2 * _lim(I) + (I[FRI + f * N_FI + FI_ATT]) * 2 + 0] = pr
    elif I[SI + r * N_SI + S_TX_IDX] == I[FRI + f * N_FI + FI_IDX] and I[SI + r * N_SI + S_TX_ATT] > 0:
        F[_oat(I) + r * 2 * _lim(I) + (I[SI + r * N_SI + S_TX_ATT] - 1) * 2 + 1] = pr  # the ACK of our latest attempt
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
    I[SI + r * N_SI + S_PKT_CTRL] = 1  # sendACK
    I[SI + r * N_SI + S_CTRL_IDX] = I[FRI + f * N_FI + FI_IDX]
    if not I[SI + r * N_SI + S_BUSY0 + T_SEND]:
        _tx_resume(r, I, F)
    sc = I[FRI + f * N_FI + FI_SCTRL]
    if I[SI + r * N_SI + S_CACHE_SEQ] != 0 and I[SI + r * N_SI + S_CACHE_SEQ] == sc:
        return  # DUPLICATE: ACKed again, not passed up
    I[SI + r * N_SI + S_CACHE_SEQ] = sc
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
    s = I[FRI + f * N_FI + FI_SRC]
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
