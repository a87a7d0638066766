# Table VI, scenario S5 (A): n = 3.0, Pt = 30 mW, d = 25 m.
extends: table-vi
name: S5
description: Table VI S5 (acceptable) n=3.0 Pt=30mW d=25m
expected_region: acceptable
channel:
  radio: {n: 3.0, pt_mW: 30.0, d_m: 25.0}
