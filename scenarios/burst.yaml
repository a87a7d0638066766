# Gilbert-Elliott burst loss: 20 % mean loss in bursts of 4 packets on average (p_bg = 1/4,
# p_gb = p_bg * 0.2 / 0.8), each direction its own chain, no delay.
name: burst
description: Gilbert-Elliott, 20 % mean loss in bursts of 4 packets
channel:
  model: burst
  burst: {p_gb: 0.0625, p_bg: 0.25, loss_good: 0.0, loss_bad: 1.0}
