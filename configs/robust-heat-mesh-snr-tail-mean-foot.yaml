# configs/robust-heat-mesh-snr-tail-mean-horse.yaml on the Foot: the same setting, detection by the
# mean of D_w over b = 0.2, 0.3, 0.4, 0.5, under the full protocol (1,000 correct + 1,000 wrong keys).
# About 45 min on 2 cores.
name: robust-heat-mesh-snr-tail-mean-foot
meshes: [foot]
scheme: {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5,
         refresh: 10, snr_db: spoa-mesh, statistic: tail-mean, thresholds: [0.2, 0.3, 0.4, 0.5]}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
