# @package _global_
# What `data=synthetic` (the 16 classes) brings on top of train.yaml (docs/training.md,
# "Learning the 16 classes"): a warm start from the packaged object-vs-background GMNN (all but
# the head's last layer) and an epoch count for about 30 minutes on 2 CPU cores (96 steps per epoch).
init_from: pretrained
trainer:
  max_epochs: 6
