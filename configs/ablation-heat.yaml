# Issue 5 ablation (beyond the paper): a resolution-independent operator. `heat` smooths r by
# implicit heat flow over the surface, (M + τL) H = M r with the cotangent Laplacian, lumped areas
# and τ = (scale·√area)², so that a survivor's d_r hardly changes under decimation
# (meshmark/heat_operator.py). spoa-robust's scale embedding at the faithful spoa's SNR, with the
# default ring-1 mean and with heat at two smoothing lengths (~0.6 and ~1 edge on the Dino).
# `meshmark run configs/ablation-heat.yaml --keys 60`.
name: ablation-heat
meshes: [bunny, foot, dino, horse]
schemes:
  - {name: spoa-robust}
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.004}}
  - {name: spoa-robust, operator: heat, operator_params: {scale: 0.007}}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.3, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
