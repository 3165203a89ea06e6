# Table 2's protocol for spoa-robust (SPOA with the area-weighted frame, beyond the paper),
# on the shipped Bunny, decimation 0-70 %.  Compare with configs/table2.yaml (the paper's SPOA).
name: table2-robust
meshes: [bunny]
scheme: {name: spoa-robust, embedding: cut, t_deg: 1.4, b: 0.6, operator: mean}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 64}
paper: table2
