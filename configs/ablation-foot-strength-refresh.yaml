# Issue 5 ablation (beyond the paper): on the Foot, how much of the SNR budget to spend on
# strength (past 0) and how much on refresh's corrections. `heat` 0.002, t 0.5°, ε 0.5°.
# `meshmark run configs/ablation-foot-strength-refresh.yaml` (60 + 60 keys).
name: ablation-foot-strength-refresh
meshes: [foot]
schemes:
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5, max_strength: 1.25, refresh: 3}
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5, max_strength: 2.0, refresh: 3}
keys: {correct: 60, wrong: 60, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.3, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
