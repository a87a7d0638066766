# Table VI, scenario S1 (A): n = 2.3, Pt = 30 mW, d = 80 m.
extends: table-vi
name: S1
description: Table VI S1 (acceptable) n=2.3 Pt=30mW d=80m
expected_region: acceptable
channel:
  radio: {n: 2.3, pt_mW: 30.0, d_m: 80.0}
