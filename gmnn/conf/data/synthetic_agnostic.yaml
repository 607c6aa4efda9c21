# The data of a plain `python train.py`: the synthetic data (conf/data/synthetic.yaml) with the
# class-agnostic task, object (1) vs background (0), at the size that trains in minutes on 2 CPU
# cores: 30 + 8 sequences of 0.2 s -> 18 / 6 / 6 known sequences = 36 train, 12 val, 12 test_known
# windows, and 16 unknown-object windows (more, shorter scenes generalise better than the earlier
# 10 + 4 of 0.4 s: docs/training.md). `data=synthetic` is the 16-class task on more scenes.
defaults:
  - synthetic
  - _self_

root: ${oc.env:GMNN_DATA,data}/synthetic
class_agnostic: true
num_classes: 2
synthetic:
  n_train: 30
  n_test: 8
  duration_s: 0.2
