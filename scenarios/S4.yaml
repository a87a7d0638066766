# Table VI, scenario S4 (M): n = 2.3, Pt = 60 mW, d = 140 m.
extends: table-vi
name: S4
description: Table VI S4 (marginal) n=2.3 Pt=60mW d=140m
expected_region: marginal
channel:
  radio: {n: 2.3, pt_mW: 60.0, d_m: 140.0}
