# Issue 5 (beyond the paper): the Foot with `heat` 0.002, t 0.5°, ε 0.5° and `refresh: 3` (the
# sides corrected against the marked mesh's own operator within the faithful scheme's SNR; see
# configs/ablation-heat-refresh.yaml), 1,000 correct + 1,000 wrong keys, Table 2's levels.
name: robust-heat-refresh-foot
meshes: [foot]
scheme: {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5, refresh: 3}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
