# Issue 5 (beyond the paper): `heat` 0.002, t 0.5°, ε 0.5°, with up to ten corrections against the
# marked mesh's own operator (`refresh: 10`) and one amount of marking per mesh
# (`snr_db: spoa-mesh`: the amount whose mean SNR over 32 reference keys equals the paper-faithful
# `spoa`'s mean SNR with the same keys), so that every key gets the same marking instead of a
# share set by its own budget. One setting for all four meshes. 150 + 150 keys, Table 2's levels;
# about 25 min on 2 cores. `--keys 1000` runs the full protocol.
name: robust-heat-mesh-snr
meshes: [bunny, foot, dino, horse]
scheme: {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5,
         refresh: 10, snr_db: spoa-mesh}
keys: {correct: 150, wrong: 150, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
