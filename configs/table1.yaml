# Table 1 of the paper: POA, 300-600 marks, power 0.001, no attack, on the Dino at the paper's size and shipped size (make reproduce-table1).
name: table1
meshes: [dino-5497, dino]
schemes:
  - {name: poa, n_marks: 300, power: 0.001}
  - {name: poa, n_marks: 400, power: 0.001}
  - {name: poa, n_marks: 500, power: 0.001}
  - {name: poa, n_marks: 600, power: 0.001}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: none, levels: [0]}
executor: {kind: local, workers: 2}
detector: {n_reference: 64}
paper: table1
