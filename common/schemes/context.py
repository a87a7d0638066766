"""The control scheme's part of a core's compiled context: declared blocks, shared by every scheme.

A core's ``ci`` / ``cf`` (common.rt.kernels ``core_state``) hold the peer's slots, then the role's
own (``ROLE_I`` ints and ``ROLE_F`` floats: master/core.py, slave/core.py declare theirs inside),
then these blocks, which both roles lay out the same way so that one scheme module can hold both
laws (common/schemes/pf.py and the others) and one fill (common/schemes/fill.py) serves both:

* the received payload: the newest taken (``Y_RX``) and the one before (``Y_RX_PREV``, for
  extrapolation), with their sequence numbers; what the law sees this tick after the loss handling
  (``Y_SEEN``); the constant-velocity Kalman predictor's state (``Y_KF``, one covariance ``Y_KP``
  shared by every field: with the noise ratio fixed, its gain depends on the arrival pattern only);
* the payload to send (``Y_TX``) and the deadband codec's last sent values (``Y_DB``), its Weber
  fraction and each field's floor (common/schemes/codec.py);
* the port's force and velocity this tick (``Y_PORT_F``, ``Y_PORT_V``: the energy audit's samples,
  in the slave frame) and the scheme's passivity observer (``Y_OBS``, NaN where it has none);
* the scheme's parameters (``Y_PAR``, written once by its ``configure``) and its own state (``Y_LAW``).

A payload carries at most ``NPAY`` float64 values each way; each field has a kind (``K_*``) that says
how a missing sample is filled (fill.py). Scheme and loss-handling ids are the registry's order.
"""

from __future__ import annotations

from common.layout import Layout
from common.rt import kernels as rk

NPAY = 4  # values a payload carries at most (four-channel: position, velocity, force; TDPA: + energy)
NPAR = 16  # a scheme's parameters
NLAW = 16  # a scheme's own state
ROLE_I, ROLE_F = 16, 32  # a role's own slots (master/core.py, slave/core.py check theirs fit)

# the kinds of a payload field: what a missing sample becomes under each loss handling (fill.py)
K_POS, K_VEL, K_FORCE, K_WAVE, K_ENERGY = range(5)
KINDS = {"position": K_POS, "velocity": K_VEL, "force": K_FORCE, "wave": K_WAVE, "energy": K_ENERGY}

# scheme ids (common/schemes/__init__.py REGISTRY, in this order)
S_PF, S_PP, S_WAVE, S_TDPA, S_4CH = range(5)
# loss handlings (LOSS_HANDLINGS) and send policies (SEND_POLICIES)
L_HOLD, L_ZERO, L_EXTRAPOLATE, L_KALMAN, L_PASSIVE = range(5)
LOSS_HANDLINGS = ("hold", "zero", "extrapolate", "kalman", "passive")
D_EVERY, D_DEADBAND = range(2)
SEND_POLICIES = ("every_tick", "deadband")

_i = Layout(rk.PEER_I + ROLE_I)
X_SCHEME = _i.field()
X_LOSS = _i.field()
X_SEND = _i.field()
X_NF_RX = _i.field()  # fields received
X_NF_TX = _i.field()  # fields sent
X_KIND = _i.field(NPAY)  # each received field's kind
X_KIND_TX = _i.field(NPAY)  # each sent field's kind (the deadband's floors follow it)
X_TAKEN = _i.field()  # packets taken so far (0: the core still holds its initial values)
X_MISSING = _i.field()  # ticks since the last one with a new packet (0: fresh this tick)
X_SENT = _i.field()  # datagrams sent (the deadband codec sends fewer than the ticks)
X_SUPPRESSED = _i.field()  # ticks the codec kept silent
X_QUIET = _i.field()  # ticks since the codec last sent
X_QUIET_MAX = _i.field()  # the most it may stay silent (a heartbeat: the receiver's watchdog must not trip)
X_OPT = _i.field()  # a scheme's integer option (tdpa: the scheme under it)
X_PC = _i.field()  # a scheme's switch (tdpa: the passivity controller on)
X_END = _i.end(rk.CI_LEN, "a core's ci")

_f = Layout(rk.PEER_F + ROLE_F)
Y_RX = _f.field(NPAY)
Y_RX_PREV = _f.field(NPAY)
Y_RX_SEQ = _f.field()
Y_RX_PREV_SEQ = _f.field()
Y_SEEN = _f.field(NPAY)
Y_KF = _f.field(NPAY, 2)  # per field: the estimate and its rate (per tick)
Y_KP = _f.field(3)  # the shared covariance: p00, p01, p11 (measurement noise 1)
Y_TX = _f.field(NPAY)
Y_DB = _f.field(NPAY)  # the deadband's last sent values
Y_PORT_F = _f.field()
Y_PORT_V = _f.field()
Y_OBS = _f.field()
Y_LOSS_CAP = _f.field()  # extrapolate: the ticks after which the extrapolation holds
Y_KF_Q = _f.field()  # kalman: the process noise, as the tracking index squared per tick^4
Y_DB_K = _f.field()  # deadband: the Weber fraction
Y_DB_FLOOR = _f.field(NPAY)  # deadband: each field's absolute floor (a Weber fraction of 0 is never crossed)
Y_PAR = _f.field(NPAR)
Y_LAW = _f.field(NLAW)
Y_END = _f.end(rk.CF_LEN, "a core's cf")
