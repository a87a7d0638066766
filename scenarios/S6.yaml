# Table VI, scenario S6 (M): n = 3.0, Pt = 30 mW, d = 35 m.
extends: table-vi
name: S6
description: Table VI S6 (marginal) n=3.0 Pt=30mW d=35m
expected_region: marginal
channel:
  radio: {n: 3.0, pt_mW: 30.0, d_m: 35.0}
