# Base of the validation scenarios S1-S8 (Table VI): the channel the paper's charts assume.
#
# Model `phy`: one Eq. 5 draw per packet, no MAC retries -- what Fig. 2, Table V and Fig. 11 are
# built on. Pmin = CS threshold = -70 dBm, Fig. 2's value: with Table IV's -83 dBm every one of
# S1-S8 loses < 0.01 % of its packets (at 2.4 GHz), so no scenario could be "marginal"; with
# -70 dBm each lands in its Table VI region (docs/scenarios.md). Use `--set channel.model=retry`
# or `dcf` to see the same distances with 802.11 retransmissions.
name: table-vi
description: base of S1-S8 - phy model, Pmin -70 dBm (Fig. 2)
channel:
  model: phy
  radio: {pmin_dBm: -70.0, cs_dBm: -70.0}
