# The operator walks away from the router: 40 m -> 120 m over 60 s with Fig. 2's radio (n = 2.7,
# Pt = 90 mW, Pmin = -70 dBm, sigma = 4 dB). Eq. 5 takes the loss from ~0 through 20 % (72 m) and
# 40 % (88 m) to ~75 % at 120 m: acceptable, marginal, unacceptable in one run.
name: walk-away
description: operator walks 40 -> 120 m in 60 s (phy, Fig. 2 radio)
duration_s: 60.0
channel:
  model: phy
  radio: {n: 2.7, pt_mW: 90.0, pmin_dBm: -70.0, cs_dBm: -70.0, d_m: 40.0}
  schedule:
    radio.d_m: [[0, 40.0], [60, 120.0]]
