# Issue 5 (beyond the paper): configs/robust-heat.yaml with intervals of t = 0.5°, ε = 0.5°
# (configs/ablation-heat-3.yaml: better than 0.7° without attack on Dino and Horse, as good at 70 %),
# under Table 2's decimation levels. 300 correct + 300 wrong keys (add --keys 1000 for the protocol).
name: robust-heat-t05
meshes: [bunny, dino, horse]
scheme: {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5}
keys: {correct: 300, wrong: 300, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
