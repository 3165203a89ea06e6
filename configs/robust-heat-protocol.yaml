# Issue 5's protocol for the best heat setting (configs/robust-heat-t05.yaml: heat 0.002, t 0.5°,
# ε 0.5°) on the four meshes of the goal, 1,000 correct + 1,000 wrong keys, Table 2's levels.
# About 70 min on 2 cores.
name: robust-heat-protocol
meshes: [bunny, foot, dino, horse]
scheme: {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
