# Table 2 of the paper in its own setting: SPOA with eq 14, t 1.4°, b 0.6, decimation 0-50 %, Foot and Bunny (make reproduce-table2).
name: table2
meshes: [foot, bunny]                # shipped names or file paths
scheme: {name: spoa, t_deg: 1.4, b: 0.6, operator: bezier}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]}
executor: {kind: local, workers: 2}
detector: {n_reference: 64}
paper: table2
