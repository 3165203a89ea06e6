# Issue 5 ablation, second round (beyond the paper): the scale embedding with shorter intervals
# (configs/ablation-interval.yaml found t 0.7 far better than 1.4), shorter gaps so that the
# intervals cover as much of [0, π] as at t 1.4, and the resolution-independent ball-mean operator.
# `meshmark run configs/ablation-interval-2.yaml --keys 60`.
name: ablation-interval-2
meshes: [bunny, foot, dino, horse]
schemes:
  - {name: spoa-robust, embedding: scale, snr_db: spoa, b: 0.3, t_deg: 0.7, eps_deg: 0.35}
  - {name: spoa-robust, embedding: scale, snr_db: spoa, b: 0.3, t_deg: 0.5, eps_deg: 0.25}
  - {name: spoa-robust, embedding: scale, snr_db: spoa, b: 0.3, t_deg: 0.7, operator: ball-mean, operator_params: {radius: 0.01}}
  - {name: spoa-robust, embedding: scale, snr_db: spoa, b: 0.3, t_deg: 0.7, operator: ball-mean, operator_params: {radius: 0.02}}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
