# The default callbacks and early stopping on the metric that picks the best checkpoint
# (gmnn.config.sections.EarlyStoppingConfig: patience 10 validation epochs).
defaults:
  - default
  - _self_
early_stopping: {}
