# Issue 5 ablation (beyond the paper): spoa-robust with the paper's tail cut against the same
# scheme whose embedding shrinks the whole labelled side of d_r by 80 % (embedding: scale),
# which costs about the same SNR on the Bunny, under quadric decimation 0-70 %.
# `meshmark run configs/ablation-scale.yaml --keys 60`.
name: ablation-scale
meshes: [bunny, foot]
schemes:
  - {name: spoa-robust}
  - {name: spoa-robust, embedding: scale, strength: 0.8}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.3, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
