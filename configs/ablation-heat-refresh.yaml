# Issue 5 ablation (beyond the paper): `heat` 0.002, t 0.5°, ε 0.5° (configs/robust-heat-t05.yaml)
# with the sides flattened again against the marked mesh's own operator (`refresh`), at the
# faithful scheme's SNR. `meshmark run configs/ablation-heat-refresh.yaml --keys 60`.
name: ablation-heat-refresh
meshes: [bunny, foot, dino, horse]
schemes:
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5, refresh: 3}
keys: {correct: 60, wrong: 60, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.3, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
