# Issue 5: spoa-robust with the paper's tail cut (area frame; t 1.4, b 0.6) under Table 2's protocol
# on the other shipped meshes, 1,000 correct + 1,000 wrong keys, decimation 0-70 %.
# The Bunny is configs/table2-robust.yaml.
name: robust-meshes
meshes: [foot, dino, horse]
scheme: {name: spoa-robust, embedding: cut}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
