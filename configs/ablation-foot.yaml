# Issue 5 ablation (beyond the paper): the Foot, where spoa-robust's default falls short of the
# paper's Table 2; longer gaps, shorter intervals and the paper's b with the scale embedding at the
# faithful SNR. `meshmark run configs/ablation-foot.yaml --keys 60`.
name: ablation-foot
meshes: [foot]
schemes:
  - {name: spoa-robust}
  - {name: spoa-robust, eps_deg: 1.4}
  - {name: spoa-robust, t_deg: 0.5}
  - {name: spoa-robust, t_deg: 0.35}
  - {name: spoa-robust, b: 0.6}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
