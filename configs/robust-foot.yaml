# Issue 5 (beyond the paper): spoa-robust's default with t = 0.35° on the Foot, the one shipped mesh
# where t = 0.7° falls short of the paper's Table 2 (configs/ablation-foot.yaml), under Table 2's
# protocol: 1,000 correct + 1,000 wrong keys, decimation 0-70 %. t is a parameter of the scheme
# that the owner chooses per model and gives again to the detector, like the key.
name: robust-foot
meshes: [foot]
scheme: {name: spoa-robust, t_deg: 0.35}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
