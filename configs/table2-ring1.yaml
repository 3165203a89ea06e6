# Table 2's protocol with the ring-1 mean (eq 11) instead of eq 14, for comparison (make reproduce-table2-ring1).
name: table2-ring1
meshes: [foot, bunny]
scheme: {name: spoa, t_deg: 1.4, b: 0.6, operator: mean}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]}
executor: {kind: local, workers: 2}
detector: {n_reference: 64}
paper: table2
