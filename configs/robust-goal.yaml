# Issue 5's goal, all four shipped meshes in one run (`make reproduce-robust`): the spoa-robust
# setting of configs/robust-heat-mesh-snr-margin-{bunny,foot,dino,horse}.yaml, in one run and one
# table. Heat operator (scale 0.002 of the diagonal), t 0.5 deg, eps 0.5 deg, one
# amount of marking per mesh matched to the paper-faithful spoa's mean SNR plus two standard
# errors (snr_margin_db: auto) with up to 10 corrections against the marked mesh's own operator;
# read by tail-contrast, and by tail-mean on the same attacked meshes.
# Full protocol (1,000 correct + 1,000 wrong keys): about 2.5 h on 2 cores; `--keys 100` for a look.
name: robust-goal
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
