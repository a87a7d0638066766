# Table VI, scenario S7 (A): n = 3.0, Pt = 60 mW, d = 40 m.
extends: table-vi
name: S7
description: Table VI S7 (acceptable) n=3.0 Pt=60mW d=40m
expected_region: acceptable
channel:
  radio: {n: 3.0, pt_mW: 60.0, d_m: 40.0}
