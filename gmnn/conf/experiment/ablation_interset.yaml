# @package _global_
# GMNN's inter-set operator, one multirun (one job per row, in this order):
#   python train.py -m experiment=ablation_interset
# edges (the default): PointMixer's inter-set mixing through the inverse map, the intra-set's
# per-edge terms sent back to each neighbour and normalised over its inverse set;
# summary: the earlier operator, g4(u_i) of every set over the k = 16 inverse map;
# none: intra-set mixing only. Everything else is the default GMNN (parameter counts differ:
# 3.83 M, 4.47 M, 3.55 M).
defaults:
  - override /model: gmnn

model:
  backbone:
    mixer:
      inter: edges

hydra:
  sweeper:
    params:
      model.backbone.mixer.inter: edges,summary,none
