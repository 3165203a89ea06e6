# The schemes compared over the attack catalogue on the four shipped meshes (make compare); left out: remesh (slow) and reorder (which no scheme's detection depends on).
name: compare
meshes: [bunny, foot, dino, horse]
schemes:
  - {name: spoa}
  - {name: spoa-robust}
  - {name: cho-1, alpha: 0.05}
  - {name: cho-2, alpha: 0.3}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: none, levels: [0]}
  - {name: similarity, levels: [0.5, 2.0]}
  - {name: noise, levels: [0.05, 0.1, 0.3, 0.5], params: {mode: amplitude}}
  - {name: simplify, levels: [0.1, 0.3, 0.5, 0.7, 0.9]}
  - {name: smooth, levels: [5, 10, 30, 50]}
  - {name: quantize, levels: [11, 10, 9, 8, 7]}
  - {name: subdivide, levels: [1]}
  - {name: crop, levels: [0.1, 0.2, 0.3]}
  - {name: file, levels: [stl, ply32, obj6]}
executor: {kind: local, workers: 2}
detector: {n_reference: 64}
