# The data of a plain `python train.py`: the synthetic data (conf/data/synthetic.yaml) with the
# class-agnostic task, object (1) vs background (0), at the size that trains in minutes on 2 CPU
# cores: 10 + 4 sequences of 0.4 s -> 6 / 2 / 2 known sequences = 24 train, 8 val, 8 test_known
# windows, and 16 unknown-object windows. `data=synthetic` is the 16-class task on more scenes.
defaults:
  - synthetic
  - _self_

root: ${oc.env:GMNN_DATA,data}/synthetic
class_agnostic: true
num_classes: 2
synthetic:
  n_train: 10
  n_test: 4
  duration_s: 0.4
