# configs/robust-heat-mesh-snr-tail-contrast-horse.yaml with `snr_margin_db: auto`: the amount of
# marking is chosen so that the reference keys' mean SNR is two standard errors (of their mean
# difference to the faithful scheme) above the faithful mean, so that the mean SNR of other keys
# is no lower than the faithful scheme's with about 98 % confidence. Detected by `tail-contrast`;
# the same attacked meshes are also read with `tail-mean` (`readings`).
# Full protocol (1,000 correct + 1,000 wrong keys). About 30 min on 2 cores.
name: robust-heat-mesh-snr-margin-horse
meshes: [horse]
scheme: {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5,
         refresh: 10, snr_db: spoa-mesh, snr_margin_db: auto, statistic: tail-contrast,
         readings: [{statistic: tail-mean}]}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
