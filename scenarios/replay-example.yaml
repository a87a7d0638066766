# Operator replay (docs/replay.md): 8 s of `teleop bridge-sim` strokes recorded by `teleop run omni`
# (scenarios/data/bridge-sim-strokes.csv, operator.csv decimated to 100 Hz) become the intention of
# the Eq. 2 hand, looped, over a channel losing 30 % each way. The hand yields to the force fed
# back, so the loss changes the motion itself -- compare with mode: stimulus (and master.hand:
# rigid), where x_m is the recording whatever the channel does.
# Equivalent: teleop run bernoulli20 --replay scenarios/data/bridge-sim-strokes.csv --replay-mode operator --replay-loop
name: replay-example
description: recorded bridge-sim strokes as the Eq. 2 operator's intention, 30 % loss
duration_s: 16.0
master:
  hand: impedance        # operator replay; stimulus replay needs rigid
operator:
  source: replay
  replay:
    file: data/bridge-sim-strokes.csv   # relative paths: the current directory, then scenarios/
    mode: operator       # stimulus | operator
    rate: 1.0            # recorded seconds per run second
    start_s: 0.0         # where in the recording the run starts
    loop: true
channel:
  model: bernoulli
  loss: 0.3
  delay_s: 0.0
