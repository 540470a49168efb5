# Paper, Section V, Case 1 with y_r = 0.5 e^(-t) and c_k1 = c_k2 = 5 (Figures 6-7).
extends: case1_sin
description: Paper Case 1, y_r = 0.5 e^(-t), c_k1 = c_k2 = 5 (Figs. 6-7)
reference: {kind: exp, amplitude: 0.5, rate: 1.0}
controller:
  gains: {ck1: 5.0, ck2: 5.0}
