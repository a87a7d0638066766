# The paper's Table IV packet interval, 0.2 ms (5 kHz each way), through the full 802.11 DCF:
# the offered load is ~6x what one shared medium carries, so queues fill and tail-drop.
# `teleop run` and `teleop channel` say so at start; the fate trace shows where packets went.
name: saturated
description: Table IV 0.2 ms interval (5 kHz) over dcf - saturates the medium
extends: S3
traffic:
  rate_hz: 5000
channel:
  model: dcf
