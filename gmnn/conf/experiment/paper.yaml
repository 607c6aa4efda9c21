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
# the paper's window settings are the data base's defaults (gmnn.config.data.DataConfig),
# whichever data config is chosen: ${gmnn_default:data.<key>} is that default
data:
  batch_size: ${gmnn_default:data.batch_size}
  window_ms: ${gmnn_default:data.window_ms}
  stride_ms: ${gmnn_default:data.stride_ms}
  n_max: ${gmnn_default:data.n_max}
  subsample: ${gmnn_default:data.subsample}
  use_polarity: ${gmnn_default:data.use_polarity}
  min_events: ${gmnn_default:data.min_events}
  effective_subsets: ${gmnn_default:data.effective_subsets}
  augment:
    enabled: ${gmnn_default:data.augment.enabled}
trainer:
  max_epochs: 100           # our choice: 100 epochs of 1/L of the training windows = 25 passes
  gradient_clip_val: null
