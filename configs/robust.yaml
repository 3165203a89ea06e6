# spoa-robust, its defaults, under Table 2's protocol to 70 % decimation on the four shipped meshes (make reproduce-robust).
name: robust
meshes: [bunny, foot, dino, horse]
scheme: {name: spoa-robust}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
