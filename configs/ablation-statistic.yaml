# Issue 5 ablation (beyond the paper): what detection scores. The scale embedding shrinks the
# labelled side's deviation by (1 - strength); `statistic: spread` reads that as the mean over
# intervals of w·log(σ_l/σ_r) (eq 17-18's side deviations), instead of the paper's tail share
# beyond b·σ (eq 26-27). Same embeddings (spoa-robust's default, at the faithful spoa's SNR).
# `meshmark run configs/ablation-statistic.yaml --keys 60`.
name: ablation-statistic
meshes: [bunny, foot, dino, horse]
schemes:
  - {name: spoa-robust}
  - {name: spoa-robust, statistic: spread}
  - {name: spoa-robust, statistic: spread, t_deg: 1.4}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.3, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
