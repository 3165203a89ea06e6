# spoa-robust under Table 2's protocol to 70 % decimation on the four shipped meshes (make reproduce-robust).
name: robust
meshes: [bunny, foot, dino, horse]
scheme: {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5,
         refresh: 10, snr_db: spoa-mesh, snr_margin_db: auto, statistic: tail-contrast,
         readings: [{statistic: tail-mean}]}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
