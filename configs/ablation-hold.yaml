# Issue 5 ablation (beyond the paper): `hold` keeps the other vertices of the labelled intervals
# at their d_r while the labelled side shrinks (or is pushed past 0 with max_strength), so that
# the sides' moves push no neighbour into the tail. `heat` 0.002, t 0.5°, ε 0.5°, matched SNR.
# `meshmark run configs/ablation-hold.yaml` (60 + 60 keys).
name: ablation-hold
meshes: [bunny, foot, dino, horse]
schemes:
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5, max_strength: 3.0, hold: true}
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5, hold: true}
keys: {correct: 60, wrong: 60, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.3, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
