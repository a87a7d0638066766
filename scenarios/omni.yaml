# A PHANToM Omni / Geomagic Touch drives the master over the UDP bridge (docs/bridge.md): run
# `python tools/omni_bridge.py` next to the device (or `teleop bridge-sim` without one), then
# `teleop run omni`. The device's position along the bridge frame's x axis (REP-103: forward, away
# from the user) becomes x_m = master.offset_m + master.scale * x; F_m goes back as the force.
name: omni
description: a real haptic device (or teleop bridge-sim) on the UDP bridge, ideal channel
duration_s: 60.0
master:
  hand: rigid            # the real hand holds the device: no Eq. 2 model in between
  scale: 2.0             # slave metres per device metre (the Omni's ~0.1 m reach -> 0.2 m of stroke)
  offset_m: 0.30         # slave x when the device is at its origin
operator:
  source: device
  device:
    axis: x              # x | y | z | -x | -y | -z of the bridge frame
    force_max_N: 3.3     # clamp of every command sent (the Omni's peak force)
    watchdog_s: 0.05     # no device state for 50 ms: x_m held, force zero, re-lock on the next
    stale_s: 0.02        # a state 20 ms slower than the fastest transit seen is dropped
    valid_s: 0.02        # the device may apply a command for 20 ms after the state it answers
realtime:
  bridge_host: 127.0.0.1 # 0.0.0.0 to accept a bridge running on another machine
  bridge_port: 47110
