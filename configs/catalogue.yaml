# Every attack at its standard levels, SPOA on the shipped Bunny (README; try --keys 10: remesh is slow).
name: catalogue
meshes: [bunny]
scheme: {name: spoa, t_deg: 1.4, b: 0.6, operator: mean}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: none, levels: [0]}
  - {name: similarity, levels: [0.5, 2.0]}                  # uniform scale factor
  - {name: reorder, levels: [0]}
  - {name: noise, levels: [0.05, 0.1, 0.3, 0.5], params: {mode: amplitude}}   # % of mean radius
  - {name: simplify, levels: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]}   # vertex share removed
  - {name: smooth, levels: [5, 10, 30, 50]}                 # iterations
  - {name: quantize, levels: [11, 10, 9, 8, 7]}             # bits per coordinate
  - {name: subdivide, levels: [1]}                          # rounds
  - {name: crop, levels: [0.1, 0.2, 0.3]}                   # vertex share cut away
  - {name: remesh, levels: [1.0, 2.0]}                      # target edge length (× mean)
  - {name: file, levels: [stl, ply32, obj6]}                # lossy file round trips
executor: {kind: local, workers: 2}
detector: {n_reference: 64}
