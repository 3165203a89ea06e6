# Issue 5 (beyond the paper): spoa-robust with the smooth embedding (embedding: scale) at exactly
# the paper-faithful spoa's SNR on every mesh and key (snr_db: spoa), detection threshold b 0.3 and
# intervals of t = 0.7° (configs/ablation-interval.yaml), under Table 2's protocol on all four
# shipped meshes: 1,000 correct + 1,000 wrong keys, decimation 0-70 %.
name: robust-short-intervals
meshes: [bunny, foot, dino, horse]
scheme: {name: spoa-robust, embedding: scale, snr_db: spoa, b: 0.3, t_deg: 0.7}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
