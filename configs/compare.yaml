# Issue 5 comparison: the paper's SPOA, spoa-robust (its default) and the field's baseline
# (Cho, Prost, Jung 2007, methods I and II) over the attack catalogue at its standard
# levels, on the shipped meshes.  Distortion is roughly matched at ~60 dB (eq 30) on the
# Bunny: spoa 60.4, spoa-robust 60.7, cho-1 (alpha 0.05) 63.5, cho-2 (alpha 0.3) 62.8 dB.
# `spoa-robust heat` is the setting that meets issue 5's decimation goal under the full protocol
# (configs/robust-heat-mesh-snr-margin-*.yaml): heat operator, t 0.5 deg, one amount of marking per
# mesh at the faithful mean SNR plus a margin, read by tail-contrast.
# remesh is left out here (15-20 s per call on the Bunny; see catalogue.yaml).
# Cost: about 30 attack levels per correct key and scheme; `make compare KEYS=20` for a look.
name: compare
meshes: [bunny, foot, dino, horse]
schemes:
  - {name: spoa}
  - {name: spoa-robust}
  - {name: cho-1, alpha: 0.05}
  - {name: cho-2, alpha: 0.3}
  - {name: spoa-robust, label: spoa-robust heat, operator: heat, operator_params: {scale: 0.002},
     t_deg: 0.5, eps_deg: 0.5, refresh: 10, snr_db: spoa-mesh, snr_margin_db: auto,
     statistic: tail-contrast}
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
