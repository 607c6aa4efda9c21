# @package _global_
# The paper's Table IV ("parallel mixing within CCM"): 1 to 7 kNN levels k = 16, 32, ...,
# 16 n (Table IV lists them up to 112), one multirun (one job per row, in this order):
#   python train.py -m experiment=ablation_levels
# One row alone: python train.py experiment=ablation_levels 'model.backbone.levels=[16]'
# Paper (ESD Acc %): 1 level 81.23 (k = 16, "equivalent to PointMixer"; a GMNN with one CCM
# level, not model=pointmixer), 2: 89.04, 3: 92.50, 4: 96.91, 5: 96.05, 6: 95.37, 7: 93.75.
# Weights: proportional to k (the paper gives them only for four levels, 0.1..0.4, which
# is what this rule yields there). As in ablation_ksets, only the mixer blocks' CCM levels
# change: the transitions keep the default's levels and weights.
defaults:
  - override /model: gmnn

model:
  backbone:
    levels: [16, 32, 48, 64]
    weights: null
    down:
      levels: [16, 32, 48, 64]
      weights: [0.1, 0.2, 0.3, 0.4]
    up:
      levels: [16, 32, 48, 64]
      weights: [0.1, 0.2, 0.3, 0.4]

hydra:
  sweeper:
    params:
      model.backbone.levels: "[16],[16,32],[16,32,48],[16,32,48,64],[16,32,48,64,80],[16,32,48,64,80,96],[16,32,48,64,80,96,112]"
