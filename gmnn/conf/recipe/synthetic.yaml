# @package _global_
# What `data=synthetic` (the 16 classes) brings on top of train.yaml (docs/training.md,
# "Learning the 16 classes"): a warm start from the packaged object-vs-background GMNN (all but
# the head's output layer; other variants and sizes train from scratch), the object head
# (issue 28: each instance group classified as a whole; point models only) and 12 epochs of 96
# steps (31.1 % known mIoU over 3 seeds against 28.6 % at 6: docs/training.md, "The object head";
# 16 min 22 s on the idle 2 cores). Like experiment=paper's, these keys outrank the trainer group
# (trainer=fast keeps 12 epochs of its 3 batches): set trainer.max_epochs= on the command line for another count.
init_from: pretrained
point_object_head:
  name: pointnet
trainer:
  max_epochs: 12
