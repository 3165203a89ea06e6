# A few-seconds end-to-end check of the harness: the small Bunny, 20 + 20 keys, two levels (make smoke).
name: smoke
meshes: [bunny-small]
scheme: {name: spoa, t_deg: 1.4, b: 0.6, operator: mean}
keys: {correct: 20, wrong: 20, seed: 0, per_task: 10}
attacks:
  - {name: simplify, levels: [0.0, 0.2]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
