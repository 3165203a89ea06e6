# Issue 5 ablation (beyond the paper): around t 0.35 on the Foot (configs/robust-foot.yaml): the
# threshold b, longer gaps, shorter intervals, full flattening. None beats t 0.35 alone at 50 %.
# `meshmark run configs/ablation-foot-2.yaml --keys 60`.
name: ablation-foot-2
meshes: [foot]
schemes:
  - {name: spoa-robust, t_deg: 0.35}
  - {name: spoa-robust, t_deg: 0.35, b: 0.2}
  - {name: spoa-robust, t_deg: 0.35, b: 0.45}
  - {name: spoa-robust, t_deg: 0.35, eps_deg: 1.0}
  - {name: spoa-robust, t_deg: 0.25}
  - {name: spoa-robust, t_deg: 0.35, strength: 1.0}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
