# Paper, Section V, Case 2 with y_r = 0.5 e^(-t) and c_k1 = c_k2 = 5 (Figures 10-11).
extends: case2_sin
description: Paper Case 2, y_r = 0.5 e^(-t), c_k1 = c_k2 = 5 (Figs. 10-11)
reference: {kind: exp, amplitude: 0.5, rate: 1.0}
controller:
  gains: {ck1: 5.0, ck2: 5.0}
