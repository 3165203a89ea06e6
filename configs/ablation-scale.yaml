# Issue 5 ablation (beyond the paper): spoa-robust with the paper's tail cut against the same
# scheme whose embedding shrinks the whole labelled side of d_r (embedding: scale) with the
# strength that gives exactly the paper-faithful spoa's SNR on each mesh and key
# (snr_db: spoa), under quadric decimation 0-70 %.
# `meshmark run configs/ablation-scale.yaml --keys 60`.
name: ablation-scale
meshes: [bunny, foot, dino, horse]
schemes:
  - {name: spoa-robust, embedding: cut}
  - {name: spoa-robust, embedding: scale, snr_db: spoa, t_deg: 1.4, b: 0.6}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.3, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
