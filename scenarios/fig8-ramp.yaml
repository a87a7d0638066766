# Fig. 8 (Sec. IV-C): no delay; the mean loss rises from 0 at the start of every 10 s to 50 % at its
# end, and each packet is dropped by a uniform draw against the current ratio (what NS2 was set
# to do). The ramp is a schedule on `channel.loss`; see docs/channel.md.
name: fig8-ramp
description: Fig. 8 loss ramp, 0 -> 50 % over every 10 s, no delay
channel:
  model: bernoulli
  delay_s: 0.0
  schedule:
    loss: {points: [[0, 0.0], [10, 0.5]], repeat_s: 10}
