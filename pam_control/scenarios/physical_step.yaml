# The physical joint (1)-(4): a smoothed step 0 -> 0.8 rad at t = 1 s over 0.5 s, under a
# constant 0.2 N m load.
extends: params/physical_joint.yaml
description: Physical PAM joint, smoothed step 0 -> 0.8 rad, 0.2 N m constant load
plant:
  disturbance:
    - {kind: constant, amplitude: 0.2}   # N m
reference: {kind: step, initial: 0.0, final: 0.8, t0: 1.0, rise_time: 0.5}
