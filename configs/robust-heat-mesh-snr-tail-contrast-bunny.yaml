# The spoa-mesh heat setting (configs/robust-heat-mesh-snr-horse.yaml) on the Bunny, detected by
# `statistic: tail-contrast`: the mean over b = 0.2, 0.3, 0.4, 0.5 of the labelled tail's share
# less the opposite tail's. The same marked and attacked meshes are also read with
# `tail-mean` and with the paper's D_w at b = 0.3 (`readings`: one embedding, three settings).
# Full protocol (1,000 correct + 1,000 wrong keys). About 1 h on 2 cores.
name: robust-heat-mesh-snr-tail-contrast-bunny
meshes: [bunny]
scheme: {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5,
         refresh: 10, snr_db: spoa-mesh, statistic: tail-contrast,
         readings: [{statistic: tail-mean}, {statistic: tail}]}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
