# ESD (Huang et al. 2024) at the paper's settings: T = 100 ms, N_max = 10000, batch 4, graphs of
# any size, no augmentation, the effective scheme (L = 4, our choice: docs/training.md).
# Layout: ${data.root}/ESD-1/<condition>/events/left.mat (train/val/test_known, known objects 1-10)
#         ${data.root}/ESD-2/<condition>/events/left.mat (test, unknown objects -> 11-15)
# Run with: python train.py data=esd data.root=/path/to/ESD
_target_: gmnn.data.datamodule.EventDataModule
_convert_: all
source: esd
root: ???                 # mandatory: the folder holding ESD-1/ and ESD-2/
camera: left
window_ms: 100            # T
stride_ms: null           # null = T (no overlap); < T gives overlapping windows
n_max: 10000              # keep the most recent N_max events of a window
min_events: 1             # the paper keeps graphs of any size; e.g. 100 skips sparser windows (beyond the paper)
subsample: recent         # which n_max events of a fuller window: recent (paper) | uniform (evenly spaced over T)
use_polarity: false       # true: node feature x = polarity (+-1), in_channels 1; false: no x, in_channels 0
val_fraction: 0.2         # share of ESD-1 sequences held out for validation (picks the checkpoint)
test_known_fraction: 0.2  # share of ESD-1 sequences held out as the known-object test set (report: known)
seed: 0
batch_size: 4
eval_batch_size: null     # null = batch_size
num_workers: 4
pin_memory: false
class_agnostic: false     # true: labels become 0 background / 1 object
effective_subsets: 4      # L of the paper's "effective" scheme (one of L subsets per epoch); 1 = off
augment:
  enabled: false          # the paper names no augmentation; true = beyond the paper (training split only)
  flip_x_p: 0.5
  flip_y_p: 0.5
  scale_p: 0.5
  scale_strength: 0.1     # scale factor in [1 - s, 1 + s] about the sensor centre
  time_jitter_p: 0.5
  time_jitter_std: 0.01   # in units of T
  drop_p: 0.5
  drop_max_fraction: 0.2
cache_dir: ${oc.env:GMNN_CACHE,data_cache}
cache_workers: 2          # processes loading .mat files while the cache is built
test_splits: [test]       # add test_known for the known-object (held-out ESD-1) evaluation
predict_split: test
progress: true
# read by model configs as ${data.num_classes} / ${data.in_channels}; checked against the settings
num_classes: 16           # 2 when class_agnostic
in_channels: 0            # 1 when use_polarity
