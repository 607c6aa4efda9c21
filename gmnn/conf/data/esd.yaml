# ESD (Huang et al. 2024) at the paper's settings, which are the defaults of the data base
# (gmnn.config.data.DataConfig: T = 100 ms, N_max, batch 4, graphs of any size, no
# augmentation, the effective scheme with L = 4, our choice: docs/training.md).
# Layout: ${data.root}/ESD-1/<condition>/events/left.mat (train/val/test_known, known objects 1-10)
#         ${data.root}/ESD-2/<condition>/events/left.mat (test, unknown objects -> 11-15)
# Run with: python train.py data=esd data.root=/path/to/ESD
defaults:
  - /gmnn_data@_here_
  - _self_

source: esd
root: ???                 # mandatory: the folder holding ESD-1/ and ESD-2/
num_workers: 4
