# The default callbacks and early stopping on the metric that picks the best checkpoint.
defaults:
  - default
  - _self_
early_stopping:
  _target_: lightning.pytorch.callbacks.EarlyStopping
  monitor: ${callbacks.best.monitor}
  mode: ${callbacks.best.mode}
  patience: 10             # validation epochs without improvement before stopping
  min_delta: 0.0
