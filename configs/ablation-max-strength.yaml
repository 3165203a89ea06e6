# Issue 5 ablation (beyond the paper): spend the whole SNR budget. With `heat` 0.002, t 0.5°,
# ε 0.5° the flattening costs less than the faithful scheme's SNR on every mesh (strength capped
# at 1, 2.8–8.5 dB left); `max_strength` lets the embedding push the labelled sides past 0.
# `meshmark run configs/ablation-max-strength.yaml` (60 + 60 keys).
name: ablation-max-strength
meshes: [bunny, foot, dino, horse]
schemes:
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5, max_strength: 3.0}
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5, max_strength: 1.5, refresh: 3}
keys: {correct: 60, wrong: 60, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.3, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
