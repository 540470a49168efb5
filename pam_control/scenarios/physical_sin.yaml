# The physical joint (1)-(4) tracking 0.5 sin t under a 0.2 N m load torque at 2 rad/s.
extends: params/physical_joint.yaml
description: Physical PAM joint, y_r = 0.5 sin t, 0.2 N m sinusoidal load
plant:
  disturbance:
    - {kind: sine, amplitude: 0.2, omega: 2.0}   # N m
reference: {kind: sin, amplitude: 0.5, omega: 1.0}
