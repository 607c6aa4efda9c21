# @package _global_
# GMNN's values with and without their position embedding, one multirun (one job per row):
#   python train.py -m experiment=ablation_values
# true (the default): g3(x_j) + D_v(e_i - e_j), a linear embedding of the offset, as PointMixer's
# code adds to its values; false: g3(x_j) alone, the paper's eq. 6 as printed (docs/models.md,
# "Position in the values"). The transitions down follow the mixers' setting; all else is the
# default GMNN (3.83 M and 3.82 M parameters).
defaults:
  - override /model: gmnn

model:
  backbone:
    mixer:
      value_pos: true
    down:
      value_pos: ${model.backbone.mixer.value_pos}

hydra:
  sweeper:
    params:
      model.backbone.mixer.value_pos: true,false
