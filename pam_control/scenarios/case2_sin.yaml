# Paper, Section V, Case 2 with y_r = sin t (Figures 8-9). The paper gives no u_M for Case 2;
# "others parameters ... are taken the same as simulation 1", so u_M = 0.75 is kept from Case 1.
extends: case1_sin
description: Paper Case 2, y_r = sin t (Figs. 8-9); u_M = 0.75 assumed from Case 1
plant:
  linear: {d1: 0.88, d2: 0.3, b0: 3.0}
  disturbance:
    - {kind: paper_case2, amplitude: 0.1}   # 0.1 sin(x2)
controller:
  saturation: {d1: 0.88, d2: 0.3}     # the nominal (48) of the recoverable region
