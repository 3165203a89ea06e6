# Issue 5 ablation, third round (beyond the paper): the heat operator (scale 0.002) with shorter
# intervals, for the cells that configs/robust-heat.yaml left open (wrong-marked keys without
# attack on Dino and Horse, 70 % on the Horse, the Foot). `meshmark run configs/ablation-heat-3.yaml --keys 60`.
name: ablation-heat-3
meshes: [foot, dino, horse]
schemes:
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5}
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.35, eps_deg: 0.7}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.3, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
