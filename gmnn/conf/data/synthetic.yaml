# The synthetic ESD-like data (docs/synthetic.md), generated once into `root` with the 16
# ESD classes; it extends the same base as esd.yaml (gmnn.config.data.DataConfig) and says
# what differs: fewer events per window, sparse windows skipped, augmentation on, no
# effective scheme. data.synthetic holds the generator's settings (any change regenerates).
defaults:
  - /gmnn_data@_here_
  - _self_

source: synthetic
root: ${oc.env:GMNN_DATA,data}/synthetic_classes   # its own folder: switching tasks does not regenerate
n_max: 2048               # most recent events kept per window (the paper's: esd.yaml)
min_events: 100           # windows with fewer events are skipped (and counted)
effective_subsets: 1      # off
augment:
  enabled: true           # training split only; evaluation is never augmented
synthetic: {}             # gmnn.config.data.SyntheticConfig's defaults: 640 / 32 sequences of 100 ms
