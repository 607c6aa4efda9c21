# @package _global_
# The paper's Table V ("impact of varying the kNN size"): the five k sets of the CCM levels,
# one multirun (one job per row, numbered in this order):
#   python train.py -m experiment=ablation_ksets
# One row alone: python train.py experiment=ablation_ksets 'model.backbone.levels=[3,3,9,12]'
# Paper (ESD Acc %): (3, 3, 9, 12) 89.23, (8, 16, 24, 32) 93.04, (16, 32, 48, 64) 96.91,
# (25, 50, 75, 100) 95.19, (40, 80, 160, 240) 92.50.
# Only the mixer blocks' CCM levels change: every row keeps the default's weights 0.1..0.4
# (a repeated level, as 3 in the first set, is one softmax carrying both weights) and all
# else of the default GMNN; the transitions down keep the default levels and weights and
# the transition up its default level prior (backbone.down / backbone.up below hold them, so
# they do not follow model.backbone.levels). The inter-set step (inter: edges) mixes the intra-set's own
# per-edge terms, so its map is that of the CCM levels by definition.
defaults:
  - override /model: gmnn

model:
  backbone:
    levels: [16, 32, 48, 64]
    weights: [0.1, 0.2, 0.3, 0.4]
    down:
      levels: [16, 32, 48, 64]
      weights: [0.1, 0.2, 0.3, 0.4]
    up:
      levels: [16, 32, 48, 64]
      weights: [0.1, 0.2, 0.3, 0.4]

hydra:
  sweeper:
    params:
      model.backbone.levels: "[3,3,9,12],[8,16,24,32],[16,32,48,64],[25,50,75,100],[40,80,160,240]"
