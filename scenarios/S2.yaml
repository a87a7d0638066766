# Table VI, scenario S2 (M): n = 2.3, Pt = 30 mW, d = 100 m.
extends: table-vi
name: S2
description: Table VI S2 (marginal) n=2.3 Pt=30mW d=100m
expected_region: marginal
channel:
  radio: {n: 2.3, pt_mW: 30.0, d_m: 100.0}
