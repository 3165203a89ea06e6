# Table 2's protocol for the best Bunny setting found in issue 5 (beyond the paper):
# spoa-robust (area frame) with the smooth embedding (embedding: scale) at exactly the
# paper-faithful spoa's SNR on each key (snr_db: spoa), detection threshold b = 0.3.
# On the Foot this setting is worse than the cut (README, "Beyond the paper"); spoa-robust's
# default is this with t 0.7 (configs/robust-short-intervals.yaml).
name: table2-robust-scale
meshes: [bunny]
scheme: {name: spoa-robust, embedding: scale, snr_db: spoa, b: 0.3, t_deg: 1.4}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 64}
paper: table2
