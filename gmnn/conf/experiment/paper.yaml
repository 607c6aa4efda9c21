# @package _global_
# The paper's training recipe (Kachole et al., CVPRW 2023, "Training"), and only what it states:
# SGD, lr 0.001, momentum 0.9, weight decay 1e-4, batch 4, T = 100 ms, N_max = 10000, the
# "effective" scheme of GTNN (L subsets, one per epoch; L = 4 is our choice, the paper gives
# none), graphs of any size (no min_events drop), no augmentation, no schedule, no gradient
# clipping, plain cross-entropy. Not stated by the paper, so ours: the loss (cross-entropy),
# the epoch count. Anything beyond the paper is a named option on top, e.g.
# data.augment.enabled=true, data.min_events=100, model.loss.class_weights=inverse_frequency,
# scheduler.name=cosine, trainer.gradient_clip_val=1.0 (docs/training.md).
#   python train.py experiment=paper data=esd data.root=/path/to/ESD
optimizer:
  name: sgd
  lr: 0.001
  momentum: 0.9
  weight_decay: 0.0001
scheduler: null
model:
  loss:
    name: cross_entropy
    class_weights: null
data:
  batch_size: 4
  window_ms: 100
  stride_ms: null
  n_max: 10000
  subsample: recent
  use_polarity: false
  min_events: 1
  effective_subsets: 4
  augment:
    enabled: false
trainer:
  max_epochs: 100           # our choice: 100 epochs of 1/L of the training windows = 25 passes
  gradient_clip_val: null
