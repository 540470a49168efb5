# The second joint (two DMSP-10-250) tracking 0.5 sin t under a 0.05 N m load torque at 2 rad/s
# (the same share of its torque range as physical_sin's 0.2 N m).
extends: params/dmsp10_joint.yaml
description: DMSP-10 joint, y_r = 0.5 sin t, 0.05 N m sinusoidal load
plant:
  disturbance:
    - {kind: sine, amplitude: 0.05, omega: 2.0}   # N m
reference: {kind: sin, amplitude: 0.5, omega: 1.0}
