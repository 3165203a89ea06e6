# configs/robust-heat-mesh-snr.yaml on the Bunny and the Dino, under the full protocol (1,000 correct +
# 1,000 wrong keys), the two meshes that the per-mesh configs for the Horse and the Foot leave out.
# About 1 h on 2 cores.
name: robust-heat-mesh-snr-bunny-dino
meshes: [bunny, dino]
scheme: {name: spoa-robust, operator: heat, operator_params: {scale: 0.002}, t_deg: 0.5, eps_deg: 0.5,
         refresh: 10, snr_db: spoa-mesh}
keys: {correct: 1000, wrong: 1000, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7]}
executor: {kind: local, workers: 2}
detector: {n_reference: 32}
paper: table2
