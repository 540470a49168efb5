# Paper, Section V, Case 1 with y_r = sin t (Figures 1-5).
# Controller design parameters are the paper's and are the defaults of ControllerConfig, so
# they are not repeated here; the paper's rho, eta_rho, l_rho, rho0 and theta_hat(0) belong to no
# law and are left out (README, errata).
description: Paper Case 1, y_r = sin t (Figs. 1-5)
plant:
  model: linear
  linear: {d1: 0.1, d2: 0.65, b0: 2.0}
  u_M: 0.75
  disturbance:
    - {kind: paper_case1, amplitude: 0.2}   # (49): 0.2 sin(x1 + x2) cos t
  x0: [2.5, 0.0]
reference: {kind: sin, amplitude: 1.0, omega: 1.0}
controller:
  # Not in the paper: what the controller knows of the valve and of (48), for the margin to the
  # recoverable region on /diagnostics and for the remedy (off; --variant remedy turns it on).
  # The paper's law never reads it.
  saturation: {u_M: 0.75, model: nominal, d1: 0.1, d2: 0.65}
