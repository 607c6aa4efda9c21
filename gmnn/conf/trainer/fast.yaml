# A few steps only: checks that everything runs (checkpoints and logs are still written).
defaults:
  - default
accelerator: cpu
devices: 1
max_epochs: 1
limit_train_batches: 3
limit_val_batches: 2
log_every_n_steps: 1
enable_progress_bar: false
