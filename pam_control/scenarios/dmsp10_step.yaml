# The second joint (two DMSP-10-250): a smoothed step 0 -> 0.8 rad at t = 1 s over 0.5 s, under a
# constant 0.05 N m load.
extends: params/dmsp10_joint.yaml
description: DMSP-10 joint, smoothed step 0 -> 0.8 rad, 0.05 N m constant load
plant:
  disturbance:
    - {kind: constant, amplitude: 0.05}   # N m
reference: {kind: step, initial: 0.0, final: 0.8, t0: 1.0, rise_time: 0.5}
