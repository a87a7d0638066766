# Table VI, scenario S3 (A): n = 2.3, Pt = 60 mW, d = 120 m.
extends: table-vi
name: S3
description: Table VI S3 (acceptable) n=2.3 Pt=60mW d=120m
expected_region: acceptable
channel:
  radio: {n: 2.3, pt_mW: 60.0, d_m: 120.0}
