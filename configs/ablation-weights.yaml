# Issue 5 ablation (beyond the paper): spoa-robust with the tail cut (area frame), with area-weighted
# interval statistics (interval_weights: area), and with a safety margin below the detection
# threshold (margin 0.8, landing at 0.7 b·sigma), under quadric decimation 0-70 %.
# `meshmark run configs/ablation-weights.yaml --keys 60`.
name: ablation-weights
meshes: [bunny, foot]
schemes:
  - {name: spoa-robust, embedding: cut}
  - {name: spoa-robust, embedding: cut, interval_weights: area}
  - {name: spoa-robust, embedding: cut, margin: 0.8, deposit: 0.7}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.3, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
