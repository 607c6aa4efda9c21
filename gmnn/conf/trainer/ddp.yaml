# Distributed data parallel on the visible GPUs (accelerator=cpu devices=2 runs two CPU processes with gloo).
defaults:
  - default
strategy: ddp
accelerator: auto
devices: auto
sync_batchnorm: true
