# Issue 5 ablation (beyond the paper): the interval length t. A wrong key's intervals overlap the
# marked intervals, so its D_w varies with the overlap; more, shorter intervals average that out,
# while the binomial noise of the tail shares depends only on the total vertex count.
# `meshmark run configs/ablation-interval.yaml --keys 60`.
name: ablation-interval
meshes: [bunny, foot, dino, horse]
schemes:
  - {name: spoa-robust, embedding: cut}
  - {name: spoa-robust, embedding: cut, t_deg: 0.7}
  - {name: spoa-robust, embedding: scale, snr_db: spoa, b: 0.3, t_deg: 1.4}
  - {name: spoa-robust, embedding: scale, snr_db: spoa, b: 0.3, t_deg: 0.7}
  - {name: spoa-robust, embedding: scale, snr_db: spoa, b: 0.3, t_deg: 0.35}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.3, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
