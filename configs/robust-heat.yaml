# Issue 5 (beyond the paper): spoa-robust's scale embedding with the resolution-independent heat
# operator at scale 0.002 (configs/ablation-heat-2.yaml: the best of the lengths measured at
# 30-70 % decimation), at the faithful spoa's SNR or lighter, under Table 2's decimation levels on
# all four shipped meshes. 300 correct + 300 wrong keys (the 1,000-key protocol takes ~1 h here):
# `meshmark run configs/robust-heat.yaml` (add --keys 1000 for Table 2's protocol).
name: robust-heat
meshes: [bunny, foot, dino, horse]
scheme: {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}}
keys: {correct: 300, wrong: 300, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
