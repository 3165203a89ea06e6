# Issue 5 ablation (beyond the paper): does `refresh` make a coarser `heat` scale strong?
# Scales 0.004 stayed flat under decimation but was weak from the start without refresh;
# refresh 1 at 0.002 asks whether the partial last correction spoils the Dino and the Horse.
# `meshmark run configs/ablation-heat-scale-refresh.yaml` (60 + 60 keys).
name: ablation-heat-scale-refresh
meshes: [bunny, foot, dino, horse]
schemes:
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.004}, t_deg: 0.5, eps_deg: 0.5, refresh: 3}
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5, refresh: 1}
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.003}, t_deg: 0.5, eps_deg: 0.5, refresh: 3}
keys: {correct: 60, wrong: 60, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.3, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
