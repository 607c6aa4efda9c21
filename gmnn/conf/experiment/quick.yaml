# @package _global_
# A smoke run in about a minute on a CPU: two short epochs, small report.
#   python train.py experiment=quick
trainer:
  max_epochs: 2
  limit_train_batches: 10
  limit_val_batches: 4
  log_every_n_steps: 2
report:
  max_batches: 4
  timing:
    num_graphs: 8
    batch_size: 8
    repeats: 1
  plots:
    num_windows: 2
