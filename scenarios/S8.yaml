# Table VI, scenario S8 (M): n = 3.0, Pt = 60 mW, d = 45 m.
name: S8
description: Table VI S8 (marginal) n=3.0 Pt=60mW d=45m
expected_region: marginal
channel:
  model: ideal   # until a propagation model exists; see docs/scenarios.md
  radio: {n: 3.0, pt_mW: 60.0, d_m: 45.0}
