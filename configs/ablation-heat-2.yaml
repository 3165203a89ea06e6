# Issue 5 ablation, second round (beyond the paper): the heat operator at shorter smoothing
# lengths (configs/ablation-heat.yaml found 0.004 flat in decimation but weak without attack).
# `meshmark run configs/ablation-heat-2.yaml --keys 60`.
name: ablation-heat-2
meshes: [bunny, foot, dino, horse]
schemes:
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}}
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.001}}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.3, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
