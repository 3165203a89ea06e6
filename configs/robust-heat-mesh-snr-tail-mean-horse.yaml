# configs/robust-heat-mesh-snr-horse.yaml with detection by `statistic: tail-mean`: the mean of the
# paper's D_w over the thresholds b = 0.2, 0.3, 0.4, 0.5 instead of D_w at b = 0.3 alone. The
# embedding is the same (with the scale embedding b is only the detection threshold). The Horse
# alone, under the full protocol (1,000 correct + 1,000 wrong keys): the mesh whose 70 % missed
# 1e-2 with b = 0.3 (0.014 against wrong-marked keys). About 25 min on 2 cores.
name: robust-heat-mesh-snr-tail-mean-horse
meshes: [horse]
scheme: {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5,
         refresh: 10, snr_db: spoa-mesh, statistic: tail-mean, thresholds: [0.2, 0.3, 0.4, 0.5]}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
