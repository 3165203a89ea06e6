# The example plugin scheme `qim` (examples/qim_scheme.py) beside spoa and cho-1 on the small Bunny.
name: compare-plugin
meshes: [bunny-small]
plugins: [qim_scheme.py]              # a module name, or a .py file relative to this config
schemes:
  - {name: spoa}
  - {name: cho-1, alpha: 0.05}
  - {name: qim, step: 1.0e-4}
keys: {correct: 40, wrong: 40, seed: 0}
attacks:
  - {name: none}
  - {name: noise, levels: [0.05], params: {mode: amplitude}}
  - {name: simplify, levels: [0.2]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
