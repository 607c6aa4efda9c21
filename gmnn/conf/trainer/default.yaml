# Lightning Trainer (any Trainer argument can be set here or on the command line;
# arguments not listed need a leading +, e.g. +trainer.profiler=simple).
_target_: lightning.pytorch.Trainer
accelerator: auto
devices: 1
num_nodes: 1                  # machines; >1 with DDP (trainer=ddp) under hydra/launcher=submitit_slurm (docs/training.md)
max_epochs: 16
max_steps: -1
limit_train_batches: null     # null = all; a float is a fraction, an int a number of batches
limit_val_batches: null
precision: 32-true
deterministic: ${deterministic}
gradient_clip_val: 1.0
accumulate_grad_batches: 1
log_every_n_steps: 10
check_val_every_n_epoch: 1
num_sanity_val_steps: 0
enable_progress_bar: true
enable_model_summary: true
