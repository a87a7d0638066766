# Table VI, scenario S8 (M): n = 3.0, Pt = 60 mW, d = 45 m.
extends: table-vi
name: S8
description: Table VI S8 (marginal) n=3.0 Pt=60mW d=45m
expected_region: marginal
channel:
  radio: {n: 3.0, pt_mW: 60.0, d_m: 45.0}
